// The frontier-exploration baseline's brain: the occupancy grid from scans, the path to the
// nearest frontier, blocked paths, the blacklist, and a whole exploration of two rooms by a
// kinematic driver (true pose = estimated pose) to full coverage without a collision.
#include <catch2/catch.hpp>
#include <algorithm>
#include <cmath>
#include <memory>
#include <vector>

#include "core/scan/laser_scan.hpp"
#include "hil_mocks/sim/frontier_explorer.hpp"
#include "hil_mocks/sim/lockstep.hpp"
#include "hil_mocks/world/free_space.hpp"
#include "hil_mocks/world/world.hpp"

using namespace splam::hil;
using namespace splam::hil::sim;
using splam::core::LaserScan;
using splam::core::Pose2;
using splam::core::Vec2;

namespace {

// Two 7 x 5 m rooms joined by a 1.2 m door near one end of the wall between them, a partition
// hiding an alcove in the first, a column in the second: more than one scan can see.
const char* kTwoRooms = R"({"format": "splam-world/1", "name": "two-rooms", "start": {"x": 1.0, "y": 1.0, "theta": 0.0},
  "walls": [{"type": "polyline", "points": [[0, 0], [14, 0], [14, 5], [0, 5]], "closed": true},
            {"type": "segment", "from": [7, 0], "to": [7, 0.5]},
            {"type": "segment", "from": [7, 1.7], "to": [7, 5]},
            {"type": "segment", "from": [3, 5], "to": [3, 2.8]},
            {"type": "circle", "center": [10.5, 2.5], "radius": 0.3}]})";

// A long open room, and the same with a wall across its middle.
const char* kHall = R"({"format": "splam-world/1", "name": "hall", "start": {"x": 1.0, "y": 2.0, "theta": 0.0},
  "walls": [{"type": "polyline", "points": [[-4, 0], [6, 0], [6, 4], [-4, 4]], "closed": true}]})";
const char* kHallBlocked = R"({"format": "splam-world/1", "name": "hall-blocked",
  "start": {"x": 1.0, "y": 2.0, "theta": 0.0},
  "walls": [{"type": "polyline", "points": [[-4, 0], [6, 0], [6, 4], [-4, 4]], "closed": true},
            {"type": "segment", "from": [4, 1], "to": [4, 3]}]})";

Box2 grown(const Box2& b, double margin_m) {
  return {b.min - Vec2(margin_m, margin_m), b.max + Vec2(margin_m, margin_m)};
}

bool is_frontier_cell(const FrontierExplorer& ex, const Vec2& p) {
  int ix = 0, iy = 0;
  if (!ex.cell_of(p, ix, iy) || ex.cell(ix, iy) != FrontierExplorer::Cell::kFree) return false;
  const int d[4][2] = {{1, 0}, {-1, 0}, {0, 1}, {0, -1}};
  for (const auto& o : d)
    if (ex.cell(ix + o[0], iy + o[1]) == FrontierExplorer::Cell::kUnknown) return true;
  return false;
}

bool occupied_near(const FrontierExplorer& ex, const Vec2& p, double radius_m) {
  for (double dy = -radius_m; dy <= radius_m; dy += 0.5 * ex.cell_m())
    for (double dx = -radius_m; dx <= radius_m; dx += 0.5 * ex.cell_m())
      if (ex.cell_at(p + Vec2(dx, dy)) == FrontierExplorer::Cell::kOccupied) return true;
  return false;
}

/// The least true clearance along the legs of a path (sampled every centimetre).
double min_clearance_along(const World& world, const std::vector<Vec2>& path) {
  double least = 1e9;
  for (std::size_t i = 0; i + 1 < path.size(); ++i) {
    const double len = (path[i + 1] - path[i]).norm();
    const int n = std::max(1, static_cast<int>(std::ceil(len / 0.01)));
    for (int s = 0; s <= n; ++s)
      least = std::min(least, world.clearance_m(path[i] + (path[i + 1] - path[i]) * (s / static_cast<double>(n))));
  }
  return least;
}

struct Exploration {
  bool finished = false, collided = false;
  int plans = 0, replans = 0, scans = 0;
  double distance_m = 0.0, coverage = 0.0, min_clearance_m = 1e9;
  double distance_to_95_m = -1.0;  // travelled when coverage first reached 95% (-1: never)
  int scans_to_95 = -1;
  std::size_t free_cells = 0, occupied_cells = 0, unknown_cells = 0, blacklisted = 0;
  std::vector<std::vector<Vec2>> paths;
};

