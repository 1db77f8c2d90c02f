// The SRT's tree and Local Safe Regions: the disk-travel ranges, free arcs, coverage by other
// LSRs, keep-out zones, the spatial index and tree paths.
#include <catch2/catch.hpp>

#include <cmath>
#include <memory>

#include "core/planner/srt_tree.hpp"
#include "tests/core/planner/scan_maker.hpp"

using namespace splam;
using core::Pose2;
using core::Vec2;

namespace {

/// A node perceived with a full view: a scan, then one turned by 180 degrees.
int perceive(core::SrtTree& t, const std::vector<test::Wall>& walls, const Pose2& pose, int parent) {
  const int n = t.begin_node(pose, parent, 0);
  auto s = std::make_unique<core::LaserScan>();
  test::make_scan(walls, pose, *s);
  t.add_scan(n, *s, pose);
  const Pose2 turned{pose.x_m, pose.y_m, pose.th_rad + 3.14159};
  test::make_scan(walls, turned, *s);
  t.add_scan(n, *s, turned);
  t.finish_node(n);
  return n;
}

}  // namespace

TEST_CASE("an LSR keeps the robot disk clear of every wall", "[planner]") {
  core::PlannerParams p;
  core::SrtTree t(p);
  std::vector<test::Wall> walls;
  test::add_box(walls, 0.0, 0.0, 10.0, 2.0);  // a 2 m corridor
  const int n = perceive(t, walls, {2.0, 1.0, 0.0}, -1);
  const double clear = p.robot_radius_m + p.safety_margin_m;
  int free_bins = 0;
  for (int b = 0; b < t.bins(); ++b) {
    const double a = t.bin_angle_map(n, b);
    const double r = t.range(n, b);
    REQUIRE(t.bin_seen(n, b));
    // The disk centre at the LSR's end stays `clear` from both walls (y = 0, y = 2) and the end wall.
    const Vec2 e = Vec2(2.0, 1.0) + r * Vec2(std::cos(a), std::sin(a));
    CHECK(e.y() >= clear - 0.02);
    CHECK(e.y() <= 2.0 - clear + 0.02);
    CHECK(e.x() >= clear - 0.02);
    free_bins += t.bin_free(n, b) ? 1 : 0;
  }
  // Along the corridor eastward (8 m of it) the LSR reaches the perception radius less the clearance.
  const int east = t.bin_of(n, 0.0);
  CHECK(t.range(n, east) == Approx(p.perception_radius_m - clear).margin(1e-3));
  CHECK(t.bin_free(n, east));
  CHECK_FALSE(t.bin_free(n, t.bin_of(n, 3.14159)));  // 2 m to the west wall: not free
  CHECK(free_bins > 0);
  CHECK(t.in_lsr(n, {4.0, 1.0}));
  CHECK(t.in_lsr(n, {2.0, 1.5}));
  CHECK_FALSE(t.in_lsr(n, {2.0, 1.9}));  // too close to the north wall for the disk
  CHECK_FALSE(t.in_lsr(n, {7.0, 1.0}));  // beyond the perception radius
}

TEST_CASE("an LSR off-centre in a narrow corridor still reaches along it", "[planner]") {
  core::PlannerParams p;
  core::SrtTree t(p);
  std::vector<test::Wall> walls;
  test::add_box(walls, 0.0, 0.0, 2.0, 20.0);  // a 2 m corridor northward
  const int n = perceive(t, walls, {1.6, 5.0, 1.57}, -1);  // 0.4 m from the east wall
  CHECK(t.in_lsr(n, {1.62, 6.5}));
  CHECK(t.in_lsr(n, {1.62, 3.5}));
  CHECK(t.range(n, t.bin_of(n, 1.5708)) > 3.0);
}

TEST_CASE("unseen directions are outside the LSR, free arcs covered by another LSR are not free", "[planner]") {
  core::PlannerParams p;
  core::SrtTree t(p);
  std::vector<test::Wall> walls;
  test::add_box(walls, 0.0, 0.0, 30.0, 2.0);
  // One scan only, facing east: the 120 degrees behind are unseen.
  const int a = t.begin_node({2.0, 1.0, 0.0}, -1, 0);
  auto s = std::make_unique<core::LaserScan>();
  test::make_scan(walls, {2.0, 1.0, 0.0}, *s);
  t.add_scan(a, *s, {2.0, 1.0, 0.0});
  t.finish_node(a);
  CHECK_FALSE(t.bin_seen(a, t.bin_of(a, 3.14159)));
  CHECK(t.range(a, t.bin_of(a, 3.14159)) == 0.0);
  CHECK_FALSE(t.in_lsr(a, {1.0, 1.0}));
  std::vector<int> arcs(static_cast<std::size_t>(t.bins()));
  const int before = t.free_arcs(a, arcs);
  CHECK(before > 0);  // the corridor eastward
  // A second node 2.5 m east covers the first one's eastern frontier.
  const int b = perceive(t, walls, {4.5, 1.0, 0.0}, a);
  CHECK(t.free_arcs(a, arcs) == 0);
  CHECK(t.free_arcs(b, arcs) > 0);
  CHECK(t.covering_node({6.0, 1.0}, a) == b);
  CHECK(t.covering_node({6.0, 1.0}, b) < 0);
}

