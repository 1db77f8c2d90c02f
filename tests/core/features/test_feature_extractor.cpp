#include <catch2/catch.hpp>

#include <algorithm>
#include <cmath>
#include <cstdio>
#include <cstdlib>
#include <filesystem>
#include <memory>
#include <numbers>
#include <random>
#include <vector>

#include "core/features/feature_extractor.hpp"
#include "core/features/line_lmeds.hpp"
#include "hil_mocks/world/world.hpp"
#include "rt/alloc_counter.hpp"
#include "tests/support/shared_data.hpp"
#include "synthetic_scene.hpp"

using namespace splam::core;
using splam::test::Scene;
constexpr double kPi = std::numbers::pi;
const double kCurveMinSegmentM = FeatureParams{}.curve_min_segment_m;  // D_min

namespace {

struct Accuracy {
  std::vector<double> sample_dist;     // every 1 cm sample of the judged features
  std::vector<double> feature_rms;     // per judged feature
  long wall_beams = 0, covered_beams = 0;
  int circles = 0, circles_single_curve = 0;
  // Circle and arc runs whose beams one curve covers (at least 90% of them; the curve may go on
  // along a tangent wall), and runs seen as a zig-zag: two or more lines shorter than D_min.
  int circles_in_one_curve = 0, circles_zigzag = 0;
  // The same for arcs of radius over 3 m (element kind 3; the worlds' halls and ring corridors).
  int wide_arcs = 0, wide_arcs_in_one_curve = 0, wide_arcs_zigzag = 0;
  int segment_runs = 0, segment_runs_as_one_line = 0;
  int scans = 0;

