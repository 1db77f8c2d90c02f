#pragma once
// The core feature map as the run-output writers take it (map.json, map.svg, map.pgm).
#include <vector>

#include "core/map/feature_map.hpp"
#include "firmware_host/io/run_outputs.hpp"

namespace splam::host::io {

/// Every live feature of the map, in slot order.
std::vector<MapSpline> export_map(const core::FeatureMap& map);

}  // namespace splam::host::io
