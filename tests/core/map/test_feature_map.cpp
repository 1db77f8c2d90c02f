#include <catch2/catch.hpp>
#include <array>
#include <cmath>
#include <random>
#include <vector>

#include "core/map/feature_map.hpp"
#include "rt/alloc_counter.hpp"

using namespace splam::core;

namespace {
std::vector<Vec2> line_points(Vec2 a, Vec2 b, int n, double noise = 0.0, unsigned seed = 1) {
  std::mt19937 rng(seed);
  std::normal_distribution<double> nd(0.0, noise > 0 ? noise : 1.0);
  const Vec2 d = (b - a).normalized();
  const Vec2 nrm(-d.y(), d.x());
  std::vector<Vec2> pts;
  for (int i = 0; i < n; ++i) {
    Vec2 p = a + (b - a) * (static_cast<double>(i) / (n - 1));
    if (noise > 0) p += nrm * nd(rng);
    pts.push_back(p);
  }
  return pts;
}
std::vector<Vec2> arc_points(Vec2 c, double r, double a0, double a1, int n) {
  std::vector<Vec2> pts;
  for (int i = 0; i < n; ++i) {
    const double a = a0 + (a1 - a0) * i / (n - 1);
    pts.push_back(c + r * Vec2(std::cos(a), std::sin(a)));
  }
  return pts;
}
}  // namespace

TEST_CASE("closest point on a polyline reports clamping at the ends", "[core][map]") {
  const std::vector<Vec2> poly{{0, 0}, {1, 0}, {2, 1}};
  auto c = closest_on_polyline(poly, {0.5, 0.3});
  CHECK(c.at_end == 0);
  CHECK(c.distance_m == Approx(0.3));
  CHECK(c.s_m == Approx(0.5));
  CHECK(c.normal.y() == Approx(1.0));
  c = closest_on_polyline(poly, {-0.5, 0.0});
  CHECK(c.at_end == -1);
  c = closest_on_polyline(poly, {3.0, 2.0});
  CHECK(c.at_end == 1);
  CHECK(c.s_m == Approx(1.0 + std::sqrt(2.0)));
  // The local search from a hint finds the same point.
  const auto full = closest_on_polyline(poly, {1.6, 0.2});
  const auto local = closest_on_polyline(poly, {1.6, 0.2}, 0);
  CHECK(local.segment == full.segment);
  CHECK(local.distance_m == Approx(full.distance_m));
}

TEST_CASE("a line is refined by averaging and extended without moving its old part", "[core][map]") {
  FeatureMap map;
  const auto first = line_points({0, 0}, {2, 0}, 80, 0.01, 1);
  const int s = map.add_line(first, 1);
  REQUIRE(s >= 0);
  const MapFeature& f = map.feature(s);
  CHECK(f.kind == MapFeatureKind::kLine);
  CHECK(f.length_m == Approx(2.0).margin(0.03));
  const Vec2 start = f.ends[0];
  // Seen again from 1.5 m to 4 m: the line now runs 0 .. 4 and its start has not moved.
  const auto second = line_points({1.5, 0}, {4, 0}, 100, 0.01, 2);
  REQUIRE(map.update_line(s, second, 2) == MapStatus::kOk);
  CHECK(f.ends[1].x() == Approx(4.0).margin(0.03));
  CHECK((f.ends[0] - start).norm() < 0.01);
  CHECK(f.observations == 2);
  CHECK(f.curve.control_count() == 2);
  CHECK((f.curve.front() - f.ends[0]).norm() < 1e-12);
  // Averaging: many noisy observations bring the line onto y = 0.
  for (int k = 0; k < 20; ++k) map.update_line(s, line_points({0, 0}, {4, 0}, 100, 0.02, 10 + k), 3 + k);
  CHECK(std::abs(f.ends[0].y()) < 0.005);
  CHECK(std::abs(f.ends[1].y()) < 0.005);
  CHECK(f.uncertainty_m < 0.01);
}

