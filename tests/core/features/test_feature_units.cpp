#include <catch2/catch.hpp>

#include <algorithm>
#include <cmath>
#include <cstdio>
#include <cstdlib>
#include <memory>
#include <numbers>
#include <random>
#include <vector>

#include "core/features/feature_extractor.hpp"
#include "core/features/line_lmeds.hpp"
#include "rt/alloc_counter.hpp"
#include "synthetic_scene.hpp"

using namespace splam::core;
using splam::test::Scene;
constexpr double kPi = std::numbers::pi;

namespace {

struct Rig {
  std::unique_ptr<FeatureExtractor> fx;
  std::unique_ptr<FeatureSet> fs = std::make_unique<FeatureSet>();
  std::unique_ptr<LaserScan> scan = std::make_unique<LaserScan>();
  std::vector<int> hit;
  explicit Rig(const FeatureParams& p = {}) : fx(std::make_unique<FeatureExtractor>(p)) {}
  void cast(const Scene& s, const Pose2& T, double noise, std::mt19937& rng) {
    splam::test::cast_scan([&](Vec2 o, double a, double m) { return s.ray_cast(o, a, m); }, T, noise, rng, *scan,
                           &hit);
  }
  // Features whose beams mostly hit element e.
  std::vector<int> features_on(int e) const { return splam::test::features_on(*fs, hit, e); }
};

}  // namespace

TEST_CASE("LMedS draw count follows the formula of the notes", "[features][lmeds]") {
  CHECK(lmeds_draw_count(0.99, 0.3) == 7);
  CHECK(lmeds_draw_count(0.99, 0.5) == 17);
}

TEST_CASE("LMedS line: 2 m line, 5 mm noise, 30 percent outliers within 1 m, over 100 draws", "[features][lmeds]") {
  std::mt19937 rng(99);
  std::normal_distribution<double> N(0.0, 0.005);
  std::uniform_real_distribution<double> U(0.0, 1.0);
  FeatureParams params;
  std::vector<double> scratch(100);
  std::vector<std::uint8_t> inlier(100);
  double worst_offset = 0.0, worst_angle = 0.0;
  for (int draw = 0; draw < 100; ++draw) {
    const double th = 2 * kPi * U(rng);
    const Vec2 a(U(rng) * 4 - 2, U(rng) * 4 - 2), d(std::cos(th), std::sin(th)), n(-d.y(), d.x());
    std::vector<Vec2> pts;
    for (int k = 0; k < 100; ++k) pts.push_back(a + (2.0 * k / 99) * d + N(rng) * n);
    // 30 of them replaced by outliers spread uniformly within 1 m of the line.
    std::vector<int> idx(100);
    for (int k = 0; k < 100; ++k) idx[k] = k;
    std::shuffle(idx.begin(), idx.end(), rng);
    for (int k = 0; k < 30; ++k) pts[idx[k]] = a + (2.0 * U(rng)) * d + (2.0 * U(rng) - 1.0) * n;
    std::uint64_t state = 1234 + draw;
    const LmedsLine l = fit_line_lmeds(pts, params, state, scratch, inlier);
    REQUIRE(l.ok);
    const Vec2 ln(-l.direction.y(), l.direction.x());
    // Distance of the fitted line from the true segment's ends, and the angle between them.
    const double off = std::max(std::abs((a - l.point).dot(ln)), std::abs((a + 2.0 * d - l.point).dot(ln)));
    const double ang = std::acos(std::min(1.0, std::abs(l.direction.dot(d)))) * 180.0 / kPi;
    worst_offset = std::max(worst_offset, off);
    worst_angle = std::max(worst_angle, ang);
  }
  INFO("worst offset " << worst_offset << " m, worst angle " << worst_angle << " deg");
  CHECK(worst_offset <= 0.01);
  CHECK(worst_angle <= 0.5);
}