  double rms() const {
    double s = 0;
    for (double d : sample_dist) s += d * d;
    return std::sqrt(s / std::max<std::size_t>(1, sample_dist.size()));
  }
  double quantile_dist(double q) const {
    std::vector<double> v = sample_dist;
    std::sort(v.begin(), v.end());
    return v.empty() ? 0.0 : v[static_cast<std::size_t>(q * (v.size() - 1))];
  }
  double median_feature_rms() const {
    std::vector<double> v = feature_rms;
    std::sort(v.begin(), v.end());
    return v.empty() ? 0.0 : v[v.size() / 2];
  }
};

// Judges one extraction against the truth (distance to walls in the world frame; the element hit
// per beam; the element's length, and whether it is a circle or a segment).
template <class DistFn, class LenFn, class KindFn>
void judge(const FeatureSet& fs, const Pose2& T_w_s, const LaserScan& scan, const std::vector<int>& hit,
           DistFn&& dist, LenFn&& element_length, KindFn&& element_kind, Accuracy& acc) {
  ++acc.scans;
  static std::array<Vec2, 4096> samples;
  std::vector<int> covered(scan.beam_count, -1);
  for (int f = 0; f < fs.count; ++f) {
    const Feature& F = fs.items[f];
    for (int b = F.first_beam; b <= F.last_beam; ++b) covered[b] = f;
    double max_range = 0.0;
    for (int k = F.first_point; k <= F.last_point; ++k) max_range = std::max<double>(max_range, fs.point_range_m[k]);
    if (F.point_count < 15 || max_range > 4.0) continue;
    const int n = F.curve.sample_equal_arclength(0.01, samples);
    double s2 = 0.0;
    for (int k = 0; k < n; ++k) {
      const double d = dist(T_w_s.transform(samples[k]));
      acc.sample_dist.push_back(d);
      s2 += d * d;
    }
    acc.feature_rms.push_back(std::sqrt(s2 / std::max(1, n)));
    if (std::getenv("FEAT_DEBUG") && acc.feature_rms.back() > 0.02)
      fprintf(stderr, "scan %d feature %d kind %d beams %d..%d pts %d ctrl %d rms_fit %.3f true_rms %.3f len %.2f\n",
              acc.scans, f, int(F.kind), F.first_beam, F.last_beam, F.point_count, F.curve.control_count(),
              F.residual_rms_m, acc.feature_rms.back(), F.length_m);
  }
  for (std::uint32_t b = 0; b < scan.beam_count; ++b) {
    if (hit[b] < 0 || scan.code[b] != kBeamValid || element_length(hit[b]) <= 0.5) continue;
    ++acc.wall_beams;
    acc.covered_beams += covered[b] >= 0 ? 1 : 0;
  }
  // Each feature's dominant element (the element most of its beams hit).
  std::vector<int> dominant(fs.count, -1);
  for (int f = 0; f < fs.count; ++f) {
    std::vector<int> votes;
    for (int b = fs.items[f].first_beam; b <= fs.items[f].last_beam; ++b)
      if (hit[b] >= 0) votes.push_back(hit[b]);
    if (votes.empty()) continue;
    std::sort(votes.begin(), votes.end());
    int best = votes[0], best_n = 0;
    for (std::size_t i = 0; i < votes.size();) {
      std::size_t j = i;
      while (j < votes.size() && votes[j] == votes[i]) ++j;
      if (static_cast<int>(j - i) > best_n) { best_n = static_cast<int>(j - i); best = votes[i]; }
      i = j;
    }
    dominant[f] = best;
  }
  // Contiguous runs of beams on one element, within 4 m, at least 30 beams: a circle must be one
  // curve feature, a straight wall one line feature.
  for (std::uint32_t b = 0; b < scan.beam_count;) {
    const int e = hit[b];
    std::uint32_t c = b;
    while (c < scan.beam_count && hit[c] == e && scan.code[c] == kBeamValid && scan.range_m[c] <= 4.0f) ++c;
    const int len = static_cast<int>(c - b);
    if (e >= 0 && len >= 30) {
      int n_feat = 0, n_kind = 0;
      const int kind = element_kind(e);  // 0 segment, 1 circle or arc (r <= 3 m), 2 other, 3 arc r > 3 m
      for (int f = 0; f < fs.count; ++f) {
        const Feature& F = fs.items[f];
        if (dominant[f] != e || F.last_beam < static_cast<int>(b) || F.first_beam >= static_cast<int>(c)) continue;
        ++n_feat;
        n_kind += (kind == 0 && F.kind == FeatureKind::kLine) || (kind == 1 && F.kind == FeatureKind::kCurve);
      }
      if (std::getenv("FEAT_DEBUG") && kind <= 1 && !(n_feat == 1 && n_kind == 1))
        fprintf(stderr, "scan %d element %d kind %d beams %u..%u: %d features, %d of the right kind\n", acc.scans, e,
                kind, b, c - 1, n_feat, n_kind);
      if (kind == 1 || kind == 3) {
        int best_cover = 0, short_lines = 0;
        for (int f = 0; f < fs.count; ++f) {
          const Feature& F = fs.items[f];
          const int lo = std::max<int>(F.first_beam, static_cast<int>(b));
          const int hi = std::min<int>(F.last_beam, static_cast<int>(c) - 1);
          if (hi < lo) continue;
          if (F.kind == FeatureKind::kCurve) best_cover = std::max(best_cover, hi - lo + 1);
          else short_lines += F.length_m < kCurveMinSegmentM;
        }
        const bool one_curve = best_cover >= 0.9 * len;
        if (kind == 1) {
          ++acc.circles;
          acc.circles_single_curve += n_feat == 1 && n_kind == 1;
          acc.circles_in_one_curve += one_curve;
          acc.circles_zigzag += short_lines >= 2;
        } else {
          ++acc.wide_arcs;
          acc.wide_arcs_in_one_curve += one_curve;
          acc.wide_arcs_zigzag += short_lines >= 2;
        }
        if (std::getenv("FEAT_DEBUG") && (!one_curve || short_lines >= 2))
          fprintf(stderr, "scan %d arc element %d beams %u..%u: best curve covers %d, %d short lines\n", acc.scans,
                  e, b, c - 1, best_cover, short_lines);
      } else if (kind == 0) {
        ++acc.segment_runs;
        acc.segment_runs_as_one_line += n_feat == 1 && n_kind == 1;
      }
    }
    b = std::max(c, b + 1);
  }
}

// A random room with corners, circles (r 0.3-3 m), an ellipse and an L-shaped corner piece.
Scene random_scene(std::mt19937& rng, Pose2& sensor) {
  std::uniform_real_distribution<double> U(0.0, 1.0);
  for (;;) {
    Scene s;
    const double hx = 3.0 + 3.0 * U(rng), hy = 3.0 + 3.0 * U(rng), rot = kPi * U(rng);
    const Pose2 room{0, 0, rot};
    const Vec2 c[4] = {room.transform({-hx, -hy}), room.transform({hx, -hy}), room.transform({hx, hy}),
                       room.transform({-hx, hy})};
    for (int i = 0; i < 4; ++i) s.segments.push_back({c[i], c[(i + 1) % 4]});
    sensor = Pose2{room.transform({(U(rng) - 0.5) * hx, (U(rng) - 0.5) * hy}).x(),
                   room.transform({0, 0}).y(), 2 * kPi * U(rng)};
    sensor.y_m = room.transform({(U(rng) - 0.5) * hx * 0.0, (U(rng) - 0.5) * hy}).y();
    struct Blob { Vec2 c; double r; };
    std::vector<Blob> blobs;
    auto inside_room = [&](Vec2 p, double r) {
      const Vec2 q = room.inverse_transform(p);
      return std::abs(q.x()) + r + 0.3 < hx && std::abs(q.y()) + r + 0.3 < hy;
    };
    auto place = [&](double r, Vec2& centre) {
      for (int t = 0; t < 50; ++t) {
        const double d = r + 0.6 + 3.0 * U(rng), a = 2 * kPi * U(rng);
        const Vec2 p = sensor.translation() + d * Vec2(std::cos(a), std::sin(a));
        if (!inside_room(p, r)) continue;
        bool ok = true;
        for (const Blob& b : blobs) ok = ok && (b.c - p).norm() > b.r + r + 0.3;
        if (!ok) continue;
        blobs.push_back({p, r});
        centre = p;
        return true;
      }
      return false;
    };
    const int circles = 1 + static_cast<int>(2 * U(rng));
    for (int i = 0; i < circles; ++i) {
      const double r = 0.3 + 2.7 * U(rng);
      Vec2 p;
      if (place(r, p)) s.ellipses.push_back({p, r, r, 0.0});
    }
    {
      const double a = 0.4 + 1.1 * U(rng), b = 0.3 + (a - 0.3) * U(rng);
      Vec2 p;
      if (place(a, p)) s.ellipses.push_back({p, a, b, kPi * U(rng)});
    }
    {
      const double l1 = 1.0 + U(rng), l2 = 1.0 + U(rng), th = 2 * kPi * U(rng), open = kPi / 3 + kPi / 3 * U(rng);
      Vec2 p;
      if (place(0.5 * std::max(l1, l2) + 0.1, p)) {
        const Vec2 v = p - 0.5 * l1 * Vec2(std::cos(th), std::sin(th));
        s.segments.push_back({v, v + l1 * Vec2(std::cos(th), std::sin(th))});
        s.segments.push_back({v, v + l2 * Vec2(std::cos(th + open), std::sin(th + open))});
      }
    }
    if (!inside_room(sensor.translation(), 0.5)) continue;
    return s;
  }
}

}  // namespace