TEST_CASE("a curve is extended past its end and its old part stays", "[core][map]") {
  FeatureMap map;
  const Vec2 c{1.0, 1.0};
  const auto first = arc_points(c, 2.0, 0.0, 1.0, 40);
  const int s = map.add_curve(first, 1);
  REQUIRE(s >= 0);
  const double len0 = map.feature(s).length_m;
  CHECK(len0 == Approx(2.0).margin(0.01));
  const std::vector<Vec2> old(map.polyline(s).begin(), map.polyline(s).end());
  // Observed from 0.7 rad to 1.8 rad: it runs past the end by 0.8 rad = 1.6 m.
  const auto obs = arc_points(c, 2.0, 0.7, 1.8, 60);
  REQUIRE(map.update_curve(s, obs, 0.5, 2) == MapStatus::kOk);
  const MapFeature& f = map.feature(s);
  CHECK(f.length_m == Approx(3.6).margin(0.05));
  // Every old vertex is still on the circle, where it was (the observation agreed with it).
  for (const Vec2& v : old) CHECK(map.closest(s, v).distance_m < 0.002);
  // The new end is where the observation ended.
  const auto poly = map.polyline(s);
  CHECK((poly.back() - obs.back()).norm() < 0.01);
  CHECK((poly.front() - first.front()).norm() < 0.001);
  // The exported spline follows the polyline.
  for (double u = 0.05; u < 1.0; u += 0.1) CHECK(map.closest(s, f.curve.eval(u)).distance_m < 0.02);
}

TEST_CASE("a curve's parts count their own observations: an extended tip is young", "[core][map]") {
  FeatureMap map;
  const Vec2 c{1.0, 1.0};
  const int s = map.add_curve(arc_points(c, 2.0, 0.0, 1.0, 40), 1);
  REQUIRE(s >= 0);
  // Seen four more times over its first half, then once running 0.6 rad past its end.
  for (int k = 2; k <= 5; ++k) REQUIRE(map.update_curve(s, arc_points(c, 2.0, 0.0, 0.5, 30), 0.05, k) == MapStatus::kOk);
  REQUIRE(map.update_curve(s, arc_points(c, 2.0, 0.8, 1.6, 40), 0.05, 6) == MapStatus::kOk);
  const MapFeature& f = map.feature(s);
  CHECK(f.observations == 6);
  auto at = [&](double a) {
    const Vec2 p = c + 2.0 * Vec2(std::cos(a), std::sin(a));
    return map.observations_at(s, map.closest(s, p).segment);
  };
  CHECK(at(0.25) == Approx(5.0));  // created, then seen four times
  CHECK(at(0.9) == Approx(2.0));   // created, then seen by the last scan
  CHECK(at(1.4) == Approx(1.0));   // the tip that scan added
  // A line counts as a whole.
  const int l = map.add_line(line_points({0.0, -3.0}, {3.0, -3.0}, 30), 7);
  REQUIRE(l >= 0);
  REQUIRE(map.update_line(l, line_points({0.0, -3.0}, {1.0, -3.0}, 10), 8) == MapStatus::kOk);
  CHECK(map.observations_at(l, 0) == Approx(map.feature(l).observations));
}