TEST_CASE("plain least squares would fail the outlier case the LMedS line passes", "[features][lmeds]") {
  // The same kind of data: the test above is not passing because least squares would pass it.
  std::mt19937 rng(5);
  std::normal_distribution<double> N(0.0, 0.005);
  std::uniform_real_distribution<double> U(0.0, 1.0);
  int ls_fails = 0;
  for (int draw = 0; draw < 20; ++draw) {
    std::vector<Vec2> pts;
    for (int k = 0; k < 100; ++k) pts.emplace_back(2.0 * k / 99, N(rng));
    for (int k = 0; k < 30; ++k) pts[3 * k + 1] = Vec2(2.0 * U(rng), U(rng));  // one side only
    double sx = 0, sy = 0, sxx = 0, sxy = 0;
    for (const Vec2& p : pts) { sx += p.x(); sy += p.y(); sxx += p.x() * p.x(); sxy += p.x() * p.y(); }
    const double slope = (100 * sxy - sx * sy) / (100 * sxx - sx * sx), icpt = (sy - slope * sx) / 100;
    ls_fails += std::max(std::abs(icpt), std::abs(icpt + 2 * slope)) > 0.01;
  }
  CHECK(ls_fails == 20);
}

TEST_CASE("C0 keeps a wall seen at up to 70 deg incidence within 4 m in one feature", "[features][cluster]") {
  // Wall x = d, seen from the origin: incidence = bearing, range d / cos(bearing) <= 4 m at 70 deg.
  const double d = 4.0 * std::cos(70.0 * kPi / 180.0);
  Scene s;
  s.segments.push_back({{d, -d * std::tan(70.0 * kPi / 180.0)}, {d, d * std::tan(70.0 * kPi / 180.0)}});
  std::mt19937 rng(70);
  auto run = [&](const FeatureParams& p, int draws) {
    Rig rig(p);
    int whole = 0;
    for (int i = 0; i < draws; ++i) {
      rig.cast(s, Pose2{}, 0.01, rng);
      rig.scan->sequence = i;
      REQUIRE(rig.fx->extract(*rig.scan, *rig.fs) == ExtractStatus::kOk);
      int beams = 0;
      for (int b = 0; b < 682; ++b) beams += rig.hit[b] == 0 && rig.scan->code[b] == kBeamValid;
      const auto on = rig.features_on(0);
      if (on.size() == 1) {
        const Feature& F = rig.fs->items[on[0]];
        whole += F.kind == FeatureKind::kLine && F.last_beam - F.first_beam + 1 >= 0.98 * beams;
      }
    }
    return whole;
  };
  CHECK(run(FeatureParams{}, 100) == 100);
  // And the default matters: with a small C0 the same wall falls apart at range.
  FeatureParams small;
  small.cluster_c0_m = 0.05;
  CHECK(run(small, 20) < 20);
}

TEST_CASE("no heap allocation per scan after the first", "[features][alloc]") {
  Scene s;
  s.segments.push_back({{-3, -2}, {4, -2}});
  s.segments.push_back({{4, -2}, {4, 3}});
  s.segments.push_back({{4, 3}, {-3, 3}});
  s.ellipses.push_back({{1.5, 0.5}, 0.5, 0.5, 0.0});
  s.ellipses.push_back({{-1.0, 1.5}, 0.8, 0.4, 0.6});
  Rig rig;
  std::mt19937 rng(3);
  rig.cast(s, Pose2{0, 0, 0.3}, 0.01, rng);
  REQUIRE(rig.fx->extract(*rig.scan, *rig.fs) == ExtractStatus::kOk);
  REQUIRE(rig.fs->count >= 4);
  std::vector<std::unique_ptr<LaserScan>> scans;
  for (int i = 0; i < 10; ++i) {
    scans.push_back(std::make_unique<LaserScan>());
    splam::test::cast_scan([&](Vec2 o, double a, double m) { return s.ray_cast(o, a, m); },
                           Pose2{0.1 * i, 0.05 * i, 0.3 - 0.02 * i}, 0.01, rng, *scans.back());
  }
  splam::rt::AllocationScope scope;
  for (int i = 0; i < 10; ++i) {
    (void)rig.fx->extract(*scans[i], Pose2{0.01, 0.0, 0.02}, *rig.fs);
  }
  CHECK(scope.count() == 0);
  CHECK(splam::rt::alloc_hook_installed());
}

