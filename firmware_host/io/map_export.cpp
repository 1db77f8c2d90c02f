#include "firmware_host/io/map_export.hpp"

namespace splam::host::io {

std::vector<MapSpline> export_map(const core::FeatureMap& map) {
  std::vector<MapSpline> out;
  out.reserve(static_cast<std::size_t>(map.size()));
  for (const core::MapFeature& f : map.slots()) {
    if (!f.alive || f.curve.empty()) continue;
    MapSpline s;
    s.id = f.id;
    s.is_line = f.kind == core::MapFeatureKind::kLine;
    s.degree = f.curve.degree();
    s.knots.assign(f.curve.knots().begin(), f.curve.knots().end());
    s.control_points.assign(f.curve.control_points().begin(), f.curve.control_points().end());
    s.length_m = f.length_m;
    s.observations = f.observations;
    out.push_back(std::move(s));
  }
  return out;
}

}  // namespace splam::host::io