TEST_CASE("a curve seen past its end as it bends round is extended, not folded back", "[core][map]") {
  // The map holds 0..200 deg of a circle; the observation runs from 150 to 300 deg. Where the two
  // map ends fall on the observation (the start is nearest the observation's far end on a circle)
  // gave the wrong direction: the overlap was appended reversed and the curve folded onto itself.
  FeatureMap map;
  const Vec2 c{0.0, 0.0};
  const double r = 1.0, deg = 3.14159265358979 / 180.0;
  const int s = map.add_curve(arc_points(c, r, 0.0, 200 * deg, 80), 1);
  REQUIRE(s >= 0);
  const auto obs = arc_points(c, r, 150 * deg, 300 * deg, 60);
  REQUIRE(map.update_curve(s, obs, 0.5, 2) == MapStatus::kOk);
  const auto poly = map.polyline(s);
  CHECK(map.feature(s).length_m == Approx(300 * deg * r).margin(0.05));
  // Every vertex on the circle, in order round it (no fold), the new end where the observation ended.
  double prev = -1.0;
  bool monotonic = true;
  for (const Vec2& v : poly) {
    CHECK(std::abs((v - c).norm() - r) < 0.005);
    double a = std::atan2(v.y(), v.x());
    if (a < -1e-9) a += 2.0 * 3.14159265358979;
    monotonic &= a > prev - 1e-9;
    prev = a;
  }
  CHECK(monotonic);
  CHECK((poly.back() - obs.back()).norm() < 0.02);
}

TEST_CASE("a curve at its vertex budget keeps every old vertex and grows no further", "[core][map]") {
  // Thinning the whole curve to make room moved the old part (its vertices, and the chords of a
  // bend by centimetres); the extension now stops at the budget.
  MapParams p;
  p.curve_vertices = 64;
  FeatureMap map(p);
  const Vec2 c{0.0, 0.0};
  const int s = map.add_curve(arc_points(c, 1.5, 0.0, 2.0, 80), 1);  // 3 m: 61 vertices of 5 cm
  REQUIRE(s >= 0);
  const std::vector<Vec2> old(map.polyline(s).begin(), map.polyline(s).end());
  REQUIRE(old.size() == 61);
  REQUIRE(map.update_curve(s, arc_points(c, 1.5, 1.5, 3.0, 60), 0.5, 2) == MapStatus::kOk);
  const auto poly = map.polyline(s);
  CHECK(static_cast<int>(poly.size()) <= p.curve_vertices);
  CHECK(map.feature(s).length_m > 3.0 + 0.1);  // what fitted was added at the end
  CHECK(map.feature(s).length_m < 3.0 + 0.05 * 4);
  // The old vertices are all still vertices, unmoved (the observation agreed with them).
  for (std::size_t i = 0; i < old.size(); ++i) CHECK((poly[i] - old[i]).norm() < 1e-3);
}

TEST_CASE("curve vertices average their own observations", "[core][map]") {
  // The gain is per vertex: an old part seen many times stays put while a new part still moves.
  FeatureMap map;
  const Vec2 c{0.0, 0.0};
  const int s = map.add_curve(arc_points(c, 2.0, 0.0, 1.0, 40), 1);
  REQUIRE(s >= 0);
  for (int k = 0; k < 30; ++k) REQUIRE(map.update_curve(s, arc_points(c, 2.0, 0.0, 1.0, 40), 0.0, 2 + k) == MapStatus::kOk);
  // Extended by an observation of 0.5 .. 1.5 rad, then one observation 4 cm further out.
  REQUIRE(map.update_curve(s, arc_points(c, 2.0, 0.5, 1.5, 40), 0.0, 40) == MapStatus::kOk);
  REQUIRE(map.update_curve(s, arc_points(c, 2.04, 0.0, 1.5, 60), 0.0, 41) == MapStatus::kOk);
  const auto poly = map.polyline(s);
  const Vec2 old_part = poly[5];                      // seen 32 times
  const Vec2 new_part = poly[poly.size() - 3];        // seen twice
  CHECK((old_part - c).norm() == Approx(2.0 + 0.04 / 33).margin(0.002));
  CHECK((new_part - c).norm() == Approx(2.02).margin(0.004));
}