TEST_CASE("random scenes of lines, corners, circles and ellipses are extracted accurately", "[features]") {
  std::mt19937 rng(20261212);
  auto fx = std::make_unique<FeatureExtractor>();
  auto fs = std::make_unique<FeatureSet>();
  auto scan = std::make_unique<LaserScan>();
  Accuracy acc;
  std::vector<int> hit;
  for (int trial = 0; trial < 150; ++trial) {
    Pose2 T;
    const Scene scene = random_scene(rng, T);
    splam::test::cast_scan([&](Vec2 o, double a, double m) { return scene.ray_cast(o, a, m); }, T, 0.01, rng,
                           *scan, &hit);
    scan->sequence = trial;
    if (std::getenv("FEAT_ONLY") && std::atoi(std::getenv("FEAT_ONLY")) != trial + 1) continue;
    REQUIRE(fx->extract(*scan, *fs) == ExtractStatus::kOk);
    judge(*fs, T, *scan, hit, [&](Vec2 p) { return scene.distance(p); },
          [&](int e) { return scene.element_length(e); },
          [&](int e) { return scene.is_circle(e) ? 1 : scene.is_ellipse(e) ? 2 : 0; }, acc);
  }
  INFO("samples " << acc.sample_dist.size() << " rms " << acc.rms() << " q99 " << acc.quantile_dist(0.99)
                  << " median feature rms " << acc.median_feature_rms() << " coverage "
                  << double(acc.covered_beams) / acc.wall_beams << " circles " << acc.circles_single_curve << "/"
                  << acc.circles << " in one curve " << acc.circles_in_one_curve << " zig-zag " << acc.circles_zigzag
                  << " segment runs " << acc.segment_runs_as_one_line << "/" << acc.segment_runs);
  CHECK(acc.sample_dist.size() > 10000);
  CHECK(acc.rms() <= 0.015);
  CHECK(acc.quantile_dist(0.99) <= 0.05);
  CHECK(acc.median_feature_rms() <= 0.01);
  CHECK(double(acc.covered_beams) / acc.wall_beams >= 0.95);
  CHECK(acc.circles >= 50);
  // Lines as lines, circles as single curves (measured 135 of 137, no zig-zag); a few grazing,
  // noisy views (1% noise at 4 m is 4 cm) are allowed to fail.
  CHECK(acc.circles_single_curve >= 0.97 * acc.circles);
  CHECK(acc.circles_zigzag == 0);
  CHECK(acc.segment_runs_as_one_line >= 0.98 * acc.segment_runs);
}

