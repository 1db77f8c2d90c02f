#pragma once
// Helpers for the world tests: a 10 m x 10 m box world with extra elements, the shipped worlds,
// and brute-force references written independently of the grid-walking caster.
#include <algorithm>
#include <cmath>
#include <filesystem>
#include <limits>
#include <optional>
#include <string>
#include <vector>

#include "hil_mocks/world/world.hpp"
#include "tests/support/shared_data.hpp"

namespace splam::test {

/// walls[0] is the closed box (0,0)-(10,10); `extra` (JSON element(s), may be empty) follow.
inline hil::World boxed_world(const std::string& extra, core::Vec2 start = {1.5, 1.5}) {
  std::string j = R"({"format": "splam-world/1", "name": "box", "start": {"x": )" + std::to_string(start.x()) +
                  R"(, "y": )" + std::to_string(start.y()) + R"(, "theta": 0},
    "walls": [{"type": "polyline", "points": [[0, 0], [10, 0], [10, 10], [0, 10]], "closed": true})";
  if (!extra.empty()) j += ", " + extra;
  j += "]}";
  return hil::World::load_string(j, "box.json");
}

inline std::vector<std::filesystem::path> shipped_worlds() {
  std::vector<std::filesystem::path> out;
  for (const auto& e : std::filesystem::directory_iterator(source_dir() / "config" / "worlds"))
    if (e.path().extension() == ".json") out.push_back(e.path());
  std::sort(out.begin(), out.end());
  return out;
}

/// Every primitive, no grid: the nearest positive crossing.
inline std::optional<hil::RayHit> brute_force_cast(const hil::World& w, core::Vec2 o, double a, double max_r) {
  const core::Vec2 d(std::cos(a), std::sin(a));
  double best = std::numeric_limits<double>::infinity();
  int el = -1;
  for (const auto& s : w.segments()) {
    // Solve o + t d = s.a + u (s.b - s.a) with Cramer's rule.
    const core::Vec2 e = s.b - s.a, r = s.a - o;
    const double det = -d.x() * e.y() + d.y() * e.x();
    if (std::abs(det) < 1e-15) continue;
    const double t = (-r.x() * e.y() + r.y() * e.x()) / det;
    const double u = (d.x() * r.y() - d.y() * r.x()) / det;
    if (t > 1e-9 && u >= 0 && u <= 1 && t < best) best = t, el = s.element;
  }
  for (const auto& arc : w.arcs()) {
    const core::Vec2 q = o - arc.center;
    const double B = 2 * q.dot(d), C = q.squaredNorm() - arc.radius_m * arc.radius_m, D = B * B - 4 * C;
    if (D < 0) continue;
    for (const double t : {(-B - std::sqrt(D)) / 2, (-B + std::sqrt(D)) / 2}) {
      if (t <= 1e-9 || t >= best) continue;
      const core::Vec2 p = q + t * d;
      double rel = std::atan2(p.y(), p.x()) - arc.start_rad;
      while (rel < 0) rel += 2 * M_PI;
      while (rel >= 2 * M_PI) rel -= 2 * M_PI;
      if (arc.span_rad >= 2 * M_PI || rel <= arc.span_rad) {
        best = t, el = arc.element;
        break;
      }
    }
  }
  if (best > max_r) return std::nullopt;
  return hil::RayHit{best, el, 0.0};
}

inline double brute_force_clearance(const hil::World& w, core::Vec2 p) {
  double best = std::numeric_limits<double>::infinity();
  for (const auto& s : w.segments()) {
    const core::Vec2 e = s.b - s.a;
    const double t = std::clamp((p - s.a).dot(e) / e.squaredNorm(), 0.0, 1.0);
    best = std::min(best, (s.a + t * e - p).norm());
  }
  for (const auto& arc : w.arcs()) {
    // Dense sampling would be approximate; the exact rule: radial distance inside the span, else ends.
    const core::Vec2 q = p - arc.center;
    double rel = std::atan2(q.y(), q.x()) - arc.start_rad;
    while (rel < 0) rel += 2 * M_PI;
    while (rel >= 2 * M_PI) rel -= 2 * M_PI;
    if (arc.span_rad >= 2 * M_PI || rel <= arc.span_rad) {
      best = std::min(best, std::abs(q.norm() - arc.radius_m));
    } else {
      for (const double ang : {arc.start_rad, arc.start_rad + arc.span_rad})
        best = std::min(best, (arc.center + arc.radius_m * core::Vec2(std::cos(ang), std::sin(ang)) - p).norm());
    }
  }
  return best;
}

}  // namespace splam::test