TEST_CASE("the spatial index finds exactly the features near a box", "[core][map]") {
  MapParams p;
  p.capacity = 3000;
  FeatureMap map(p);
  std::mt19937 rng(3);
  std::uniform_real_distribution<double> U(-50.0, 50.0), A(0.0, 6.283), L(0.3, 6.0);
  for (int i = 0; i < 2500; ++i) {
    const Vec2 a(U(rng), U(rng));
    const double th = A(rng), len = L(rng);
    const Vec2 b = a + len * Vec2(std::cos(th), std::sin(th));
    REQUIRE(map.add_line(line_points(a, b, 10), 1) >= 0);
  }
  std::vector<int> out(4000);
  for (int q = 0; q < 50; ++q) {
    const Vec2 lo(U(rng), U(rng));
    const Vec2 hi = lo + Vec2(3.0, 2.0);
    const int n = map.query_box(lo, hi, out);
    std::vector<bool> found(p.capacity, false);
    for (int i = 0; i < n; ++i) found[out[i]] = true;
    // Every feature passing through the box is found (the index may add near misses, never misses).
    for (int s = 0; s < map.slot_count(); ++s) {
      const MapFeature& f = map.feature(s);
      if (!f.alive) continue;
      bool inside = false;
      for (int k = 0; k <= 100 && !inside; ++k) {
        const Vec2 pt = f.ends[0] + (f.ends[1] - f.ends[0]) * (k / 100.0);
        inside = pt.x() >= lo.x() && pt.x() <= hi.x() && pt.y() >= lo.y() && pt.y() <= hi.y();
      }
      if (inside) CHECK(found[s]);
    }
    CHECK(n < 200);  // and stays local
  }
}

TEST_CASE("a full map refuses, counts, and reuses freed slots", "[core][map]") {
  MapParams p;
  p.capacity = 3;
  p.curve_capacity = 1;
  FeatureMap map(p);
  std::vector<std::vector<Vec2>> lines;
  for (int i = 0; i < 6; ++i) lines.push_back(line_points({0, double(i)}, {1, double(i)}, 5));
  const auto arc = arc_points({0, 0}, 1.0, 0.0, 1.0, 10);
  splam::rt::AllocationScope scope;
  int ok = 0;
  MapStatus st = MapStatus::kOk;
  for (int i = 0; i < 5; ++i) ok += map.add_line(lines[i], 1, &st) >= 0;
  CHECK(ok == 3);
  CHECK(st == MapStatus::kFull);
  CHECK(map.refused() == 2);
  CHECK(map.full());
  CHECK(map.size() == 3);
  map.remove(1);
  CHECK(map.size() == 2);
  const int s = map.add_curve(arc, 2);
  CHECK(s == 1);
  CHECK(map.feature(s).id == 3);  // ids are never reused
  CHECK(map.add_line(lines[5], 2) < 0);
  CHECK(scope.count() == 0);
}

TEST_CASE("merging two overlapping lines keeps one with both extents", "[core][map]") {
  FeatureMap map;
  const int a = map.add_line(line_points({0, 0}, {3, 0}, 50), 1);
  const int b = map.add_line(line_points({2, 0.01}, {5, 0.01}, 50), 1);
  map.merge(a, b);
  CHECK(map.size() == 1);
  CHECK_FALSE(map.feature(b).alive);
  const MapFeature& f = map.feature(a);
  CHECK(f.length_m == Approx(5.0).margin(0.02));
  CHECK(f.observations == 2);
  std::vector<int> out(16);
  CHECK(map.query_box({4.5, -0.5}, {4.6, 0.5}, out) == 1);
  CHECK(out[0] == a);
}

// End marks (EndMark, observe_end / find_mark): where walls really end, kept on map features.

namespace {

/// The mark of `slot` at p facing `out` (it must be there).
const EndMark& mark_near(const FeatureMap& map, int slot, const Vec2& p, const Vec2& out) {
  const int k = map.find_mark(slot, p, out, 0.1);
  REQUIRE(k >= 0);
  return map.feature(slot).marks[static_cast<std::size_t>(k)];
}

}  // namespace

