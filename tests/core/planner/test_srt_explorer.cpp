// The SRT explorer driven end to end by a kinematic robot: goals are executed exactly (a segment
// teleports the robot to its end, facing along it; a turn sets the heading), every step then
// hands the explorer a synthetic URG-04LX scan of the walls.
#include <catch2/catch.hpp>

#include <algorithm>
#include <cmath>
#include <functional>
#include <memory>
#include <vector>

#include "core/map/feature_map.hpp"
#include "core/planner/srt_explorer.hpp"
#include "tests/core/planner/scan_maker.hpp"

using namespace splam;
using core::ExplorerState;
using core::MotionGoal;
using core::Pose2;
using core::Vec2;

namespace {

// Two 7 m x 5 m rooms side by side, joined by a 1.2 m door (y in [1.9, 3.1]) in the wall x = 7.
constexpr double kRoomW_m = 7.0, kRoomH_m = 5.0, kDoorLo_m = 1.9, kDoorHi_m = 3.1;
std::vector<test::Wall> two_rooms() {
  std::vector<test::Wall> w;
  test::add_box(w, 0.0, 0.0, 2.0 * kRoomW_m, kRoomH_m);
  w.push_back({{kRoomW_m, 0.0}, {kRoomW_m, kDoorLo_m}});
  w.push_back({{kRoomW_m, kDoorHi_m}, {kRoomW_m, kRoomH_m}});
  return w;
}

double point_segment_m(const Vec2& p, const Vec2& a, const Vec2& b) {
  const Vec2 ab = b - a;
  const double t = std::clamp((p - a).dot(ab) / std::max(ab.squaredNorm(), 1e-18), 0.0, 1.0);
  return (a + t * ab - p).norm();
}

bool segments_cross(const Vec2& a, const Vec2& b, const Vec2& c, const Vec2& d) {
  const auto cross = [](const Vec2& u, const Vec2& v) { return u.x() * v.y() - u.y() * v.x(); };
  const double d1 = cross(b - a, c - a), d2 = cross(b - a, d - a);
  const double d3 = cross(d - c, a - c), d4 = cross(d - c, b - c);
  return ((d1 > 0) != (d2 > 0)) && ((d3 > 0) != (d4 > 0));
}

/// The distance between two segments (zero when they cross).
double segment_segment_m(const Vec2& a, const Vec2& b, const Vec2& c, const Vec2& d) {
  if (segments_cross(a, b, c, d)) return 0.0;
  return std::min({point_segment_m(a, c, d), point_segment_m(b, c, d), point_segment_m(c, a, b),
                   point_segment_m(d, a, b)});
}

double clearance_to_walls_m(const std::vector<test::Wall>& walls, const Vec2& a, const Vec2& b) {
  double m = 1e9;
  for (const test::Wall& w : walls) m = std::min(m, segment_segment_m(a, b, w.a, w.b));
  return m;
}

/// A map of the walls as line features (what the localizer would have built).
std::unique_ptr<core::FeatureMap> map_of(const std::vector<test::Wall>& walls) {
  auto map = std::make_unique<core::FeatureMap>();
  for (const test::Wall& w : walls) {
    std::vector<Vec2> pts;
    const int n = static_cast<int>(std::ceil((w.b - w.a).norm() / 0.05)) + 1;
    for (int i = 0; i < n; ++i) pts.push_back(w.a + (w.b - w.a) * (static_cast<double>(i) / (n - 1)));
    REQUIRE(map->add_line(pts, 0) >= 0);
  }
  return map;
}

/// A recorded goal (what the controller was asked to do).
struct GoalRecord {
  MotionGoal::Kind kind;
  Vec2 from, to;
  double heading_rad;
  int target_node;
  bool operator==(const GoalRecord& o) const {
    return kind == o.kind && from == o.from && to == o.to && heading_rad == o.heading_rad &&
           target_node == o.target_node;
  }
};

/// The kinematic robot and its record of one run.
struct Run {
  std::vector<test::Wall> walls;
  const core::FeatureMap* map = nullptr;
  Pose2 pose{};
  std::uint64_t scans = 0;
  std::vector<GoalRecord> goals;
  std::uint32_t last_goal_id = 0;
  double min_goal_clearance_m = 1e9;
  std::unique_ptr<core::LaserScan> scan = std::make_unique<core::LaserScan>();
  /// Called after every on_scan that planned, with the node planned from.
  std::function<void(const core::SrtExplorer&)> on_plan;
  /// Called on every new goal (before it is executed).
  std::function<void(const core::SrtExplorer&, const MotionGoal&)> on_goal;