TEST_CASE("error codes, no returns and out-of-range beams give no points", "[features][points]") {
  Scene s;
  s.segments.push_back({{2, -5}, {2, 5}});
  Rig rig;
  std::mt19937 rng(1);
  rig.cast(s, Pose2{}, 0.0, rng);
  int valid = 0;
  for (int b = 0; b < 682; ++b) {
    if (b % 7 == 0) { rig.scan->code[b] = static_cast<std::uint8_t>(1 + b % 19); rig.scan->range_m[b] = 0.015f; }
    if (b % 11 == 0) rig.scan->range_m[b] = 9.5f;  // beyond max_range_m, even if marked valid
    valid += rig.scan->code[b] == kBeamValid && rig.scan->range_m[b] <= 8.0f;
  }
  REQUIRE(rig.fx->extract(*rig.scan, *rig.fs) == ExtractStatus::kOk);
  CHECK(rig.fs->point_count == valid);
  for (int k = 0; k < rig.fs->point_count; ++k) {
    const int b = rig.fs->point_beam[k];
    CHECK(rig.scan->code[b] == kBeamValid);
    CHECK(std::abs(rig.fs->points[k].x() - 2.0) < 1e-4);
  }
  // The wall is still one line across the dropped beams.
  REQUIRE(rig.fs->count >= 1);
  CHECK(rig.fs->items[0].kind == FeatureKind::kLine);

  LaserScan bad;
  bad.beam_count = 0;
  CHECK(rig.fx->extract(bad, *rig.fs) == ExtractStatus::kBadGeometry);
  bad.beam_count = 10;
  bad.geometry.angle_step_rad = 0.0;
  CHECK(rig.fx->extract(bad, *rig.fs) == ExtractStatus::kBadGeometry);
  bad.beam_count = static_cast<std::uint32_t>(kMaxBeams + 1);
  bad.geometry.angle_step_rad = 0.01;
  CHECK(rig.fx->extract(bad, *rig.fs) == ExtractStatus::kBadGeometry);
}

TEST_CASE("end kinds: wall end, occlusion, field of view", "[features][ends]") {
  Scene s;
  // Elements: segments first, then ellipses.
  s.segments.push_back({{2.0, -0.6}, {2.0, 0.6}});    // 0: a short wall in front
  s.segments.push_back({{4.0, -3.0}, {4.0, 3.0}});    // 1: a far wall behind it
  s.segments.push_back({{-6.0, -1.5}, {1.0, -1.5}});  // 2: a side wall through the first beam
  s.ellipses.push_back({{2.5, 1.8}, 0.25, 0.25, 0});  // 3: a pillar in front of the far wall
  Rig rig;
  std::mt19937 rng(2);
  rig.cast(s, Pose2{}, 0.002, rng);
  REQUIRE(rig.fx->extract(*rig.scan, *rig.fs) == ExtractStatus::kOk);
  auto near = rig.features_on(0);
  REQUIRE(near.size() == 1);
  const Feature& W = rig.fs->items[near[0]];
  // Beyond both ends of the short wall the far wall is seen: the wall really ends.
  CHECK(W.end_kind[0] == EndKind::kWallEnd);
  CHECK(W.end_kind[1] == EndKind::kWallEnd);
  // The far wall is cut by the short wall and by the pillar, both nearer: occlusions.
  int occlusion_ends = 0;
  for (int f : rig.features_on(1)) {
    for (int e = 0; e < 2; ++e) occlusion_ends += rig.fs->items[f].end_kind[e] == EndKind::kOcclusion;
  }
  CHECK(occlusion_ends >= 3);
  // The side wall runs out of the field of view at beam 0 (and beyond range at its far end).
  auto side = rig.features_on(2);
  REQUIRE(!side.empty());
  CHECK(rig.fs->items[side.front()].first_beam == 0);
  CHECK(rig.fs->items[side.front()].end_kind[0] == EndKind::kFieldOfView);
}