TEST_CASE("an end observed near a line's end makes a mark and repeated observations average it", "[core][map][ends]") {
  FeatureMap map;
  const int s = map.add_line(line_points({0, 0}, {3, 0}, 60), 1);
  REQUIRE(s >= 0);
  const Vec2 out(1.0, 0.0);
  // A first observation 5 cm short of the line's end (within end_mark_tolerance_m): a new mark.
  REQUIRE(map.observe_end(s, {2.95, 0.01}, out, 0.02));
  const MapFeature& f = map.feature(s);
  int marks = 0;
  for (const EndMark& m : f.marks) marks += m.weight > 0.0;
  CHECK(marks == 1);
  const int k = map.find_mark(s, {2.95, 0.0}, out, 0.1);
  REQUIRE(k >= 0);
  CHECK(f.marks[k].observations == 1);
  CHECK((f.marks[k].p - Vec2(2.95, 0.01)).norm() < 1e-9);
  // Observations scattered about x = 3.0 with equal sigmas: the mark converges to their mean.
  std::mt19937 rng(5);
  std::normal_distribution<double> nd(0.0, 0.02);
  double sx = 2.95, sy = 0.01;
  const int n = 30;  // below end_mark_observations_cap: a plain weighted mean
  for (int i = 1; i < n; ++i) {
    const Vec2 p(3.0 + nd(rng), 0.3 * nd(rng));
    sx += p.x();
    sy += p.y();
    REQUIRE(map.observe_end(s, p, out, 0.02));
  }
  CHECK(f.marks[k].observations == n);
  CHECK(f.marks[k].p.x() == Approx(sx / n).margin(1e-9));
  CHECK(f.marks[k].p.y() == Approx(sy / n).margin(1e-9));
  CHECK(f.marks[k].weight == Approx(n / (0.02 * 0.02)).epsilon(1e-9));
  marks = 0;
  for (const EndMark& m : f.marks) marks += m.weight > 0.0;
  CHECK(marks == 1);
}

TEST_CASE("an end mark whose observations scatter beyond their sigmas is trusted less", "[core][map][ends]") {
  FeatureMap map;
  const int s = map.add_line(line_points({0, 0}, {3, 0}, 60), 1);
  const int t = map.add_line(line_points({0, 1}, {3, 1}, 60), 1);
  REQUIRE(s >= 0);
  REQUIRE(t >= 0);
  const Vec2 out(1.0, 0.0);
  const double sigma = 0.01;
  // s: an end seen where it is, within its sigmas. t: one that moves with the viewpoint, 5 sigmas
  // either way (a wall end half hidden behind another wall's corner).
  std::mt19937 rng(11);
  std::normal_distribution<double> nd(0.0, sigma);
  for (int i = 0; i < 20; ++i) {
    REQUIRE(map.observe_end(s, {3.0 + nd(rng), 0.0}, out, sigma));
    REQUIRE(map.observe_end(t, {3.0 + (i % 2 == 0 ? 5.0 : -5.0) * sigma, 1.0}, out, sigma));
  }
  const EndMark& ms = mark_near(map, s, {3.0, 0.0}, out);
  const EndMark& mt = mark_near(map, t, {3.0, 1.0}, out);
  // Both averaged 20 observations of the same sigma: the same weight.
  CHECK(ms.weight == Approx(20.0 / (sigma * sigma)));
  CHECK(mt.weight == Approx(20.0 / (sigma * sigma)));
  // Consistent: the variance stays that of the weighted mean (at most a chance excess).
  CHECK(ms.variance_m2() == Approx(1.0 / ms.weight).epsilon(0.6));
  CHECK(ms.variance_m2() >= 1.0 / ms.weight);
  // Scattered by 5 sigmas: some 25 times the variance (sum of w d^2 over the degrees of freedom).
  CHECK(mt.variance_m2() > 20.0 / mt.weight);
  CHECK(mt.variance_m2() < 30.0 / mt.weight);
  // A single observation has no scatter to judge by.
  const int u = map.add_line(line_points({0, 2}, {3, 2}, 60), 1);
  REQUIRE(map.observe_end(u, {3.0, 2.0}, out, sigma));
  const EndMark& mu = mark_near(map, u, {3.0, 2.0}, out);
  CHECK(mu.variance_m2() == Approx(sigma * sigma));
}

