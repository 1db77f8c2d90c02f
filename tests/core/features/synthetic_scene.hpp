#pragma once
// A small exact ray caster for the feature tests: segments, circles and ellipses (the project's
// World has no ellipses), URG-04LX geometry and 1% Gaussian range noise.
#include <cmath>
#include <limits>
#include <numbers>
#include <optional>
#include <random>
#include <vector>

#include "core/geometry/pose2.hpp"
#include "core/features/feature.hpp"
#include "core/scan/laser_scan.hpp"

namespace splam::test {

using core::Vec2;

struct SceneHit {
  double range_m;
  int element;
};

struct Scene {
  struct Segment { Vec2 a, b; };
  struct Ellipse { Vec2 c; double a, b, th; };  // semi-axes a (along th), b; a circle has a == b
  std::vector<Segment> segments;
  std::vector<Ellipse> ellipses;

  int element_count() const { return static_cast<int>(segments.size() + ellipses.size()); }
  bool is_ellipse(int element) const { return element >= static_cast<int>(segments.size()); }
  const Ellipse& ellipse(int element) const { return ellipses[element - segments.size()]; }
  bool is_circle(int element) const {
    return is_ellipse(element) && ellipse(element).a == ellipse(element).b;
  }
  /// Length (perimeter for closed shapes; Ramanujan's formula for ellipses).
  double element_length(int element) const {
    if (!is_ellipse(element)) return (segments[element].b - segments[element].a).norm();
    const Ellipse& e = ellipse(element);
    const double h = (e.a - e.b) * (e.a - e.b) / ((e.a + e.b) * (e.a + e.b));
    return std::numbers::pi * (e.a + e.b) * (1 + 3 * h / (10 + std::sqrt(4 - 3 * h)));
  }

  std::optional<SceneHit> ray_cast(Vec2 o, double ang, double max_range) const {
    const Vec2 d(std::cos(ang), std::sin(ang));
    double best = max_range;
    int which = -1;
    for (std::size_t i = 0; i < segments.size(); ++i) {
      const Vec2 e = segments[i].b - segments[i].a;
      const double den = d.x() * e.y() - d.y() * e.x();
      if (std::abs(den) < 1e-15) continue;
      const Vec2 w = segments[i].a - o;
      const double t = (w.x() * e.y() - w.y() * e.x()) / den;
      const double s = (w.x() * d.y() - w.y() * d.x()) / den;
      if (t > 1e-9 && t < best && s >= 0.0 && s <= 1.0) {
        best = t;
        which = static_cast<int>(i);
      }
    }
    for (std::size_t i = 0; i < ellipses.size(); ++i) {
      const Ellipse& E = ellipses[i];
      // In the ellipse frame scaled to the unit circle: |o' + t d'|^2 = 1.
      const double c = std::cos(E.th), s = std::sin(E.th);
      const Vec2 w = o - E.c;
      const Vec2 o2((c * w.x() + s * w.y()) / E.a, (-s * w.x() + c * w.y()) / E.b);
      const Vec2 d2((c * d.x() + s * d.y()) / E.a, (-s * d.x() + c * d.y()) / E.b);
      const double A = d2.squaredNorm(), B = 2 * o2.dot(d2), C = o2.squaredNorm() - 1;
      const double disc = B * B - 4 * A * C;
      if (disc < 0) continue;
      const double sq = std::sqrt(disc);
      for (double t : {(-B - sq) / (2 * A), (-B + sq) / (2 * A)}) {
        if (t > 1e-9 && t < best) {
          best = t;
          which = static_cast<int>(segments.size() + i);
          break;
        }
      }
    }
    if (which < 0) return std::nullopt;
    return SceneHit{best, which};
  }