  void record_goal(const core::SrtExplorer& ex) {
    const MotionGoal& g = ex.goal();
    if (g.kind == MotionGoal::Kind::kNone || g.id == last_goal_id) return;
    last_goal_id = g.id;
    goals.push_back({g.kind, g.from, g.to, g.heading_rad, g.target_node});
    if (g.kind == MotionGoal::Kind::kSegment)
      min_goal_clearance_m = std::min(min_goal_clearance_m, clearance_to_walls_m(walls, g.from, g.to));
    else
      min_goal_clearance_m = std::min(min_goal_clearance_m, clearance_to_walls_m(walls, pose.translation(), pose.translation()));
    if (on_goal) on_goal(ex, g);
  }

  /// Executes the current goal (if any) exactly and reports it reached.
  void execute(core::SrtExplorer& ex) {
    const MotionGoal& g = ex.goal();
    if (g.kind == MotionGoal::Kind::kSegment) {
      const Vec2 d = g.to - g.from;
      pose = Pose2{g.to.x(), g.to.y(), d.norm() > 1e-9 ? std::atan2(d.y(), d.x()) : pose.th_rad};
      ex.on_goal_result(true, pose);
    } else if (g.kind == MotionGoal::Kind::kTurn) {
      pose.th_rad = g.heading_rad;
      ex.on_goal_result(true, pose);
    }
  }

  void give_scan(core::SrtExplorer& ex) {
    test::make_scan(walls, pose, *scan);
    const std::uint64_t plans = ex.plans();
    ex.on_scan(*scan, pose, Pose2{}, scans, 0.1 * static_cast<double>(scans), *map);
    ++scans;
    if (on_plan && ex.plans() != plans) on_plan(ex);
  }

  /// One step: the goal is executed, then a scan arrives. Returns false once finished.
  bool step(core::SrtExplorer& ex) {
    if (ex.state() == ExplorerState::kFinished) return false;
    execute(ex);
    record_goal(ex);
    give_scan(ex);
    record_goal(ex);
    return true;
  }

  /// Steps until finished or max_steps; the steps taken.
  int until_finished(core::SrtExplorer& ex, int max_steps) {
    int n = 0;
    while (n < max_steps && step(ex)) ++n;
    return n;
  }
};

std::vector<Vec2> node_positions(const core::SrtTree& t) {
  std::vector<Vec2> v;
  for (int i = 0; i < t.size(); ++i) v.push_back(t.node(i).T_map_node.translation());
  return v;
}

// Steps (scans) within which the two rooms must be explored: about 25 are needed.
constexpr int kMaxSteps = 300;
const Pose2 kStart{2.0, 2.5, 0.0};

}  // namespace

