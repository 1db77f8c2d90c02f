// Reachable free space (flood fill on the 0.05 m grid) and the coverage tracker.
#include <catch2/catch.hpp>

#include <numbers>

#include "hil_mocks/world/free_space.hpp"
#include "hil_mocks/world/tour.hpp"
#include "rt/alloc_counter.hpp"
#include "tests/hil_mocks/world/world_test_util.hpp"

using splam::core::Vec2;
using splam::hil::CoverageTracker;
using splam::hil::FreeSpace;
using splam::hil::World;
constexpr double kPi = std::numbers::pi;

TEST_CASE("free space of a box is the cells whose centre is farther than the robot radius", "[hil][world]") {
  const World w = splam::test::boxed_world("");
  const FreeSpace fs = FreeSpace::compute(w);
  // Centres at 0.025 + 0.05 k; free iff in (0.26, 9.74): k = 5..194, 190 per axis.
  CHECK(fs.reachable_count() == 190u * 190u);
  CHECK(fs.area_m2() == Approx(190 * 190 * 0.0025));
  CHECK(fs.reachable(5, 5));
  CHECK_FALSE(fs.reachable(4, 5));
  CHECK(fs.reachable(194, 194));
  CHECK_FALSE(fs.reachable(195, 100));
  CHECK_FALSE(fs.reachable(-30, 100));  // outside the box, never reached
  CHECK(fs.reachable_at({5.0, 5.0}));
}

TEST_CASE("flood fill stays in the start's room and does not pass a narrow gap", "[hil][world]") {
  // A wall splits the box at x = 5 with a 0.4 m gap: too narrow for the 0.52 m robot.
  const World w = splam::test::boxed_world(
      R"({"type": "segment", "from": [5, 0], "to": [5, 4.8]}, {"type": "segment", "from": [5, 5.2], "to": [5, 10]})");
  const FreeSpace fs = FreeSpace::compute(w);
  CHECK(fs.reachable_at({2, 2}));
  CHECK_FALSE(fs.reachable_at({8, 8}));
  CHECK(fs.area_m2() < 5.0 * 10.0);
  CHECK(fs.area_m2() > 4.0 * 9.0);
  // Widen the gap to 1 m: both halves are reachable.
  const World open = splam::test::boxed_world(
      R"({"type": "segment", "from": [5, 0], "to": [5, 4.5]}, {"type": "segment", "from": [5, 5.5], "to": [5, 10]})");
  const FreeSpace fs2 = FreeSpace::compute(open);
  CHECK(fs2.reachable_at({8, 8}));
  CHECK(fs2.area_m2() > 2 * fs.area_m2() - 1.0);
}

TEST_CASE("the flood fill of every shipped world is bounded and holds its start", "[hil][world]") {
  for (const auto& p : splam::test::shipped_worlds()) {
    INFO(p.string());
    const World w = World::load_file(p);
    const FreeSpace fs = FreeSpace::compute(w);
    CHECK(fs.reachable_at(w.start().translation()));
    CHECK(fs.area_m2() > 20.0);
    CHECK(fs.area_m2() < w.bounds().width_m() * w.bounds().height_m());
  }
}

