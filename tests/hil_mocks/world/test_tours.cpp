// The shipped tours: long enough, every leg clear of the walls with margin, passing near most of
// the reachable area, ending near the start.
#include <catch2/catch.hpp>

#include <filesystem>

#include "hil_mocks/world/free_space.hpp"
#include "hil_mocks/world/tour.hpp"
#include "tests/hil_mocks/world/world_test_util.hpp"

using splam::hil::FreeSpace;
using splam::hil::Tour;
using splam::hil::World;

namespace {
// Robot disk 0.26 m plus the 0.15 m margin, plus half the sampling step (clearance is 1-Lipschitz).
constexpr double kStep_m = 0.01;
constexpr double kMinClearance_m = splam::hil::kRobotRadius_m + 0.15 + kStep_m / 2;

struct Loaded {
  Tour tour;
  World world;
};
Loaded load(const char* file) {
  const auto dir = splam::test::source_dir() / "config";
  Tour t = splam::hil::load_tour_file(dir / "tours" / file);
  return {t, World::load_file(dir / "worlds" / (t.world + ".json"))};
}

void check_legs_and_ends(const Loaded& l) {
  int worst = -1;
  const double c = l.tour.min_clearance_m(l.world, kStep_m, &worst);
  INFO("worst leg " << worst << " from (" << l.tour.waypoints[worst].x() << ", " << l.tour.waypoints[worst].y()
                    << ") clearance " << c);
  CHECK(c >= kMinClearance_m);
  const auto start = l.world.start().translation();
  CHECK((l.tour.waypoints.front() - start).norm() < 0.5);
  CHECK((l.tour.waypoints.back() - start).norm() < 1.0);
}
}  // namespace

TEST_CASE("out-and-back tours are long, clear and pass near 80 percent of the reachable area", "[hil][world]") {
  for (const char* file : {"corridors-tour.json", "rotunda-tour.json", "twin-wards-tour.json", "atrium-tour.json"}) {
    INFO(file);
    const Loaded l = load(file);
    CHECK(l.tour.length_m() >= 200.0);
    check_legs_and_ends(l);
    const FreeSpace fs = FreeSpace::compute(l.world);
    const double near = splam::hil::fraction_within(fs, l.tour, 3.0);
    INFO("fraction within 3 m: " << near);
    CHECK(near >= 0.80);
  }
}

TEST_CASE("the corridors main loop goes round once and returns to the start", "[hil][world]") {
  const Loaded l = load("corridors-loop.json");
  CHECK(l.world.name() == "corridors");
  check_legs_and_ends(l);
  CHECK(l.tour.length_m() > 90.0);
  // It goes round: the sum of heading changes is one full turn.
  double turn = 0.0;
  for (std::size_t k = 2; k < l.tour.waypoints.size(); ++k) {
    const auto d0 = l.tour.waypoints[k - 1] - l.tour.waypoints[k - 2], d1 = l.tour.waypoints[k] - l.tour.waypoints[k - 1];
    turn += std::atan2(d0.x() * d1.y() - d0.y() * d1.x(), d0.dot(d1));
  }
  CHECK(std::abs(turn) == Approx(2 * M_PI).margin(0.5));
}

TEST_CASE("fraction_within counts the cells near a leg", "[hil][world]") {
  const World w = splam::test::boxed_world("");
  const FreeSpace fs = FreeSpace::compute(w);
  Tour t{"box", {{5, 1}, {5, 9}}};
  const double f = splam::hil::fraction_within(fs, t, 1.0);
  // A 2 m band across the 9.5 m of free width, full height: about 2 / 9.5.
  CHECK(f == Approx(2.0 / 9.5).margin(0.02));
  CHECK(splam::hil::fraction_within(fs, t, 20.0) == Approx(1.0));
  CHECK(t.length_m() == Approx(8.0));
  CHECK(t.point_at(4.0).y() == Approx(5.0));
  CHECK(t.min_clearance_m(w) == Approx(1.0));
  CHECK_THROWS_WITH(splam::hil::load_tour_string(R"({"world": "x", "waypoints": [[1, 2]]})", "t.json"),
                    Catch::Contains("t.json: a tour needs at least 2 waypoints"));
  CHECK_THROWS_WITH(splam::hil::load_tour_string(R"({"world": "x", "waypoint": []})", "t.json"),
                    Catch::Contains("unknown key \"waypoint\""));
}

TEST_CASE("the office tour keeps clear of the clutter", "[hil][world]") {
  const Loaded l = load("office-tour.json");
  CHECK(l.world.name() == "office");
  check_legs_and_ends(l);
  const FreeSpace fs = FreeSpace::compute(l.world);
  CHECK(splam::hil::fraction_within(fs, l.tour, 3.0) >= 0.80);
}