TEST_CASE("two rooms joined by a door are explored completely, clear of the walls", "[planner]") {
  core::PlannerParams p;
  Run run;
  run.walls = two_rooms();
  const auto map = map_of(run.walls);
  run.map = map.get();
  run.pose = kStart;
  const std::uint64_t seed = GENERATE(range(1, 9));
  core::SrtExplorer ex(p);
  ex.reset(seed);
  const int steps = run.until_finished(ex, kMaxSteps);
  INFO("seed " << seed << ", steps " << steps << ", nodes " << ex.tree().size() << ", goals " << run.goals.size());
  REQUIRE(ex.state() == ExplorerState::kFinished);
  CHECK(steps < kMaxSteps);
  CHECK(ex.exploration_complete());
  CHECK_FALSE(ex.tree_full());
  // Back at the root.
  CHECK(ex.current_node() == 0);
  CHECK((run.pose.translation() - kStart.translation()).norm() < 1e-9);
  // Every node inside the rooms; both rooms visited (clearance: the next test).
  int in_second = 0;
  for (int i = 0; i < ex.tree().size(); ++i) {
    const Vec2 c = ex.tree().node(i).T_map_node.translation();
    INFO("node " << i << " at " << c.transpose());
    CHECK(c.x() > p.robot_radius_m);
    CHECK(c.x() < 2.0 * kRoomW_m - p.robot_radius_m);
    CHECK(c.y() > p.robot_radius_m);
    CHECK(c.y() < kRoomH_m - p.robot_radius_m);
    CHECK(ex.tree().node(i).finished);
    in_second += c.x() > kRoomW_m + p.robot_radius_m ? 1 : 0;
  }
  CHECK(in_second >= 1);
  // The Safe Region covers most of both rooms (the space at least `clear` off the walls).
  const double clear = p.robot_radius_m + p.safety_margin_m;
  int inside = 0, covered = 0;
  for (double x = clear + 0.05; x < 2.0 * kRoomW_m - clear; x += 0.25)
    for (double y = clear + 0.05; y < kRoomH_m - clear; y += 0.25) {
      if (std::abs(x - kRoomW_m) < clear) continue;  // the partition
      ++inside;
      covered += ex.tree().covering_node({x, y}) >= 0 ? 1 : 0;
    }
  CHECK(covered > 0.8 * inside);
}

// Seed 7 once put node 7 at (6.939, 2.952), 0.16 m from the door jamb's corner (7, 3.1): its
// parent's LSR ran the disk along a seen bin at the edge of the field of view into an obstacle
// just inside the unseen sector (see the next test).
TEST_CASE("every goal and node keeps the robot's disk off the walls", "[planner]") {
  core::PlannerParams p;
  Run run;
  run.walls = two_rooms();
  const auto map = map_of(run.walls);
  run.map = map.get();
  run.pose = kStart;
  const std::uint64_t seed = GENERATE(range(1, 9));
  core::SrtExplorer ex(p);
  ex.reset(seed);
  run.until_finished(ex, kMaxSteps);
  INFO("seed " << seed);
  CHECK(ex.state() == ExplorerState::kFinished);
  // The LSR keeps the disk robot + margin clear; robot_radius is the hard limit.
  CHECK(run.min_goal_clearance_m >= p.robot_radius_m);
  for (int i = 0; i < ex.tree().size(); ++i) {
    const Vec2 c = ex.tree().node(i).T_map_node.translation();
    INFO("node " << i << " at " << c.transpose() << ", parent " << ex.tree().node(i).parent);
    CHECK(clearance_to_walls_m(run.walls, c, c) >= p.robot_radius_m);
  }
}

// The minimal form of the case above. A node facing +x sees +-120 degrees; a post 2 m off at
// 122 degrees is just inside the unseen sector. The seen bin centred at 119 degrees must not reach
// the full 3.64 m: its centre line passes 2 sin(3 deg) = 0.10 m from the post.
TEST_CASE("an LSR bin at the edge of the field of view does not run the disk into what the laser did not see",
          "[planner]") {
  core::PlannerParams p;
  core::SrtTree t(p);
  const double a_post = 122.0 * 3.14159265358979 / 180.0;
  const Vec2 post = 2.0 * Vec2(std::cos(a_post), std::sin(a_post));
  const Vec2 along(-std::sin(a_post), std::cos(a_post));
  std::vector<test::Wall> walls{{post - 0.02 * along, post + 0.02 * along}};
  const Pose2 pose{0.0, 0.0, 0.0};
  auto s = std::make_unique<core::LaserScan>();
  test::make_scan(walls, pose, *s);
  const int n = t.begin_node(pose, -1, 0);
  t.add_scan(n, *s, pose);
  t.finish_node(n);
  for (int b = 0; b < t.bins(); ++b) {
    if (!t.bin_seen(n, b)) continue;
    const double a = t.bin_angle_map(n, b);
    const Vec2 d(std::cos(a), std::sin(a));
    // The disk centre anywhere on the bin's ray up to its range stays `clear` off the post
    // (the robot's own radius is the hard limit checked: the first metres from the centre).
    const double t_close = std::clamp(post.dot(d), 0.0, t.range(n, b));
    INFO("bin " << b << " at " << a * 180.0 / 3.14159265358979 << " deg, range " << t.range(n, b));
    CHECK((t_close * d - post).norm() >= p.robot_radius_m);
  }
}