TEST_CASE("motion skew is corrected from the motion during the scan", "[features][skew]") {
  // The robot turns 0.3 rad and moves 0.1 m during one sweep: beam i is cast from the pose
  // interpolated at i / 681. Corrected features must lie on the walls seen from the first pose.
  Scene s;
  s.segments.push_back({{3, -4}, {3, 4}});
  s.segments.push_back({{-4, 2.5}, {3, 2.5}});
  s.segments.push_back({{-4, -2.5}, {3, -2.5}});
  const Pose2 T0{0, 0, 0}, T1{0.1, 0.0, 0.3};
  auto scan = std::make_unique<LaserScan>();
  scan->geometry = splam::test::urg04lx_geometry();
  scan->beam_count = 682;
  for (int i = 0; i < 682; ++i) {
    const Pose2 Ti = interpolate(T0, T1, i / 681.0);
    const auto h = s.ray_cast(Ti.translation(), Ti.th_rad + scan->geometry.angle(i), 5.6);
    scan->code[i] = h ? kBeamValid : kBeamNoReturn;
    scan->range_m[i] = h ? static_cast<float>(h->range_m) : 0.0f;
  }
  FeatureExtractor fx;
  auto fs = std::make_unique<FeatureSet>();
  auto err = [&](const Pose2& motion) {
    REQUIRE(fx.extract(*scan, motion, *fs) == ExtractStatus::kOk);
    std::array<Vec2, 2048> smp;
    double s2 = 0;
    int n = 0;
    for (int f = 0; f < fs->count; ++f) {
      const int m = fs->items[f].curve.sample_equal_arclength(0.01, smp);
      for (int k = 0; k < m; ++k, ++n) s2 += std::pow(s.distance(T0.transform(smp[k])), 2);
    }
    return std::sqrt(s2 / std::max(1, n));
  };
  const double corrected = err(between(T0, T1));
  const double raw = err(Pose2{});
  INFO("rms corrected " << corrected << " m, uncorrected " << raw << " m");
  CHECK(corrected < 0.003);
  CHECK(raw > 5 * corrected);
}

TEST_CASE("interlaced sweeps are placed in the frame halfway between them", "[features][skew]") {
  // A SICK LMS at 0.5 deg: even beams from one 1 deg sweep, odd beams from the next, taken while
  // the robot turned 0.012 rad (0.9 rad/s over 13.3 ms) and moved 1 cm. Corrected, the features
  // lie on the walls seen from the pose halfway; uncorrected, the two sweeps disagree.
  Scene s;
  s.segments.push_back({{4, -5}, {4, 5}});
  s.segments.push_back({{-4, 3}, {4, 3}});
  s.segments.push_back({{-4, -3}, {4, -3}});
  const Pose2 odd_sweep{0.01, 0.0, 0.012};
  const Pose2 mid = interpolate(Pose2{}, odd_sweep, 0.5);
  auto scan = std::make_unique<LaserScan>();
  scan->geometry.angle_min_rad = -kPi / 2;
  scan->geometry.angle_step_rad = kPi / 360;
  scan->geometry.range_min_m = 0.01;
  scan->geometry.range_max_m = 50.0;
  scan->geometry.interlace_delay_s = 0.0133;
  scan->beam_count = 360;
  for (int i = 0; i < 360; ++i) {
    const Pose2 Ti = i % 2 != 0 ? odd_sweep : Pose2{};
    const auto h = s.ray_cast(Ti.translation(), Ti.th_rad + scan->geometry.angle(i), 50.0);
    scan->code[i] = h ? kBeamValid : kBeamNoReturn;
    scan->range_m[i] = h ? static_cast<float>(h->range_m) : 0.0f;
  }
  FeatureParams fp;
  fp.range_noise_fraction = 0.002;  // SICK-like settings (config/carmen.toml)
  fp.range_noise_min_m = 0.015;
  fp.min_points = 3;
  FeatureExtractor fx(fp);
  auto fs = std::make_unique<FeatureSet>();
  auto err = [&](const Pose2& odd, const Pose2& frame) {
    REQUIRE(fx.extract(*scan, Pose2{}, odd, *fs) == ExtractStatus::kOk);
    double s2 = 0;
    for (int k = 0; k < fs->point_count; ++k) s2 += std::pow(s.distance(frame.transform(fs->points[k])), 2);
    return std::sqrt(s2 / std::max(1, fs->point_count));
  };
  const double corrected = err(odd_sweep, mid);
  const double raw = err(Pose2{}, mid);
  INFO("point rms corrected " << corrected << " m, uncorrected " << raw << " m");
  CHECK(corrected < 1e-3);
  CHECK(raw > 10 * corrected);
  // No odd sweep given: the points are those of the plain extraction.
  REQUIRE(fx.extract(*scan, Pose2{}, Pose2{}, *fs) == ExtractStatus::kOk);
  auto plain = std::make_unique<FeatureSet>();
  REQUIRE(fx.extract(*scan, *plain) == ExtractStatus::kOk);
  REQUIRE(plain->point_count == fs->point_count);
  for (int k = 0; k < fs->point_count; ++k) CHECK((plain->points[k] - fs->points[k]).norm() == 0.0);
}

