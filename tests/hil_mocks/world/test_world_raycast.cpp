// Ray casting against hand-computed hits for each primitive, against an independent brute force
// and against densely sampled B-splines; disk collision and clearance.
#include <catch2/catch.hpp>

#include <cmath>
#include <numbers>
#include <random>
#include <string>

#include "hil_mocks/world/world.hpp"
#include "rt/alloc_counter.hpp"
#include "tests/hil_mocks/world/world_test_util.hpp"

using splam::core::Vec2;
using splam::hil::World;
using splam::test::boxed_world;
constexpr double kPi = std::numbers::pi;
constexpr double kDeg = kPi / 180.0;

TEST_CASE("segment hits at the hand-computed range and incidence", "[hil][world]") {
  const World w = boxed_world(R"({"type": "segment", "from": [7, 3], "to": [7, 7], "id": "seg"})");
  auto h = w.ray_cast({5, 5}, 0.0, 5.6);
  REQUIRE(h);
  CHECK(h->range_m == Approx(2.0));
  CHECK(h->element == 1);
  CHECK(h->incidence_rad == Approx(0.0).margin(1e-9));
  h = w.ray_cast({5, 5}, 45 * kDeg, 5.6);  // the segment's end (7, 7)
  REQUIRE(h);
  CHECK(h->range_m == Approx(2.0 * std::sqrt(2.0)));
  CHECK(h->element == 1);
  CHECK(h->incidence_rad == Approx(kPi / 4));
  h = w.ray_cast({5, 5}, 60 * kDeg, 20.0);  // passes above the segment, hits the box top y = 10
  REQUIRE(h);
  CHECK(h->element == 0);
  CHECK(h->range_m == Approx(5.0 / std::sin(60 * kDeg)));
  CHECK(h->incidence_rad == Approx(30 * kDeg));
  // Behind the origin: the wall at x = 7 is not seen looking the other way.
  h = w.ray_cast({5, 5}, kPi, 20.0);
  REQUIRE(h);
  CHECK(h->element == 0);
  CHECK(h->range_m == Approx(5.0));
}

TEST_CASE("polyline: each piece and the closing piece are hit", "[hil][world]") {
  const World w = boxed_world(
      R"({"type": "polyline", "points": [[6, 6], [8, 6], [8, 8]], "closed": true, "id": "tri"})");
  auto h = w.ray_cast({7, 2}, kPi / 2, 9.0);  // up x = 7 hits the piece y = 6
  REQUIRE(h);
  CHECK(h->range_m == Approx(4.0));
  CHECK(h->element == 1);
  h = w.ray_cast({9, 7}, kPi, 9.0);  // left along y = 7 hits x = 8
  REQUIRE(h);
  CHECK(h->range_m == Approx(1.0));
  h = w.ray_cast({5, 9}, -kPi / 2, 9.0);  // down x = 5 misses the triangle: floor at y = 0
  REQUIRE(h);
  CHECK(h->element == 0);
  CHECK(h->range_m == Approx(9.0));
  h = w.ray_cast({6.5, 9}, -kPi / 2, 9.0);  // the closing piece (8,8)-(6,6) at x = 6.5: y = 6.5
  REQUIRE(h);
  CHECK(h->element == 1);
  CHECK(h->range_m == Approx(2.5));
  CHECK(h->incidence_rad == Approx(kPi / 4));
}

TEST_CASE("arc: hits inside its span and passes through outside it", "[hil][world]") {
  const World w = boxed_world(
      R"({"type": "arc", "center": [5, 5], "radius": 2, "start_deg": 0, "end_deg": 90, "id": "a"})", {2, 2});
  auto h = w.ray_cast({5, 5}, 45 * kDeg, 9.0);
  REQUIRE(h);
  CHECK(h->range_m == Approx(2.0));
  CHECK(h->element == 1);
  CHECK(h->incidence_rad == Approx(0.0).margin(1e-7));
  // From the centre at 180 deg: outside the span, so the box wall at x = 0.
  h = w.ray_cast({5, 5}, kPi, 9.0);
  REQUIRE(h);
  CHECK(h->element == 0);
  CHECK(h->range_m == Approx(5.0));
  // From outside: the near crossing (3, 5) is outside the span, the far one (7, 5) is inside.
  h = w.ray_cast({1, 5}, 0.0, 9.0);
  REQUIRE(h);
  CHECK(h->element == 1);
  CHECK(h->range_m == Approx(6.0));
  // A chord y = 6 from the left: crossings at x = 5 -/+ sqrt(3); only the right one is in span.
  h = w.ray_cast({1, 6}, 0.0, 9.0);
  REQUIRE(h);
  CHECK(h->range_m == Approx(4.0 + std::sqrt(3.0)));
  CHECK(h->incidence_rad == Approx(30 * kDeg));
  // An arc with a span across 0 deg (negative start).
  const World w2 = boxed_world(
      R"({"type": "arc", "center": [5, 5], "radius": 2, "start_deg": -30, "end_deg": 30})", {2, 2});
  h = w2.ray_cast({5, 5}, -20 * kDeg, 9.0);
  REQUIRE(h);
  CHECK(h->range_m == Approx(2.0));
  h = w2.ray_cast({5, 5}, -40 * kDeg, 20.0);
  REQUIRE(h);
  CHECK(h->element == 0);
}