TEST_CASE("the explorer is deterministic in its seed", "[planner]") {
  core::PlannerParams p;
  const auto walls = two_rooms();
  const auto map = map_of(walls);
  auto explore = [&](std::uint64_t seed, std::vector<Vec2>& nodes, std::vector<GoalRecord>& goals) {
    Run run;
    run.walls = walls;
    run.map = map.get();
    run.pose = kStart;
    auto ex = std::make_unique<core::SrtExplorer>(p);
    ex->reset(seed);
    run.until_finished(*ex, kMaxSteps);
    REQUIRE(ex->state() == ExplorerState::kFinished);
    nodes = node_positions(ex->tree());
    goals = run.goals;
  };
  std::vector<Vec2> n1, n2, n3;
  std::vector<GoalRecord> g1, g2, g3;
  explore(42, n1, g1);
  explore(42, n2, g2);
  explore(43, n3, g3);
  REQUIRE(n1.size() > 3);
  CHECK(n1 == n2);  // bit for bit
  CHECK(g1 == g2);
  CHECK(n1 != n3);
}

TEST_CASE("candidates lie outside every other LSR, at least min_step_m away, inside their node's LSR",
          "[planner]") {
  core::PlannerParams p;
  Run run;
  run.walls = two_rooms();
  const auto map = map_of(run.walls);
  run.map = map.get();
  run.pose = kStart;
  int checked = 0;
  run.on_plan = [&](const core::SrtExplorer& ex) {
    const int from = ex.current_node();
    if (from < 0) return;
    const Vec2 c = ex.tree().node(from).T_map_node.translation();
    for (int i = 0; i < ex.candidate_count(); ++i) {
      const Vec2 q = ex.candidate(i);
      INFO("node " << from << " candidate " << q.transpose());
      CHECK(ex.tree().covering_node(q, from) < 0);
      CHECK((q - c).norm() >= p.min_step_m);
      CHECK(ex.tree().in_lsr(from, q));
      CHECK(clearance_to_walls_m(run.walls, c, q) >= p.robot_radius_m);
      ++checked;
    }
  };
  core::SrtExplorer ex(p);
  ex.reset(5);
  run.until_finished(ex, kMaxSteps);
  CHECK(ex.state() == ExplorerState::kFinished);
  CHECK(checked > 10);

  // Called directly on every node of the finished tree: the same holds (most nodes have nothing left).
  for (int n = 0; n < ex.tree().size(); ++n) {
    ex.plan_candidates(n, *map);
    for (int i = 0; i < ex.candidate_count(); ++i) {
      CHECK(ex.tree().covering_node(ex.candidate(i), n) < 0);
      CHECK((ex.candidate(i) - ex.tree().node(n).T_map_node.translation()).norm() >= p.min_step_m);
    }
    CHECK(ex.last_plan().draws <= p.max_failed_draws);
    CHECK(ex.candidate_count() <= p.candidates_per_step);
  }
}