/// A kinematic driver (true pose = estimated pose): for each leg, turn in place toward its end,
/// then drive straight to it, a scan every 0.3 rad or 0.1 m; the rest of the path is rechecked
/// after each scan and replanned when blocked.
Exploration explore(const World& world, int max_plans = 400) {
  constexpr double kTurnStep_rad = 0.3, kMoveStep_m = 0.1;
  Exploration run;
  const FreeSpace free_space = FreeSpace::compute(world);
  CoverageTracker coverage(free_space);
  const UrgParams urg_params;
  UrgSimulator urg(world, urg_params, 11);
  FrontierExplorer explorer(grown(world.bounds(), 0.5));
  auto scan = std::make_unique<LaserScan>();
  Pose2 pose = world.start();
  auto observe = [&] {
    urg.scan(pose, run.scans * 100'000'000LL, *scan);
    explorer.integrate(*scan, pose);
    coverage.add_scan(world, pose, scan->geometry.angle_min_rad, scan->geometry.angle_step_rad,
                      static_cast<int>(scan->beam_count), urg_params.range_max_m);
    ++run.scans;
    if (run.scans_to_95 < 0 && coverage.coverage() >= 0.95) {
      run.scans_to_95 = run.scans;
      run.distance_to_95_m = run.distance_m;
    }
    run.min_clearance_m = std::min(run.min_clearance_m, world.clearance_m(pose.translation()));
    if (world.disk_collides(pose.translation())) run.collided = true;
  };
  observe();
  std::vector<Vec2> path, rest;
  auto still_clear = [&](const std::vector<Vec2>& p, std::size_t next) {
    rest.assign(1, pose.translation());
    rest.insert(rest.end(), p.begin() + static_cast<std::ptrdiff_t>(next), p.end());
    return explorer.path_clear(rest);
  };
  while (run.plans < max_plans) {
    if (!explorer.next_path(pose, path)) {
      run.finished = true;
      break;
    }
    ++run.plans;
    run.paths.push_back(path);
    bool blocked = false;
    for (std::size_t k = 1; k < path.size() && !blocked; ++k) {
      const Vec2 from = pose.translation(), to = path[k];
      if ((to - from).norm() < 1e-9) continue;
      const double heading = std::atan2(to.y() - from.y(), to.x() - from.x());
      const double turn = splam::core::wrap_angle(heading - pose.th_rad), th0 = pose.th_rad;
      const int turns = static_cast<int>(std::ceil(std::abs(turn) / kTurnStep_rad));
      for (int s = 1; s <= turns && !blocked; ++s) {
        pose.th_rad = splam::core::wrap_angle(th0 + turn * s / turns);
        observe();
        blocked = !still_clear(path, k);
      }
      const int moves = static_cast<int>(std::ceil((to - from).norm() / kMoveStep_m));
      for (int s = 1; s <= moves && !blocked; ++s) {
        const Vec2 p = from + (to - from) * (static_cast<double>(s) / moves);
        for (int f = 1; f < 5; ++f) {  // between scans too: the disk sweeps the whole step
          const Vec2 q = pose.translation() + (p - pose.translation()) * (f / 5.0);
          run.min_clearance_m = std::min(run.min_clearance_m, world.clearance_m(q));
        }
        run.distance_m += (p - pose.translation()).norm();
        pose.x_m = p.x();
        pose.y_m = p.y();
        observe();
        blocked = !still_clear(path, k);
      }
    }
    if (blocked) ++run.replans;
  }
  run.coverage = coverage.coverage();
  run.free_cells = explorer.free_count();
  run.occupied_cells = explorer.occupied_count();
  run.unknown_cells = explorer.unknown_count();
  run.blacklisted = explorer.blacklisted().size();
  return run;
}

}  // namespace