TEST_CASE("feature records are consistent", "[features]") {
  Scene s;
  s.segments.push_back({{-3, -2}, {4, -2}});
  s.segments.push_back({{4, -2}, {4, 3}});
  s.ellipses.push_back({{1.5, 0.5}, 0.6, 0.6, 0.0});
  Rig rig;
  std::mt19937 rng(11);
  rig.cast(s, Pose2{}, 0.01, rng);
  REQUIRE(rig.fx->extract(*rig.scan, *rig.fs) == ExtractStatus::kOk);
  REQUIRE(rig.fs->count >= 3);
  for (const Feature& F : rig.fs->features()) {
    CHECK(F.first_beam <= F.last_beam);
    CHECK(F.point_count <= F.last_point - F.first_point + 1);
    CHECK(F.point_count >= rig.fx->params().min_points);
    CHECK(F.length_m == Approx(F.curve.length()));
    CHECK(rig.fs->point_beam[F.first_point] == F.first_beam);
    CHECK(((F.kind == FeatureKind::kLine) == (F.curve.degree() == 1)));
    // The curve runs from the first beam's end to the last beam's.
    CHECK((F.curve.front() - rig.fs->points[F.first_point]).norm() < 0.1);
    CHECK((F.curve.back() - rig.fs->points[F.last_point]).norm() < 0.1);
  }
  auto on_circle = rig.features_on(2);
  REQUIRE(on_circle.size() == 1);
  CHECK(rig.fs->items[on_circle[0]].kind == FeatureKind::kCurve);
}

TEST_CASE("a curve that needs more control points than it may have is split into curves", "[features][split]") {
  // With few fit points a curve may hold only 4 control points (curve_fit_max_points 20 / 5
  // points per control point): a pillar of 1.5 m radius seen over ~150 deg needs more.
  Scene s;
  s.ellipses.push_back({{0.0, 3.2}, 1.5, 1.5, 0.0});
  FeatureParams p;
  p.curve_fit_max_points = 20;
  Rig rig(p);
  std::mt19937 rng(8);
  rig.cast(s, Pose2{0, 0, kPi / 2}, 0.001, rng);
  REQUIRE(rig.fx->extract(*rig.scan, *rig.fs) == ExtractStatus::kOk);
  int curves = 0, beams = 0, on_it = 0;
  for (int b = 0; b < 682; ++b) on_it += rig.hit[b] == 0 && rig.scan->code[b] == kBeamValid;
  std::array<Vec2, 2048> smp;
  double worst = 0.0;
  int prev_last = -1;
  for (const Feature& F : rig.fs->features()) {
    if (F.kind != FeatureKind::kCurve) continue;
    ++curves;
    CHECK(F.first_beam > prev_last);  // the parts in beam order, not overlapping
    prev_last = F.last_beam;
    CHECK(F.curve.control_count() <= 4);
    beams += F.last_beam - F.first_beam + 1;
    const int n = F.curve.sample_equal_arclength(0.01, smp);
    for (int k = 0; k < n; ++k) worst = std::max(worst, s.distance(Pose2{0, 0, kPi / 2}.transform(smp[k])));
  }
  INFO("curves " << curves << ", beams in curves " << beams << " of " << on_it << ", worst sample " << worst);
  CHECK(curves >= 2);
  CHECK(beams >= 0.9 * on_it);
  // Each part fits to its target, 1.2 sigma of the noise model (sigma 2 cm at 2 m).
  CHECK(worst < 0.03);
}