TEST_CASE("circle from outside and from inside", "[hil][world]") {
  const World w = boxed_world(R"({"type": "circle", "center": [5, 5], "radius": 1, "id": "col"})", {2, 2});
  auto h = w.ray_cast({1, 5}, 0.0, 9.0);
  REQUIRE(h);
  CHECK(h->range_m == Approx(3.0));
  CHECK(h->element == 1);
  CHECK(h->incidence_rad == Approx(0.0).margin(1e-9));
  h = w.ray_cast({5, 5}, 1.234, 9.0);
  REQUIRE(h);
  CHECK(h->range_m == Approx(1.0));
  h = w.ray_cast({5, 5.5}, 0.0, 9.0);
  REQUIRE(h);
  CHECK(h->range_m == Approx(std::sqrt(0.75)));
  CHECK(h->incidence_rad == Approx(30 * kDeg));
  // A tangent-missing ray: y = 6.01 passes above the column.
  h = w.ray_cast({1, 6.01}, 0.0, 20.0);
  REQUIRE(h);
  CHECK(h->element == 0);
  CHECK(h->range_m == Approx(9.0));
}

TEST_CASE("max range: a wall beyond it is no hit", "[hil][world]") {
  const World w = boxed_world("");
  CHECK_FALSE(w.ray_cast({5, 5}, 0.0, 4.99));
  auto h = w.ray_cast({5, 5}, 0.0, 5.01);
  REQUIRE(h);
  CHECK(h->range_m == Approx(5.0));
  CHECK_FALSE(w.ray_cast({5, 5}, 0.0, 0.0));
  // Rays from outside the walls' grid come in and hit the outer wall.
  h = w.ray_cast({-20, 5}, 0.0, 30.0);
  REQUIRE(h);
  CHECK(h->range_m == Approx(20.0));
  CHECK_FALSE(w.ray_cast({-20, 5}, kPi, 300.0));
}

TEST_CASE("bspline of degree 1 is its control polygon", "[hil][world]") {
  const char* pts = R"([[2, 2], [8, 3], [6, 8], [3, 7]])";
  const World spline = boxed_world(std::string(R"({"type": "bspline", "degree": 1, "control_points": )") + pts + "}",
                                   {5, 5});
  const World poly = boxed_world(std::string(R"({"type": "polyline", "points": )") + pts + "}", {5, 5});
  int hits_on_curve = 0;
  for (int k = 0; k < 720; ++k) {
    const double a = k * 0.5 * kDeg;
    const auto hs = spline.ray_cast({5, 5}, a, 20.0), hp = poly.ray_cast({5, 5}, a, 20.0);
    REQUIRE(hs.has_value() == hp.has_value());
    if (!hs) continue;
    CHECK(hs->range_m == Approx(hp->range_m).margin(1e-9));
    CHECK(hs->element == hp->element);
    hits_on_curve += hs->element == 1;
  }
  CHECK(hits_on_curve > 300);
}

TEST_CASE("bspline of degree 3 agrees with dense sampling within 1 mm", "[hil][world]") {
  const std::vector<Vec2> ctrl{{1.5, 5}, {2, 9}, {5, 9.5}, {9, 8}, {8.5, 3}, {6, 1}, {3, 2}};
  // The clamped curve starts and ends at the end control points.
  CHECK((splam::hil::bspline_point(ctrl, 3, 0.0) - ctrl.front()).norm() < 1e-12);
  CHECK((splam::hil::bspline_point(ctrl, 3, 1.0) - ctrl.back()).norm() < 1e-12);
  std::string cps = "[", dense = "[";
  for (std::size_t k = 0; k < ctrl.size(); ++k)
    cps += (k ? ", [" : "[") + std::to_string(ctrl[k].x()) + ", " + std::to_string(ctrl[k].y()) + "]";
  cps += "]";
  // 5000 chords of under 1 cm on curvature radii over 1 m: within 0.02 mm of the curve.
  for (int k = 0; k <= 5000; ++k) {
    const Vec2 p = splam::hil::bspline_point(ctrl, 3, k / 5000.0);
    char buf[80];
    std::snprintf(buf, sizeof buf, "%s[%.9f, %.9f]", k ? ", " : "", p.x(), p.y());
    dense += buf;
  }
  dense += "]";
  const World spline = boxed_world(R"({"type": "bspline", "control_points": )" + cps + "}", {5, 5});
  const World sampled = boxed_world(R"({"type": "polyline", "points": )" + dense + "}", {5, 5});
  int compared = 0;
  for (int k = 0; k < 1800; ++k) {
    const double a = k * 0.2 * kDeg;
    const auto hs = spline.ray_cast({5, 5}, a, 20.0), hd = sampled.ray_cast({5, 5}, a, 20.0);
    REQUIRE(hs);
    REQUIRE(hd);
    CHECK(hs->element == hd->element);
    if (hd->element != 1 || hd->incidence_rad > 60 * kDeg) continue;
    CHECK(std::abs(hs->range_m - hd->range_m) < 0.001);
    ++compared;
  }
  CHECK(compared > 1000);
}