TEST_CASE("a keep-out zone across the door keeps the robot in the first room", "[planner]") {
  core::PlannerParams p;
  core::Polygon2 zone{{{kRoomW_m - 0.2, kDoorLo_m - 0.1}, {kRoomW_m + 0.2, kDoorLo_m - 0.1},
                       {kRoomW_m + 0.2, kDoorHi_m + 0.1}, {kRoomW_m - 0.2, kDoorHi_m + 0.1}}};
  p.keep_out.push_back(zone);
  Run run;
  run.walls = two_rooms();
  const auto map = map_of(run.walls);
  run.map = map.get();
  run.pose = kStart;
  int segments = 0;
  run.on_goal = [&](const core::SrtExplorer&, const MotionGoal& g) {
    if (g.kind != MotionGoal::Kind::kSegment) return;
    ++segments;
    INFO("segment " << g.from.transpose() << " -> " << g.to.transpose());
    CHECK(g.to.x() < kRoomW_m);
    CHECK(g.from.x() < kRoomW_m);
    // Neither the segment nor the robot's disk along it enter the zone.
    const auto& v = zone.vertices;
    double m = 1e9;
    for (std::size_t i = 0; i < v.size(); ++i) m = std::min(m, segment_segment_m(g.from, g.to, v[i], v[(i + 1) % v.size()]));
    CHECK_FALSE(zone.contains(g.to));
    CHECK(m >= p.robot_radius_m);
  };
  const std::uint64_t seed = GENERATE(range(1, 9));
  core::SrtExplorer ex(p);
  ex.reset(seed);
  const int steps = run.until_finished(ex, kMaxSteps);
  INFO("seed " << seed << ", steps " << steps << ", nodes " << ex.tree().size());
  REQUIRE(ex.state() == ExplorerState::kFinished);
  CHECK(ex.exploration_complete());
  CHECK(segments >= 2);  // out and home at least
  for (int i = 0; i < ex.tree().size(); ++i) {
    const Vec2 c = ex.tree().node(i).T_map_node.translation();
    CHECK(c.x() < kRoomW_m - p.robot_radius_m);
    CHECK_FALSE(zone.contains(c));
  }
  // The first room is covered as in the test without the zone.
  const double clear = p.robot_radius_m + p.safety_margin_m;
  int inside = 0, covered = 0;
  for (double x = clear + 0.05; x < kRoomW_m - clear; x += 0.25)
    for (double y = clear + 0.05; y < kRoomH_m - clear; y += 0.25) {
      ++inside;
      covered += ex.tree().covering_node({x, y}) >= 0 ? 1 : 0;
    }
  CHECK(covered > 0.8 * inside);
  // No point of the second room is in the Safe Region.
  for (double x = kRoomW_m + 0.3; x < 2.0 * kRoomW_m; x += 0.25)
    for (double y = 0.3; y < kRoomH_m; y += 0.25) CHECK(ex.tree().covering_node({x, y}) < 0);
}

TEST_CASE("a full tree stops growing, says so and returns home", "[planner]") {
  core::PlannerParams p;
  p.capacity = 5;
  Run run;
  run.walls = two_rooms();
  const auto map = map_of(run.walls);
  run.map = map.get();
  run.pose = kStart;
  core::SrtExplorer ex(p);
  ex.reset(1);
  bool was_full_returning = false;
  run.on_goal = [&](const core::SrtExplorer& e, const MotionGoal&) {
    if (e.tree_full()) was_full_returning = was_full_returning || e.state() == ExplorerState::kReturning;
  };
  const int steps = run.until_finished(ex, kMaxSteps);
  INFO("steps " << steps);
  REQUIRE(ex.state() == ExplorerState::kFinished);
  CHECK(ex.tree().size() == 5);
  CHECK(ex.tree_full());
  CHECK_FALSE(ex.exploration_complete());
  CHECK(was_full_returning);
  CHECK(ex.current_node() == 0);
  CHECK((run.pose.translation() - kStart.translation()).norm() < 1e-9);
  CHECK(run.min_goal_clearance_m >= p.robot_radius_m);
}