TEST_CASE("an end mark's scatter fades with its old observations", "[core][map][ends]") {
  MapParams mp;
  mp.end_mark_observations_cap = 10.0;
  FeatureMap map(mp);
  const int s = map.add_line(line_points({0, 0}, {3, 0}, 60), 1);
  const Vec2 out(1.0, 0.0);
  const double sigma = 0.01;
  // First a viewpoint that misplaces the end by 5 sigmas either way, then 100 views that agree.
  for (int i = 0; i < 10; ++i) REQUIRE(map.observe_end(s, {3.0 + (i % 2 == 0 ? 0.05 : -0.05), 0.0}, out, sigma));
  const EndMark& m = mark_near(map, s, {3.0, 0.0}, out);
  CHECK(m.variance_m2() > 10.0 / m.weight);
  for (int i = 0; i < 100; ++i) REQUIRE(map.observe_end(s, {3.0, 0.0}, out, sigma));
  CHECK(m.variance_m2() < 1.5 / m.weight);
  CHECK(m.weight <= 11.0 / (sigma * sigma));
}

TEST_CASE("an end observed in the middle of a line or off it makes no mark", "[core][map][ends]") {
  FeatureMap map;
  const int s = map.add_line(line_points({0, 0}, {3, 0}, 60), 1);
  REQUIRE(s >= 0);
  CHECK_FALSE(map.observe_end(s, {1.5, 0.0}, {1.0, 0.0}, 0.02));   // the middle
  CHECK_FALSE(map.observe_end(s, {2.7, 0.0}, {1.0, 0.0}, 0.02));   // 0.3 m short of the end
  CHECK_FALSE(map.observe_end(s, {3.0, 0.5}, {1.0, 0.0}, 0.02));   // off the line
  CHECK_FALSE(map.observe_end(s, {3.0, 0.0}, {1.0, 0.0}, 0.0));    // no sigma: not located
  for (const EndMark& m : map.feature(s).marks) CHECK(m.weight == 0.0);
  // One mark per end: a second mark facing the same way is refused, the other end takes one.
  REQUIRE(map.observe_end(s, {3.0, 0.0}, {1.0, 0.0}, 0.02));
  // An end facing +x near the start: that way is marked already (at the other end).
  CHECK_FALSE(map.observe_end(s, {0.1, 0.0}, {1.0, 0.0}, 0.02));
  REQUIRE(map.observe_end(s, {0.0, 0.0}, {-1.0, 0.0}, 0.02));
  int marks = 0;
  for (const EndMark& m : map.feature(s).marks) marks += m.weight > 0.0;
  CHECK(marks == 2);
}

TEST_CASE("a line extended well past its end mark drops the mark", "[core][map][ends]") {
  FeatureMap map;
  const int s = map.add_line(line_points({0, 0}, {3, 0}, 60), 1);
  REQUIRE(s >= 0);
  REQUIRE(map.observe_end(s, {3.0, 0.0}, {1.0, 0.0}, 0.02));
  REQUIRE(map.observe_end(s, {0.0, 0.0}, {-1.0, 0.0}, 0.02));
  // Grown by 10 cm (within end_mark_tolerance_m): both marks stay.
  REQUIRE(map.update_line(s, line_points({2.0, 0}, {3.1, 0}, 30), 2) == MapStatus::kOk);
  CHECK(map.find_mark(s, {3.0, 0.0}, {1.0, 0.0}, 0.05) >= 0);
  CHECK(map.find_mark(s, {0.0, 0.0}, {-1.0, 0.0}, 0.05) >= 0);
  // Grown by a metre past it: the wall did not end there; the mark goes, the other stays.
  REQUIRE(map.update_line(s, line_points({2.0, 0}, {4.0, 0}, 50), 3) == MapStatus::kOk);
  CHECK(map.find_mark(s, {3.0, 0.0}, {1.0, 0.0}, 0.5) < 0);
  CHECK(map.find_mark(s, {0.0, 0.0}, {-1.0, 0.0}, 0.05) >= 0);
  // The new end can hold a mark again.
  CHECK(map.observe_end(s, {4.0, 0.0}, {1.0, 0.0}, 0.02));
}