TEST_CASE("keep-out zones and the boundary clip the LSR and are never frontiers", "[planner]") {
  core::PlannerParams p;
  p.keep_out.push_back({{{5.0, 0.0}, {6.0, 0.0}, {6.0, 2.0}, {5.0, 2.0}}});  // stairs across the corridor
  core::SrtTree t(p);
  std::vector<test::Wall> walls;
  test::add_box(walls, 0.0, 0.0, 30.0, 2.0);
  const int n = perceive(t, walls, {3.0, 1.0, 0.0}, -1);
  const int east = t.bin_of(n, 0.0);
  // The bin's centre is at 1 degree: 2 / cos(1 deg) - clear.
  CHECK(t.range(n, east) <= 2.0 / std::cos(t.bin_angle_map(n, east)) - (p.robot_radius_m + p.safety_margin_m) + 1e-4);
  CHECK_FALSE(t.bin_free(n, east));
  CHECK_FALSE(t.in_lsr(n, {5.5, 1.0}));
}

TEST_CASE("SRT-Ball: the disk of the smallest seen range", "[planner]") {
  core::PlannerParams p;
  p.lsr = core::LsrShape::kBall;
  core::SrtTree t(p);
  std::vector<test::Wall> walls;
  test::add_box(walls, 0.0, 0.0, 10.0, 3.0);
  const int n = perceive(t, walls, {2.0, 1.5, 0.0}, -1);
  const double clear = p.robot_radius_m + p.safety_margin_m;
  for (int b = 0; b < t.bins(); ++b) CHECK(t.range(n, b) == Approx(1.5 - clear).margin(0.02));
  CHECK(t.in_lsr(n, {2.5, 1.5}));
  CHECK_FALSE(t.in_lsr(n, {4.0, 1.5}));
}

TEST_CASE("tree paths go through the common ancestor", "[planner]") {
  core::PlannerParams p;
  core::SrtTree t(p);
  std::vector<test::Wall> walls;
  test::add_box(walls, 0.0, 0.0, 40.0, 40.0);
  const int r = perceive(t, walls, {20, 20, 0}, -1);
  const int a = perceive(t, walls, {22, 20, 0}, r);
  const int b = perceive(t, walls, {24, 20, 0}, a);
  const int c = perceive(t, walls, {20, 22, 0}, r);
  const int d = perceive(t, walls, {20, 24, 0}, c);
  std::vector<int> path(16);
  const int n = t.path(b, d, path);
  REQUIRE(n == 5);
  CHECK(path[0] == b);
  CHECK(path[1] == a);
  CHECK(path[2] == r);
  CHECK(path[3] == c);
  CHECK(path[4] == d);
  CHECK(t.path(r, r, path) == 1);
  CHECK(t.node(d).path_m == Approx(4.0));
}

TEST_CASE("validity checks examine only the nodes near the point, whatever the tree's size", "[planner]") {
  core::PlannerParams p;
  p.capacity = 4000;
  core::SrtTree t(p);
  std::vector<test::Wall> walls;
  test::add_box(walls, 0.0, 0.0, 400.0, 400.0);
  auto s = std::make_unique<core::LaserScan>();
  // 2000 nodes on a 2 m grid, each with a quick LSR.
  int parent = -1;
  for (int i = 0; i < 2000; ++i) {
    const Pose2 pose{5.0 + 2.0 * (i % 50), 5.0 + 2.0 * (i / 50), 0.0};
    const int n = t.begin_node(pose, parent, 0);
    test::make_scan(walls, pose, *s);
    t.add_scan(n, *s, pose);
    t.finish_node(n);
    parent = n;
  }
  const std::uint64_t before = t.index_probes();
  (void)t.covering_node({50.0, 40.0}, -1);
  const std::uint64_t probes = t.index_probes() - before;
  // The 3 x 3 cells of 4 m round the point hold at most (3 * 4 / 2)^2 = 36 nodes.
  CHECK(probes <= 40);
  CHECK(probes > 0);
}