// Clutter seen with 1 deg beams (CARMEN-like settings: 3-point features, 1.5 cm noise floor, the
// 3 cm cap alone): zig-zags of short faces, 2-4 beams each, at 3 m. Split-and-merge cuts them at
// the farthest point and leaves 1-2 point pieces; the refill covers what lines of 3 or more
// points fitting within the cap can cover, and only with such lines.
TEST_CASE("the refill covers clutter that split-and-merge leaves in small pieces", "[features][refill]") {
  FeatureParams p;
  p.min_points = 3;
  p.range_noise_fraction = 0.002;
  p.range_noise_min_m = 0.015;
  p.feature_max_rms_sigmas = 0.0;
  p.small_piece_max_rms_sigmas = 3.0;
  p.split_threshold_m = 0.01;
  FeatureParams p_on = p;
  p_on.refill_max_rms_sigmas = 2.0;
  FeatureExtractor off(p), on(p_on);
  auto fs = std::make_unique<FeatureSet>();
  std::mt19937 rng(77);
  std::uniform_real_distribution<double> U(0.0, 1.0);
  std::normal_distribution<double> N(0.0, 0.01);
  const double step = kPi / 180.0;
  long points = 0, covered_off = 0, covered_on = 0;
  int features_on = 0, worst_points = 1000;
  double worst_rms = 0.0;
  for (int trial = 0; trial < 200; ++trial) {
    // The polyline: each face a line through the last corner at a random incidence.
    int np = 0;
    Vec2 corner(3.0, 0.0);
    int beam = 0;
    while (beam < 40) {
      const int nb = 1 + static_cast<int>(3 * U(rng));
      const double incidence = (U(rng) - 0.5) * 2.0 * 1.4;  // up to 80 deg
      corner *= 1.0 + 0.05 * (U(rng) - 0.5);  // faces need not meet: a step of up to 7.5 cm
      const double ray = std::atan2(corner.y(), corner.x());
      const Vec2 dir(std::cos(ray + kPi / 2 + incidence), std::sin(ray + kPi / 2 + incidence));
      for (int s = 1; s <= nb && beam < 40; ++s, ++beam) {
        const Vec2 u(std::cos(beam * step), std::sin(beam * step));
        // corner + t dir = r u  ->  r = cross(corner, dir) / cross(u, dir)
        const double den = u.x() * dir.y() - u.y() * dir.x();
        const double r = (corner.x() * dir.y() - corner.y() * dir.x()) / den;
        const double rn = std::clamp(r, 2.0, 4.0) + N(rng);
        fs->points[np] = rn * u;
        fs->point_beam[np] = static_cast<std::int16_t>(beam);
        fs->point_range_m[np] = static_cast<float>(rn);
        ++np;
        if (s == nb) corner = std::clamp(r, 2.0, 4.0) * u;
      }
    }
    auto cover = [&](FeatureExtractor& fx) {
      fs->point_count = np;
      REQUIRE(fx.extract_from_points(40, static_cast<std::uint64_t>(trial), *fs) == ExtractStatus::kOk);
      std::vector<char> in(40, 0);
      for (const Feature& f : fs->features())
        for (int b = f.first_beam; b <= f.last_beam; ++b) in[b] = 1;
      long n = 0;
      for (char c : in) n += c;
      return n;
    };
    points += np;
    covered_off += cover(off);
    covered_on += cover(on);
    for (const Feature& f : fs->features()) {
      ++features_on;
      worst_points = std::min(worst_points, f.point_count);
      // Over the point_count points nearest to it (the inliers its fit kept), as residual_rms_m.
      std::vector<double> d2;
      for (int k = f.first_point; k <= f.last_point; ++k) d2.push_back(std::pow(f.curve.distance(fs->points[k]), 2));
      std::sort(d2.begin(), d2.end());
      double s2 = 0.0;
      for (int k = 0; k < f.point_count; ++k) s2 += d2[k];
      worst_rms = std::max(worst_rms, std::sqrt(s2 / f.point_count));
    }
  }
  INFO("coverage off " << double(covered_off) / points << " on " << double(covered_on) / points << ", features "
                       << features_on << ", fewest points " << worst_points << ", worst rms " << worst_rms);
  CHECK(features_on > 0);
  CHECK(worst_points >= 3);
  CHECK(worst_rms <= 0.03 + 1e-9);
  // Measured: 0.937 without, 0.993 with (1714 features, the worst 3.0 cm RMS).
  CHECK(double(covered_on - covered_off) / points >= 0.04);
}