TEST_CASE("find_mark respects the direction and the gate", "[core][map][ends]") {
  FeatureMap map;
  const int s = map.add_line(line_points({0, 0}, {3, 0}, 60), 1);
  REQUIRE(s >= 0);
  REQUIRE(map.observe_end(s, {3.0, 0.0}, {1.0, 0.0}, 0.02));
  CHECK(map.find_mark(s, {3.05, 0.0}, {1.0, 0.0}, 0.1) >= 0);
  CHECK(map.find_mark(s, {3.05, 0.0}, {1.0, 0.0}, 0.04) < 0);   // outside the gate
  CHECK(map.find_mark(s, {3.0, 0.0}, {-1.0, 0.0}, 0.1) < 0);    // facing the other way
  CHECK(map.find_mark(s, {3.0, 0.0}, {0.0, 1.0}, 0.1) < 0);     // across
  // Within about 37 deg of the mark's direction it still matches.
  CHECK(map.find_mark(s, {3.0, 0.0}, Vec2(std::cos(0.5), std::sin(0.5)), 0.1) >= 0);
  CHECK(map.find_mark(s, {3.0, 0.0}, Vec2(std::cos(0.75), std::sin(0.75)), 0.1) < 0);
}

TEST_CASE("merging two collinear lines keeps their outer end marks", "[core][map][ends]") {
  // Two pieces of one wall either side of a doorway, each with both jambs marked; merged (as the
  // localizer may merge collinear lines), the marks at the merged line's ends must survive.
  FeatureMap map;
  const int a = map.add_line(line_points({0, 0}, {3, 0}, 60), 1);
  const int b = map.add_line(line_points({4, 0}, {6, 0}, 40), 1);
  REQUIRE(map.observe_end(a, {0.0, 0.0}, {-1.0, 0.0}, 0.02));
  REQUIRE(map.observe_end(a, {3.0, 0.0}, {1.0, 0.0}, 0.02));
  REQUIRE(map.observe_end(b, {4.0, 0.0}, {-1.0, 0.0}, 0.02));
  REQUIRE(map.observe_end(b, {6.0, 0.0}, {1.0, 0.0}, 0.02));
  map.merge(a, b);
  REQUIRE(map.size() == 1);
  CHECK(map.find_mark(a, {0.0, 0.0}, {-1.0, 0.0}, 0.05) >= 0);
  CHECK(map.find_mark(a, {6.0, 0.0}, {1.0, 0.0}, 0.05) >= 0);
  // The jambs now inside the merged line are gone.
  CHECK(map.find_mark(a, {3.0, 0.0}, {1.0, 0.0}, 0.5) < 0);
  CHECK(map.find_mark(a, {4.0, 0.0}, {-1.0, 0.0}, 0.5) < 0);
}

TEST_CASE("merging a line into one marked at the same end averages the two marks", "[core][map][ends]") {
  FeatureMap map;
  const int a = map.add_line(line_points({0, 0}, {3, 0}, 60), 1);
  const int b = map.add_line(line_points({1, 0}, {3.02, 0}, 40), 1);
  REQUIRE(map.observe_end(a, {0.0, 0.0}, {-1.0, 0.0}, 0.02));
  REQUIRE(map.observe_end(a, {3.0, 0.0}, {1.0, 0.0}, 0.02));
  REQUIRE(map.observe_end(b, {3.02, 0.0}, {1.0, 0.0}, 0.02));
  map.merge(a, b);
  REQUIRE(map.size() == 1);
  const int k = map.find_mark(a, {3.0, 0.0}, {1.0, 0.0}, 0.05);
  REQUIRE(k >= 0);
  CHECK(map.feature(a).marks[k].observations == 2);
  CHECK(map.feature(a).marks[k].p.x() == Approx(3.01).margin(1e-6));
  CHECK(map.find_mark(a, {0.0, 0.0}, {-1.0, 0.0}, 0.05) >= 0);
}