TEST_CASE("stop holds without goals, resume goes on, go_home returns to the root", "[planner]") {
  core::PlannerParams p;
  const auto walls = two_rooms();
  const auto map = map_of(walls);

  SECTION("stop while moving, then resume: exploration completes") {
    Run run;
    run.walls = walls;
    run.map = map.get();
    run.pose = kStart;
    core::SrtExplorer ex(p);
    ex.reset(9);
    // Until the robot has been told to move to the third node's candidate.
    while (!(ex.state() == ExplorerState::kMoving && ex.tree().size() >= 3)) REQUIRE(run.step(ex));
    ex.stop();
    CHECK(ex.state() == ExplorerState::kStopped);
    CHECK(ex.goal().kind == MotionGoal::Kind::kNone);
    const int nodes = ex.tree().size();
    const std::uint64_t plans = ex.plans();
    for (int i = 0; i < 20; ++i) {
      run.give_scan(ex);
      CHECK(ex.state() == ExplorerState::kStopped);
      CHECK(ex.goal().kind == MotionGoal::Kind::kNone);
    }
    CHECK(ex.tree().size() == nodes);
    CHECK(ex.plans() == plans);
    ex.resume();
    CHECK(ex.state() != ExplorerState::kStopped);
    run.give_scan(ex);  // the plan that was cut short is made again
    CHECK(ex.goal().kind != MotionGoal::Kind::kNone);
    run.until_finished(ex, kMaxSteps);
    CHECK(ex.state() == ExplorerState::kFinished);
    CHECK(ex.exploration_complete());
    CHECK(ex.current_node() == 0);
    CHECK(run.min_goal_clearance_m >= p.robot_radius_m);
  }

  SECTION("go_home while exploring: back to the root along the tree, then finished, not complete") {
    Run run;
    run.walls = walls;
    run.map = map.get();
    run.pose = kStart;
    core::SrtExplorer ex(p);
    ex.reset(9);
    // Until it is about to leave a node other than the root.
    while (!(ex.state() == ExplorerState::kMoving && ex.current_node() >= 2)) REQUIRE(run.step(ex));
    const int nodes = ex.tree().size();
    ex.go_home();
    CHECK(ex.state() == ExplorerState::kReturning);
    REQUIRE(ex.goal().kind == MotionGoal::Kind::kSegment);
    // The first leg starts at the node the robot is at.
    CHECK((ex.goal().from - run.pose.translation()).norm() < 1e-9);
    const int steps = run.until_finished(ex, 200);
    CHECK(steps < 200);
    CHECK(ex.state() == ExplorerState::kFinished);
    CHECK(ex.current_node() == 0);
    CHECK((run.pose.translation() - kStart.translation()).norm() < 1e-9);
    CHECK(ex.tree().size() == nodes);  // no node added on the way home
    CHECK_FALSE(ex.exploration_complete());
    CHECK(run.min_goal_clearance_m >= p.robot_radius_m);
    // Finished stays finished: further scans give no goal.
    for (int i = 0; i < 5; ++i) {
      run.give_scan(ex);
      CHECK(ex.goal().kind == MotionGoal::Kind::kNone);
    }
  }

  SECTION("go_home at the root: finished at once") {
    Run run;
    run.walls = walls;
    run.map = map.get();
    run.pose = kStart;
    core::SrtExplorer ex(p);
    ex.reset(9);
    while (ex.tree().size() < 1 || !ex.tree().node(0).finished) REQUIRE(run.step(ex));
    REQUIRE(ex.current_node() == 0);
    ex.go_home();
    CHECK(ex.state() == ExplorerState::kFinished);
    CHECK(ex.goal().kind == MotionGoal::Kind::kNone);
  }
}

// stop() in kPerceiving once resumed in kPlanning: the node was never begun and the next plan
// started from the node left.
TEST_CASE("stop and resume right after arriving at a candidate keep the new node", "[planner]") {
  // The robot has reached a candidate (the next scan is to begin the new node there) when it is
  // stopped and resumed: the node must still be built where the robot is, not planned over from
  // the node it left.
  core::PlannerParams p;
  const auto walls = two_rooms();
  const auto map = map_of(walls);
  Run run;
  run.walls = walls;
  run.map = map.get();
  run.pose = kStart;
  core::SrtExplorer ex(p);
  ex.reset(9);
  while (!(ex.state() == ExplorerState::kMoving && ex.tree().size() >= 2)) REQUIRE(run.step(ex));
  const int left_from = ex.current_node();
  const int nodes = ex.tree().size();
  run.execute(ex);  // arrived at the candidate
  REQUIRE(ex.state() == ExplorerState::kPerceiving);
  ex.stop();
  ex.resume();
  run.give_scan(ex);
  CHECK(ex.tree().size() == nodes + 1);
  // The new node is begun where the robot is: finished at once, or turned at first (then the node
  // left stays current until the turn's last scan).
  if (ex.state() == ExplorerState::kTurning)
    CHECK(ex.goal().kind == MotionGoal::Kind::kTurn);
  else
    CHECK(ex.current_node() != left_from);
  CHECK((ex.tree().node(nodes).T_map_node.translation() - run.pose.translation()).norm() < 1e-9);
  if (ex.goal().kind == MotionGoal::Kind::kSegment)  // any new goal starts where the robot is
    CHECK((ex.goal().from - run.pose.translation()).norm() < 1e-9);
}