TEST_CASE("scans ray cast in the project's worlds are extracted accurately", "[features][worlds]") {
  const auto dir = splam::test::source_dir() / "config" / "worlds";
  std::vector<std::filesystem::path> files;
  for (const auto& e : std::filesystem::directory_iterator(dir))
    if (e.path().extension() == ".json") files.push_back(e.path());
  std::sort(files.begin(), files.end());
  REQUIRE(!files.empty());
  auto fx = std::make_unique<FeatureExtractor>();
  auto fs = std::make_unique<FeatureSet>();
  auto scan = std::make_unique<LaserScan>();
  std::mt19937 rng(4242);
  Accuracy acc;
  for (const auto& file : files) {
    const auto world = splam::hil::World::load_file(file);
    const auto& el = world.elements();
    auto length_of = [&](int e) {
      const auto& w = el[e];
      switch (w.type) {
        case splam::hil::WallType::kCircle: return 2 * kPi * w.radius_m;
        case splam::hil::WallType::kArc: return std::abs(w.end_deg - w.start_deg) * kPi / 180 * w.radius_m;
        default: {
          double L = 0;
          for (std::size_t i = 1; i < w.outline.size(); ++i) L += (w.outline[i] - w.outline[i - 1]).norm();
          return L;
        }
      }
    };
    auto kind_of = [&](int e) {
      const auto t = el[e].type;
      if (t == splam::hil::WallType::kSegment) return 0;
      if (t != splam::hil::WallType::kArc && t != splam::hil::WallType::kCircle) return 2;
      return el[e].radius_m <= 3.0 ? 1 : 3;  // the circles are 0.3-3 m
    };
    std::uniform_real_distribution<double> X(world.bounds().min.x(), world.bounds().max.x());
    std::uniform_real_distribution<double> Y(world.bounds().min.y(), world.bounds().max.y());
    std::uniform_real_distribution<double> A(-kPi, kPi);
    std::vector<int> hit;
    for (int n = 0, tries = 0; n < 40 && tries < 20000; ++tries) {
      const Pose2 T{X(rng), Y(rng), A(rng)};
      if (world.clearance_m(T.translation()) < 0.4) continue;
      // Inside the building: most beams hit something.
      int hits = 0;
      for (int k = 0; k < 16; ++k) hits += world.ray_cast(T.translation(), T.th_rad + k * 0.39, 5.6).has_value();
      if (hits < 12) continue;
      ++n;
      splam::test::cast_scan([&](Vec2 o, double a, double m) { return world.ray_cast(o, a, m); }, T, 0.01, rng,
                             *scan, &hit);
      scan->sequence = static_cast<std::uint64_t>(n);
      REQUIRE(fx->extract(*scan, *fs) == ExtractStatus::kOk);
      judge(*fs, T, *scan, hit, [&](Vec2 p) { return world.clearance_m(p); }, length_of, kind_of, acc);
    }
  }
  INFO("scans " << acc.scans << " samples " << acc.sample_dist.size() << " rms " << acc.rms() << " q99 "
                << acc.quantile_dist(0.99) << " median feature rms " << acc.median_feature_rms() << " coverage "
                << double(acc.covered_beams) / acc.wall_beams << " arcs " << acc.circles_single_curve << "/"
                << acc.circles << " in one curve " << acc.circles_in_one_curve << " zig-zag " << acc.circles_zigzag
                << " segment runs " << acc.segment_runs_as_one_line << "/" << acc.segment_runs);
  CHECK(acc.scans >= 40);
  CHECK(acc.rms() <= 0.015);
  CHECK(acc.quantile_dist(0.99) <= 0.05);
  CHECK(acc.median_feature_rms() <= 0.01);
  CHECK(double(acc.covered_beams) / acc.wall_beams >= 0.95);
  // Circles and arcs as single curves, with no zig-zag of short lines. The worlds round corners
  // with arcs tangent to their walls, and one curve often runs on along the wall (a smooth wall
  // and its corner as one curve): counted as one curve when a curve covers 90% of the arc's beams.
  // Arcs of radius over 3 m (halls, ring corridors of 5-8.2 m) bend less than the noise over a
  // short view (a 1 m piece of an 8 m arc has a 1.5 cm sagitta against 1-4 cm of noise): some
  // come out as a line or a curve and a line, never as a zig-zag. Measured at seed 4242: 33 of
  // 33 arcs and circles up to 3 m in one curve (32 as exactly one curve feature), 43 of 47 wider
  // arcs; with curves disabled, 18 of the 33 come out as zig-zags.
  CHECK(acc.circles >= 25);
  CHECK(acc.circles_in_one_curve >= 0.97 * acc.circles);
  CHECK(acc.circles_zigzag == 0);
  CHECK(acc.wide_arcs >= 15);
  CHECK(acc.wide_arcs_in_one_curve >= 0.85 * acc.wide_arcs);
  CHECK(acc.wide_arcs_zigzag == 0);
  // Walls as lines: a wall that runs on into a rounded corner is sometimes one curve with it.
  CHECK(acc.segment_runs_as_one_line >= 0.9 * acc.segment_runs);
  WARN("worlds: " << acc.scans << " scans, rms " << acc.rms() << " m, q99 " << acc.quantile_dist(0.99)
                  << " m, median feature rms " << acc.median_feature_rms() << " m, coverage "
                  << double(acc.covered_beams) / acc.wall_beams << ", arcs and circles up to 3 m in one curve "
                  << acc.circles_in_one_curve << "/" << acc.circles << " (exactly one curve feature "
                  << acc.circles_single_curve << ", zig-zags " << acc.circles_zigzag << "), wider arcs in one curve "
                  << acc.wide_arcs_in_one_curve << "/" << acc.wide_arcs << " (zig-zags " << acc.wide_arcs_zigzag
                  << "), segment runs as one line " << acc.segment_runs_as_one_line << "/" << acc.segment_runs);
}