TEST_CASE("a feature moved rigidly keeps its shape, its line model and its marks, and is found at its new place", "[core][map]") {
  FeatureMap map;
  const int line = map.add_line(line_points({0, 0}, {3, 0}, 30, 0.002), 1);
  const int curve = map.add_curve(arc_points({5, 5}, 2.0, 0.0, 1.5, 60), 1);
  REQUIRE(line >= 0);
  REQUIRE(curve >= 0);
  REQUIRE(map.observe_end(line, {3.0, 0.0}, {1.0, 0.0}, 0.01));
  const std::vector<Vec2> before(map.polyline(curve).begin(), map.polyline(curve).end());
  const Pose2 T{10.0, -2.0, 0.5};
  map.transform(line, T);
  map.transform(curve, T);
  const MapFeature& fl = map.feature(line);
  CHECK((fl.ends[0] - T.transform({0, 0})).norm() < 0.01);
  CHECK((fl.ends[1] - T.transform({3, 0})).norm() < 0.01);
  const EndMark& mk = fl.marks[0].weight > 0.0 ? fl.marks[0] : fl.marks[1];
  REQUIRE(mk.weight > 0.0);
  CHECK((mk.p - T.transform({3, 0})).norm() < 1e-9);
  CHECK((mk.out - Vec2(std::cos(0.5), std::sin(0.5))).norm() < 1e-9);
  const auto poly = map.polyline(curve);
  REQUIRE(poly.size() == before.size());
  for (std::size_t i = 0; i < poly.size(); ++i) CHECK((poly[i] - T.transform(before[i])).norm() < 1e-9);
  // The moments moved too: more points on the moved line refine it in place.
  REQUIRE(map.update_line(line, line_points(T.transform({0.5, 0}), T.transform({2.5, 0}), 20), 2) == MapStatus::kOk);
  CHECK(map.closest(line, T.transform({1.5, 0.0})).distance_m < 0.005);
  // The index follows: nothing at the old place, both at the new one.
  std::array<int, 8> out{};
  CHECK(map.query_box({-0.5, -0.5}, {3.5, 0.5}, out) == 0);
  const Vec2 c = T.transform({1.5, 0.0});
  CHECK(map.query_box(c - Vec2(0.2, 0.2), c + Vec2(0.2, 0.2), out) == 1);
  CHECK(out[0] == line);
}

TEST_CASE("a feature deformed point by point follows each part's correction", "[core][map]") {
  FeatureMap map;
  const int curve = map.add_curve(line_points({0, 0}, {4, 0.0}, 80), 1);
  REQUIRE(curve >= 0);
  // Left of x = 2 stays; right of it moves up by 5 cm.
  map.deform(curve, [](const Vec2& p) { return p.x() < 2.0 ? Pose2{} : Pose2{0.0, 0.05, 0.0}; });
  CHECK(map.closest(curve, {1.0, 0.0}).distance_m < 1e-6);
  CHECK(map.closest(curve, {3.0, 0.05}).distance_m < 1e-6);
  CHECK(map.closest(curve, {3.0, 0.0}).distance_m > 0.04);
  // A line turns and shifts as a whole so that its ends go where their corrections take them.
  const int line = map.add_line(line_points({0, 10}, {2, 10}, 20), 1);
  map.deform(line, [](const Vec2& p) { return p.x() < 1.0 ? Pose2{0.0, 0.0, 0.0} : Pose2{0.0, 0.02, 0.0}; });
  CHECK((map.feature(line).ends[0] - Vec2(0.0, 10.0)).norm() < 1e-3);
  CHECK((map.feature(line).ends[1] - Vec2(2.0, 10.02)).norm() < 1e-3);
}