TEST_CASE("ray_cast matches a brute force over every primitive in every shipped world", "[hil][world]") {
  for (const auto& path : splam::test::shipped_worlds()) {
    INFO(path.string());
    const World w = World::load_file(path);
    std::mt19937 rng(7);
    std::uniform_real_distribution<double> ux(w.bounds().min.x() - 2, w.bounds().max.x() + 2);
    std::uniform_real_distribution<double> uy(w.bounds().min.y() - 2, w.bounds().max.y() + 2);
    std::uniform_real_distribution<double> ua(-kPi, kPi);
    for (int k = 0; k < 4000; ++k) {
      const Vec2 o(ux(rng), uy(rng));
      const double a = ua(rng), max_r = k % 2 ? 5.6 : 60.0;
      const auto h = w.ray_cast(o, a, max_r);
      const auto b = splam::test::brute_force_cast(w, o, a, max_r);
      REQUIRE(h.has_value() == b.has_value());
      if (h) CHECK(h->range_m == Approx(b->range_m).margin(1e-9));
    }
  }
}

TEST_CASE("ray_cast allocates nothing", "[hil][world]") {
  const World w = World::load_file(splam::test::source_dir() / "config/worlds/corridors.json");
  const Vec2 o = w.start().translation();
  double sum = 0.0;
  splam::rt::AllocationScope scope;
  for (int k = 0; k < 682; ++k)
    if (const auto h = w.ray_cast(o, -2.0857 + k * 0.00613, 5.6)) sum += h->range_m;
  CHECK(scope.count() == 0);
  CHECK(sum > 0.0);
}

TEST_CASE("disk collision and clearance", "[hil][world]") {
  const World w = boxed_world(R"({"type": "circle", "center": [5, 5], "radius": 1})", {2, 2});
  CHECK_FALSE(w.disk_collides({2, 2}));
  CHECK(w.disk_collides({0.2, 5}));            // 0.2 m from the box wall
  CHECK_FALSE(w.disk_collides({0.3, 5}));
  CHECK(w.disk_collides({6.2, 5}));            // 0.2 m outside the column
  CHECK_FALSE(w.disk_collides({6.3, 5}));
  CHECK(w.disk_collides({5, 5}, 1.0));         // inside the column, touching it
  CHECK_FALSE(w.disk_collides({5, 5}, 0.9));
  int el = -7;
  CHECK(w.clearance_m({3.5, 3.5}, &el) == Approx(std::hypot(1.5, 1.5) - 1.0));
  CHECK(el == 1);
  CHECK(w.clearance_m({0.5, 9}, &el) == Approx(0.5));
  CHECK(el == 0);
  CHECK(w.clearance_m({-3, 5}) == Approx(3.0));  // outside the grid
  // Clearance against a brute force at random points of a shipped world.
  const World c = World::load_file(splam::test::source_dir() / "config/worlds/corridors.json");
  std::mt19937 rng(3);
  std::uniform_real_distribution<double> ux(c.bounds().min.x() - 1, c.bounds().max.x() + 1);
  std::uniform_real_distribution<double> uy(c.bounds().min.y() - 1, c.bounds().max.y() + 1);
  for (int k = 0; k < 3000; ++k) {
    const Vec2 p(ux(rng), uy(rng));
    const double d = c.clearance_m(p);
    CHECK(d == Approx(splam::test::brute_force_clearance(c, p)).margin(1e-12));
    CHECK(c.disk_collides(p, 0.26) == (d <= 0.26));
  }
}

TEST_CASE("an arc's span test agrees with angles for short, half, long and full spans", "[hil][world]") {
  for (const double span_deg : {30.0, 90.0, 179.0, 180.0, 181.0, 270.0, 359.0, 360.0}) {
    for (const double start_deg : {-170.0, -30.0, 0.0, 45.0, 300.0}) {
      const World w = boxed_world(R"({"type": "arc", "center": [5, 5], "radius": 2, "start_deg": )" +
                                      std::to_string(start_deg) + R"(, "end_deg": )" +
                                      std::to_string(start_deg + span_deg) + "}",
                                  {1.5, 1.5});
      const auto& arc = w.arcs().at(0);
      for (int k = 0; k < 360; ++k) {
        const double a = (k + 0.5) * kDeg;
        double rel = std::fmod(a - start_deg * kDeg, 2 * kPi);
        if (rel < 0) rel += 2 * kPi;
        INFO("span " << span_deg << " start " << start_deg << " angle " << k + 0.5);
        CHECK(arc.covers(Vec2(std::cos(a), std::sin(a))) == (rel <= span_deg * kDeg));
      }
    }
  }
}