TEST_CASE("frontier explorer: a scan makes free, occupied and unknown cells, no-return beams clear to 4 m",
          "[frontier]") {
  SECTION("a hit is occupied, the way to it free, behind the laser unknown") {
    const World world = World::load_string(kHall, "hall.json");
    FrontierExplorer ex(grown(world.bounds(), 0.5));
    CHECK(ex.unknown_count() == static_cast<std::size_t>(ex.nx()) * ex.ny());
    UrgSimulator urg(world, UrgParams{}, 3);
    auto scan = std::make_unique<LaserScan>();
    urg.scan(world.start(), 0, *scan);
    ex.integrate(*scan, world.start());
    CHECK(ex.free_count() + ex.occupied_count() + ex.unknown_count() == static_cast<std::size_t>(ex.nx()) * ex.ny());
    CHECK(ex.free_count() > 1000);
    CHECK(ex.occupied_count() > 100);
    CHECK(ex.cell_at({3.0, 2.0}) == FrontierExplorer::Cell::kFree);
    CHECK(occupied_near(ex, {3.0, 4.0}, 0.1));  // the wall y = 4, 2.8 m away
    CHECK(occupied_near(ex, {6.0, 2.0}, 0.1));  // the wall x = 6, 5 m away
    CHECK(ex.cell_at({-2.0, 2.0}) == FrontierExplorer::Cell::kUnknown);   // in the blind wedge
    CHECK(ex.cell_at({6.3, 2.0}) == FrontierExplorer::Cell::kUnknown);    // beyond the wall
  }
  SECTION("no-return beams") {
    const World world = World::load_string(
        R"({"format": "splam-world/1", "name": "big", "start": {"x": 0, "y": 0, "theta": 0},
            "walls": [{"type": "polyline", "points": [[-10, -10], [10, -10], [10, 10], [-10, 10]], "closed": true}]})",
        "big.json");
    FrontierExplorer ex(grown(world.bounds(), 0.5));
    UrgSimulator urg(world, UrgParams{}, 3);
    auto scan = std::make_unique<LaserScan>();
    urg.scan(world.start(), 0, *scan);
    REQUIRE(scan->code[341] == splam::core::kBeamNoReturn);
    ex.integrate(*scan, world.start());
    CHECK(ex.occupied_count() == 0);
    CHECK(ex.cell_at({0.5, 0.0}) == FrontierExplorer::Cell::kFree);
    CHECK(ex.cell_at({3.9, 0.0}) == FrontierExplorer::Cell::kFree);
    CHECK(ex.cell_at({0.0, 3.9}) == FrontierExplorer::Cell::kFree);
    CHECK(ex.cell_at({4.2, 0.0}) == FrontierExplorer::Cell::kUnknown);
  }
}

TEST_CASE("frontier explorer: after the first scan the nearest frontier is reachable with clearance", "[frontier]") {
  const World world = World::load_string(kTwoRooms, "two-rooms.json");
  FrontierExplorer ex(grown(world.bounds(), 0.5));
  UrgSimulator urg(world, UrgParams{}, 5);
  auto scan = std::make_unique<LaserScan>();
  urg.scan(world.start(), 0, *scan);
  ex.integrate(*scan, world.start());
  REQUIRE_FALSE(ex.frontiers().empty());

  std::vector<Vec2> path;
  REQUIRE(ex.next_path(world.start(), path));
  REQUIRE(path.size() >= 2);
  CHECK(path.size() <= 6);  // a few straight legs, not a staircase of cells
  CHECK(path.front() == world.start().translation());
  CHECK(is_frontier_cell(ex, path.back()));
  REQUIRE(ex.target());
  CHECK(*ex.target() == path.back());
  CHECK(ex.path_clear(path));
  // Every leg keeps the robot's disk clear, with margin to spare (inflation 0.36 m less the cell
  // quantization).
  CHECK(min_clearance_along(world, path) > kRobotRadius_m + 0.03);
  for (std::size_t i = 1; i < path.size(); ++i) {
    int ix = 0, iy = 0;
    REQUIRE(ex.cell_of(path[i], ix, iy));
    CHECK(ex.clearance_m(ix, iy) >= ex.inflation_radius_m());
  }
}

