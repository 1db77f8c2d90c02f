#pragma once
// Worlds for the P3DX tests, as splam-world/1 text (World::load_string).
#include <string_view>

#include "core/geometry/pose2.hpp"

namespace splam::hil::test {

/// A closed hall 30 m x 5 m: room for a 2 m square and a 20 m straight drive past the 15.9 m wrap.
inline constexpr std::string_view kHall30m = R"({
  "format": "splam-world/1", "name": "hall-30m",
  "start": {"x": 1.5, "y": 1.5, "theta": 0.0},
  "walls": [{"type": "polyline", "points": [[0, 0], [30, 0], [30, 5], [0, 5]], "closed": true}]
})";
inline constexpr core::Pose2 kHallStart{1.5, 1.5, 0.0};

/// A 4 m x 4 m room: start 1 m from the left wall facing the right wall (2.74 m of free run).
inline constexpr std::string_view kSmallRoom = R"({
  "format": "splam-world/1", "name": "room-4m",
  "start": {"x": 1.0, "y": 2.0, "theta": 0.0},
  "walls": [{"type": "polyline", "points": [[0, 0], [4, 0], [4, 4], [0, 4]], "closed": true}]
})";

}  // namespace splam::hil::test