TEST_CASE("coverage grows as beams are cast and stays within 0 and 1", "[hil][world]") {
  const World w = splam::test::boxed_world(R"({"type": "circle", "center": [5, 5], "radius": 1})", {2, 2});
  const FreeSpace fs = FreeSpace::compute(w);
  CoverageTracker cov(fs);
  CHECK(cov.coverage() == 0.0);
  // One beam along y = 2.025 from x = 2.0 to the wall at x = 10: covers the free cells on the way.
  auto hit = cov.cast(w, {2.0, 2.025}, 0.0, 20.0);
  REQUIRE(hit);
  CHECK(hit->range_m == Approx(8.0));
  // Cells k = 40..194 of row 40 (x centres 2.025 .. 9.725).
  CHECK(cov.covered_count() == 155u);
  CHECK(cov.covered(40, 40));
  CHECK_FALSE(cov.covered(39, 40));
  CHECK_FALSE(cov.covered(40, 41));
  // Re-casting the same beam adds nothing.
  cov.cast(w, {2.0, 2.025}, 0.0, 20.0);
  CHECK(cov.covered_count() == 155u);
  // A beam cut by max range covers less.
  CoverageTracker short_cov(fs);
  short_cov.cast(w, {2.0, 2.025}, 0.0, 0.99);
  CHECK(short_cov.covered_count() == 20u);  // x 2.0 .. 2.99: cells 40..59
  // Whole scans: coverage grows, the column's shadow stays uncovered.
  double last = cov.coverage();
  for (int s = 0; s < 4; ++s) {
    cov.add_scan(w, {2.0 + s, 2.0, 0.0}, -2.0857, 0.00613, 682, 5.6);
    CHECK(cov.coverage() >= last);
    last = cov.coverage();
  }
  CHECK(last > 0.3);
  CHECK(last < 1.0);
  // Beams never cover cells behind a wall: the inside of the column is not reachable anyway,
  // and the cell right behind the column seen from (2, 5) is not covered by that beam.
  CoverageTracker behind(fs);
  behind.cast(w, {2.0, 5.025}, 0.0, 5.6);
  CHECK(behind.covered(FreeSpace::cell_of(3.5), FreeSpace::cell_of(5.025)));
  CHECK_FALSE(behind.covered(FreeSpace::cell_of(6.5), FreeSpace::cell_of(5.025)));
  // From many poses everything reachable is eventually seen.
  CoverageTracker full(fs);
  for (double x = 1; x < 10; x += 1)
    for (double y = 1; y < 10; y += 1)
      if (!w.disk_collides({x, y})) full.add_scan(w, {x, y, 0.0}, -kPi, 2 * kPi / 2000, 2000, 20.0);
  CHECK(full.coverage() == Approx(1.0).margin(0.01));
  splam::rt::AllocationScope scope;
  full.add_scan(w, {2, 2, 0}, -2.0857, 0.00613, 682, 5.6);
  CHECK(scope.count() == 0);
  full.reset();
  CHECK(full.covered_count() == 0u);
}

TEST_CASE("the URG sees structure everywhere on the tours and a wall is near everywhere", "[hil][world]") {
  // The localization tests need walls in view: at every scan along every tour (every 0.5 m,
  // heading along the leg) at least a quarter of the URG-04LX beams (5.6 m) return, and from every reachable place
  // (sampled every 0.5 m) some wall is within 3.5 m.
  for (const char* name : {"corridors", "rotunda", "office", "twin-wards", "atrium"}) {
    INFO(name);
    const auto dir = splam::test::source_dir() / "config";
    const World w = World::load_file(dir / "worlds" / (std::string(name) + ".json"));
    const auto tour = splam::hil::load_tour_file(dir / "tours" / (std::string(name) + "-tour.json"));
    double worst = 1.0, worst_s = 0.0;
    for (double s = 0.0; s <= tour.length_m(); s += 0.5) {
      const Vec2 p = tour.point_at(s);
      const double th = tour.heading_at(s);
      int hits = 0;
      for (int b = 0; b < 682; b += 2) hits += w.ray_cast(p, th - 2.0857 + b * 0.00613, 5.6).has_value();
      if (hits / 341.0 < worst) worst = hits / 341.0, worst_s = s;
    }
    const Vec2 wp = tour.point_at(worst_s);
    INFO("worst fraction of beams returning " << worst << " at s = " << worst_s << " m (" << wp.x() << ", "
                                              << wp.y() << ")");
    CHECK(worst >= 0.25);
    const FreeSpace fs = FreeSpace::compute(w);
    double max_clear = 0.0;
    for (int j = fs.j0(); j < fs.j0() + fs.ny(); j += 10)
      for (int i = fs.i0(); i < fs.i0() + fs.nx(); i += 10)
        if (fs.reachable(i, j)) max_clear = std::max(max_clear, w.clearance_m(FreeSpace::cell_center(i, j)));
    CHECK(max_clear <= 3.5);
  }
}