TEST_CASE("frontier explorer: path_clear catches a wall seen across the path and unknown space", "[frontier]") {
  const World hall = World::load_string(kHall, "hall.json");
  const World blocked = World::load_string(kHallBlocked, "hall-blocked.json");
  FrontierExplorer ex(grown(hall.bounds(), 0.5));
  auto scan = std::make_unique<LaserScan>();
  UrgSimulator urg(hall, UrgParams{}, 3);
  urg.scan(hall.start(), 0, *scan);
  ex.integrate(*scan, hall.start());

  const std::vector<Vec2> ahead{{1.0, 2.0}, {3.0, 2.2}, {5.0, 2.0}};
  CHECK(ex.path_clear(ahead));
  CHECK_FALSE(ex.path_clear({}));
  // Behind the robot is unknown beyond its own surroundings: not traversable.
  CHECK_FALSE(ex.path_clear({{1.0, 2.0}, {-2.0, 2.0}}));
  // Along the wall, inside the inflation.
  CHECK_FALSE(ex.path_clear({{1.0, 2.0}, {3.0, 0.2}}));

  // The same place scanned with a wall across the hall: the path is blocked now.
  UrgSimulator urg_blocked(blocked, UrgParams{}, 4);
  for (int i = 0; i < 3; ++i) {
    urg_blocked.scan(hall.start(), (i + 1) * 100'000'000LL, *scan);
    ex.integrate(*scan, hall.start());
  }
  CHECK(occupied_near(ex, {4.0, 2.0}, 0.1));
  CHECK_FALSE(ex.path_clear(ahead));
  CHECK(ex.path_clear({{1.0, 2.0}, {3.0, 2.2}}));  // the part before it is not
  // And the wall vanishing again (seen through) clears it: the clearance field is rebuilt.
  for (int i = 0; i < 12; ++i) {
    urg.scan(hall.start(), (i + 4) * 100'000'000LL, *scan);
    ex.integrate(*scan, hall.start());
  }
  CHECK_FALSE(occupied_near(ex, {4.0, 2.0}, 0.15));
  CHECK(ex.path_clear(ahead));
}

TEST_CASE("frontier explorer: a target never reached is given up, so planning in place ends", "[frontier]") {
  const World world = World::load_string(kTwoRooms, "two-rooms.json");
  FrontierExplorer ex(grown(world.bounds(), 0.5));
  UrgSimulator urg(world, UrgParams{}, 5);
  auto scan = std::make_unique<LaserScan>();
  urg.scan(world.start(), 0, *scan);
  ex.integrate(*scan, world.start());
  // The robot never moves: every target stays a frontier and must be dropped after max_attempts.
  std::vector<Vec2> path, first;
  REQUIRE(ex.next_path(world.start(), first));
  int calls = 1, same_as_first = 1;
  while (calls < 5000 && ex.next_path(world.start(), path)) {
    ++calls;
    if (path.back() == first.back()) ++same_as_first;
  }
  CHECK(calls < 5000);
  CHECK(path.empty());
  CHECK_FALSE(ex.target());
  CHECK(same_as_first <= ex.params().max_attempts);
  CHECK_FALSE(ex.blacklisted().empty());
}

TEST_CASE("frontier explorer: explores two rooms to 95% coverage without a collision, deterministically",
          "[frontier]") {
  const World world = World::load_string(kTwoRooms, "two-rooms.json");
  const Exploration run = explore(world);
  INFO("plans " << run.plans << " replans " << run.replans << " scans " << run.scans << " distance "
                << run.distance_m << " m coverage " << run.coverage << " (95% after " << run.scans_to_95
                << " scans, " << run.distance_to_95_m << " m) blacklisted " << run.blacklisted << " min clearance "
                << run.min_clearance_m << " m");
  CHECK(run.finished);
  CHECK_FALSE(run.collided);
  CHECK(run.min_clearance_m > kRobotRadius_m + 0.05);  // the margin mostly kept, too
  CHECK(run.coverage >= 0.95);
  CHECK(run.scans_to_95 > 0);
  CHECK(run.plans < 100);
  CHECK(run.distance_m < 60.0);  // two 5 x 4 m rooms: no wandering back and forth
  // Both rooms were visited (the column's far side is only seen from the second room).
  bool in_second_room = false;
  for (const auto& p : run.paths)
    for (const Vec2& w : p) in_second_room = in_second_room || w.x() > 9.0;
  CHECK(in_second_room);

  const Exploration again = explore(world);
  CHECK(again.plans == run.plans);
  CHECK(again.scans == run.scans);
  CHECK(again.distance_m == run.distance_m);
  CHECK(again.free_cells == run.free_cells);
  CHECK(again.occupied_cells == run.occupied_cells);
  CHECK(again.unknown_cells == run.unknown_cells);
  CHECK(again.paths == run.paths);
}