  double distance(const Vec2& p) const {
    double best = std::numeric_limits<double>::infinity();
    for (const auto& s : segments) {
      const Vec2 e = s.b - s.a;
      const double t = std::clamp((p - s.a).dot(e) / e.squaredNorm(), 0.0, 1.0);
      best = std::min(best, (s.a + t * e - p).norm());
    }
    for (const auto& E : ellipses) {
      if (E.a == E.b) {
        best = std::min(best, std::abs((p - E.c).norm() - E.a));
        continue;
      }
      const double c = std::cos(E.th), s = std::sin(E.th);
      const Vec2 w = p - E.c;
      const Vec2 q(c * w.x() + s * w.y(), -s * w.x() + c * w.y());
      // Dense sampling, then Newton on t for the foot point.
      double bt = 0.0, bd = 1e300;
      for (int k = 0; k < 720; ++k) {
        const double t = 2 * std::numbers::pi * k / 720;
        const double dd = (Vec2(E.a * std::cos(t), E.b * std::sin(t)) - q).squaredNorm();
        if (dd < bd) { bd = dd; bt = t; }
      }
      for (int it = 0; it < 20; ++it) {
        const Vec2 x(E.a * std::cos(bt), E.b * std::sin(bt));
        const Vec2 x1(-E.a * std::sin(bt), E.b * std::cos(bt));
        const Vec2 x2(-E.a * std::cos(bt), -E.b * std::sin(bt));
        const double f = x1.dot(x - q), fp = x2.dot(x - q) + x1.squaredNorm();
        if (fp <= 0) break;
        bt -= f / fp;
      }
      best = std::min(best, std::min(std::sqrt(bd), (Vec2(E.a * std::cos(bt), E.b * std::sin(bt)) - q).norm()));
    }
    return best;
  }
};

/// URG-04LX geometry: steps 44..725 of 1024 per turn, step 384 straight ahead.
inline core::ScanGeometry urg04lx_geometry() {
  core::ScanGeometry g;
  g.angle_step_rad = 2 * std::numbers::pi / 1024;
  g.angle_min_rad = (44 - 384) * g.angle_step_rad;
  g.range_min_m = 0.02;
  g.range_max_m = 5.6;
  g.beam_period_s = 0.1 / 1024;
  return g;
}

/// Casts a URG-04LX scan from pose T_w_s; hit_element gets the element per beam (-1: none).
template <class Caster>
void cast_scan(const Caster& cast, const core::Pose2& T_w_s, double noise_fraction, std::mt19937& rng,
               core::LaserScan& scan, std::vector<int>* hit_element = nullptr,
               std::vector<double>* true_range = nullptr) {
  scan.geometry = urg04lx_geometry();
  scan.beam_count = 682;
  std::normal_distribution<double> N(0.0, 1.0);
  if (hit_element) hit_element->assign(682, -1);
  if (true_range) true_range->assign(682, 0.0);
  for (int i = 0; i < 682; ++i) {
    const double a = T_w_s.th_rad + scan.geometry.angle(i);
    const auto hit = cast(T_w_s.translation(), a, scan.geometry.range_max_m);
    if (!hit) {
      scan.code[i] = core::kBeamNoReturn;
      scan.range_m[i] = 0.0f;
      continue;
    }
    const double r = hit->range_m * (1.0 + noise_fraction * N(rng));
    scan.code[i] = r <= scan.geometry.range_max_m ? core::kBeamValid : core::kBeamOutOfRange;
    scan.range_m[i] = static_cast<float>(r);
    if (hit_element) (*hit_element)[i] = hit->element;
    if (true_range) (*true_range)[i] = hit->range_m;
  }
}

/// The features of fs whose beams mostly hit scene element `element` (hit: per beam, the element
/// cast_scan reported).
inline std::vector<int> features_on(const core::FeatureSet& fs, const std::vector<int>& hit, int element) {
  std::vector<int> out;
  for (int f = 0; f < fs.count; ++f) {
    const core::Feature& F = fs.items[static_cast<std::size_t>(f)];
    int on = 0;
    for (int b = F.first_beam; b <= F.last_beam; ++b) on += hit[static_cast<std::size_t>(b)] == element;
    if (2 * on > F.last_beam - F.first_beam + 1) out.push_back(f);
  }
  return out;
}

}  // namespace splam::test
