#pragma once
// Synthetic scans for the localization tests: ray casting in a hil World, and a small line
// segmentation (jump breaks + split at the farthest point) so the localizer can be tested on
// features whose truth is known, independently of the real extractor.
#include <cmath>
#include <memory>
#include <random>
#include <string>

#include "core/features/feature.hpp"
#include "core/geometry/pose2.hpp"
#include "core/localization/localizer.hpp"
#include "core/scan/laser_scan.hpp"
#include "core/spline/bspline_fit.hpp"
#include "hil_mocks/world/world.hpp"

namespace splam::test {

using core::Pose2;
using core::Vec2;

struct ScanSpec {
  int beams = 682;
  double angle_min_rad = -2.0944;          // URG-04LX: -120 deg
  double angle_step_rad = 0.0061359;       // 360/1024 deg
  double range_max_m = 5.6;
  double noise_m = 0.0;
};

inline core::LaserScan ray_scan(const hil::World& world, const Pose2& T_world_laser, const ScanSpec& spec,
                                std::mt19937* rng = nullptr, std::int64_t stamp_ns = 0) {
  core::LaserScan scan;
  scan.geometry.angle_min_rad = spec.angle_min_rad;
  scan.geometry.angle_step_rad = spec.angle_step_rad;
  scan.geometry.range_min_m = 0.02;
  scan.geometry.range_max_m = spec.range_max_m;
  scan.beam_count = static_cast<std::uint32_t>(spec.beams);
  scan.stamp_ns = stamp_ns;
  std::normal_distribution<double> noise(0.0, spec.noise_m > 0 ? spec.noise_m : 1.0);
  for (int i = 0; i < spec.beams; ++i) {
    const double a = T_world_laser.th_rad + scan.geometry.angle(static_cast<std::size_t>(i));
    const auto hit = world.ray_cast(T_world_laser.translation(), a, spec.range_max_m);
    if (!hit) {
      scan.range_m[static_cast<std::size_t>(i)] = 0.0f;
      scan.code[static_cast<std::size_t>(i)] = core::kBeamNoReturn;
      continue;
    }
    double r = hit->range_m;
    if (spec.noise_m > 0 && rng) r += noise(*rng);
    scan.range_m[static_cast<std::size_t>(i)] = static_cast<float>(r);
    scan.code[static_cast<std::size_t>(i)] = core::kBeamValid;
  }
  return scan;
}

namespace detail {
inline void split_pieces(const core::FeatureSet& fs, int lo, int hi, double tol, int min_pts, int* out_lo,
                         int* out_hi, int& n, int cap) {
  if (hi - lo + 1 < min_pts) return;
  const Vec2 a = fs.points[static_cast<std::size_t>(lo)], b = fs.points[static_cast<std::size_t>(hi)];
  const Vec2 d = (b - a).normalized();
  const Vec2 nrm(-d.y(), d.x());
  int worst = -1;
  double wd = tol;
  for (int k = lo + 1; k < hi; ++k) {
    const double dist = std::abs(nrm.dot(fs.points[static_cast<std::size_t>(k)] - a));
    if (dist > wd) {
      wd = dist;
      worst = k;
    }
  }
  if (worst < 0) {
    if (n < cap) {
      out_lo[n] = lo;
      out_hi[n] = hi;
      ++n;
    }
    return;
  }
  split_pieces(fs, lo, worst, tol, min_pts, out_lo, out_hi, n, cap);
  split_pieces(fs, worst, hi, tol, min_pts, out_lo, out_hi, n, cap);
}
}  // namespace detail

/// Lines from a scan (sensor frame): breaks at range jumps, split at the farthest point from the
/// chord, total-least-squares fit per piece. Good enough for walls in synthetic worlds.
inline void simple_lines(const core::LaserScan& scan, core::FeatureSet& fs, double split_tol_m = 0.04,
                         int min_pts = 8) {
  fs.count = 0;
  fs.point_count = 0;
  fs.stamp_ns = scan.stamp_ns;
  for (std::uint32_t i = 0; i < scan.beam_count; ++i) {
    if (!scan.valid(i)) continue;
    const double a = scan.geometry.angle(i), r = scan.range_m[i];
    const int k = fs.point_count++;
    fs.points[static_cast<std::size_t>(k)] = {r * std::cos(a), r * std::sin(a)};
    fs.point_beam[static_cast<std::size_t>(k)] = static_cast<std::int16_t>(i);
    fs.point_range_m[static_cast<std::size_t>(k)] = static_cast<float>(r);
  }
  static int lo[1024], hi[1024];
  int n = 0;
  int start = 0;
  for (int k = 1; k <= fs.point_count; ++k) {
    const bool brk = k == fs.point_count ||
                     (fs.points[static_cast<std::size_t>(k)] - fs.points[static_cast<std::size_t>(k - 1)]).norm() > 0.25 ||
                     fs.point_beam[static_cast<std::size_t>(k)] - fs.point_beam[static_cast<std::size_t>(k - 1)] > 3;
    if (!brk) continue;
    detail::split_pieces(fs, start, k - 1, split_tol_m, min_pts, lo, hi, n, 1024);
    start = k;
  }
  for (int p = 0; p < n && fs.count < core::kMaxFeatures; ++p) {
    // Pieces share their split point; drop it from the second so points are not reused.
    const int a = (p > 0 && lo[p] == hi[p - 1]) ? lo[p] + 1 : lo[p];
    const int b = hi[p];
    if (b - a + 1 < min_pts) continue;
    const core::LineFit lf = core::fit_line_tls({&fs.points[static_cast<std::size_t>(a)], static_cast<std::size_t>(b - a + 1)});
    if (!lf.ok) continue;
    const Vec2 pa = lf.centroid + lf.direction * lf.direction.dot(fs.points[static_cast<std::size_t>(a)] - lf.centroid);
    const Vec2 pb = lf.centroid + lf.direction * lf.direction.dot(fs.points[static_cast<std::size_t>(b)] - lf.centroid);
    core::Feature& f = fs.items[static_cast<std::size_t>(fs.count++)];
    f = core::Feature{};
    f.kind = core::FeatureKind::kLine;
    f.curve = core::BSpline2::line(pa, pb);
    f.first_point = a;
    f.last_point = b;
    f.first_beam = fs.point_beam[static_cast<std::size_t>(a)];
    f.last_beam = fs.point_beam[static_cast<std::size_t>(b)];
    f.point_count = b - a + 1;
    f.residual_rms_m = lf.rms_m;
    f.length_m = (pb - pa).norm();
  }
}

inline hil::World load_world(const std::string& json) { return hil::World::load_string(json, "test-world"); }

/// A localizer in a world: each step ray casts a scan from the true pose (range noise
/// noise_m), segments it (simple_lines) and hands the features to the localizer.
struct Rig {
  explicit Rig(const char* world_json, core::LocalizerParams lp = {}, core::MapParams mp = {}, unsigned rng_seed = 42)
      : world(load_world(world_json)), loc(core::FeatureParams{}, lp, mp), fs(std::make_unique<core::FeatureSet>()),
        rng(rng_seed) {}

  core::LocalizationResult step(const Pose2& truth, const Pose2& odom, double noise_m = 0.005) {
    spec.noise_m = noise_m;
    const core::LaserScan scan = ray_scan(world, truth, spec, &rng);
    simple_lines(scan, *fs);
    return loc.process_features(*fs, odom);
  }

  hil::World world;
  core::Localizer loc;
  std::unique_ptr<core::FeatureSet> fs;
  ScanSpec spec;
  std::mt19937 rng;
};

}  // namespace splam::test
