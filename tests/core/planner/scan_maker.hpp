#pragma once
// Laser scans of simple worlds for the planner's tests: walls are segments, the scan is the
// URG-04LX's geometry (682 beams over 240 degrees, 5.6 m), no noise.
#include <cmath>
#include <limits>
#include <numbers>
#include <vector>

#include "core/geometry/pose2.hpp"
#include "core/scan/laser_scan.hpp"

namespace splam::test {

struct Wall {
  core::Vec2 a, b;
};

inline core::ScanGeometry urg_geometry() {
  core::ScanGeometry g;
  g.angle_step_rad = 2.0 * std::numbers::pi / 1024.0;
  g.angle_min_rad = -340 * g.angle_step_rad;
  g.range_min_m = 0.02;
  g.range_max_m = 5.6;
  return g;
}

/// The first wall hit from o along angle a, or infinity.
inline double cast(const std::vector<Wall>& walls, const core::Vec2& o, double a) {
  const core::Vec2 d(std::cos(a), std::sin(a));
  double best = std::numeric_limits<double>::infinity();
  for (const Wall& w : walls) {
    const core::Vec2 e = w.b - w.a;
    const double den = d.x() * e.y() - d.y() * e.x();
    if (std::abs(den) < 1e-12) continue;
    const core::Vec2 q = w.a - o;
    const double t = (q.x() * e.y() - q.y() * e.x()) / den;
    const double u = (q.x() * d.y() - q.y() * d.x()) / den;
    if (t > 1e-9 && u >= 0.0 && u <= 1.0) best = std::min(best, t);
  }
  return best;
}

inline void make_scan(const std::vector<Wall>& walls, const core::Pose2& T_map_laser, core::LaserScan& s) {
  s.geometry = urg_geometry();
  s.beam_count = 682;
  for (std::uint32_t i = 0; i < s.beam_count; ++i) {
    const double r = cast(walls, T_map_laser.translation(), T_map_laser.th_rad + s.geometry.angle(i));
    if (r > s.geometry.range_max_m) {
      s.range_m[i] = 0.0f;
      s.code[i] = core::kBeamNoReturn;
    } else {
      s.range_m[i] = static_cast<float>(r);
      s.code[i] = core::kBeamValid;
    }
  }
}

/// A closed rectangle's four walls.
inline void add_box(std::vector<Wall>& w, double x0, double y0, double x1, double y1) {
  w.push_back({{x0, y0}, {x1, y0}});
  w.push_back({{x1, y0}, {x1, y1}});
  w.push_back({{x1, y1}, {x0, y1}});
  w.push_back({{x0, y1}, {x0, y0}});
}

}  // namespace splam::test
