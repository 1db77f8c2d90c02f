#include <catch2/catch.hpp>
#include <cmath>
#include <memory>
#include <random>

#include "core/localization/graph_mapper.hpp"
#include "core/localization/localizer.hpp"
#include "synthetic.hpp"

using namespace splam::core;
using splam::test::ray_scan;
using splam::test::Rig;
using splam::test::ScanSpec;
using splam::test::simple_lines;

namespace {

// A corridor ring round a block: out along the south side and back along the north side, so
// the robot comes back to the walls it mapped first.
const char* kLoop = R"({"format": "splam-world/1", "name": "loop", "start": {"x": 1, "y": 1, "theta": 0},
  "walls": [
    {"type": "polyline", "points": [[0, 0], [12, 0], [12, 6], [0, 6]], "closed": true},
    {"type": "polyline", "points": [[2, 2], [10, 2], [10, 4], [2, 4]], "closed": true},
    {"type": "segment", "from": [5, 0], "to": [5, 0.6]},
    {"type": "segment", "from": [7, 6], "to": [7, 5.4]}
  ]})";

// The loop world's rig (its own noise seed).
struct Drive : Rig {
  explicit Drive(const char* world_json = kLoop) : Rig(world_json, {}, {}, 3) {}
};

/// Drives the loop round the block (counter-clockwise, once and a bit), the odometry with a
/// heading bias; calls f(step, truth, result) after each scan.
template <typename F>
void drive_loop(Drive& d, F&& f) {
  const Vec2 wps[] = {{11, 1}, {11, 5}, {1, 5}, {1, 1}, {4, 1}};
  Pose2 truth{1, 1, 0}, odo{};
  d.loc.reset(truth);
  f(0, truth, d.step(truth, odo));
  int wp = 0, k = 1;
  while (wp < 5 && k < 2000) {
    const Vec2 goal = wps[wp];
    const Vec2 dv = goal - truth.translation();
    if (dv.norm() < 0.05) { ++wp; continue; }
    const double turn = std::clamp(wrap_angle(std::atan2(dv.y(), dv.x()) - truth.th_rad), -0.3, 0.3);
    const double fwd = std::abs(turn) > 0.25 ? 0.0 : std::min(0.1, dv.norm());
    truth = truth * Pose2{fwd, 0.0, turn};
    odo = odo * Pose2{fwd * 1.02, 0.0, turn + 0.02 * fwd};
    f(k, truth, d.step(truth, odo));
    ++k;
  }
}

// A ring of 2 m corridors round a 24 x 2 m block, driven once round and on to x = 6 with the
// odometry 0.5 % long when driving east: the estimate drifts along the corridors, the loop closes
// at the start. f(truth, result) after each scan.
const char* kLongRing = R"({"format": "splam-world/1", "name": "long", "start": {"x": 1, "y": 1, "theta": 0},
    "walls": [
      {"type": "polyline", "points": [[0, 0], [28, 0], [28, 6], [0, 6]], "closed": true},
      {"type": "polyline", "points": [[2, 2], [26, 2], [26, 4], [2, 4]], "closed": true}]})";

template <typename F>
bool drive_long_ring(Drive& d, F&& f) {
  const Vec2 wps[] = {{27, 1}, {27, 5}, {1, 5}, {1, 1}, {6, 1}};
  Pose2 truth{1, 1, 0}, odo{};
  d.loc.reset(truth);
  f(truth, d.step(truth, odo));
  int wp = 0;
  for (int k = 0; k < 3000 && wp < 5; ++k) {
    const Vec2 dv = wps[wp] - truth.translation();
    if (dv.norm() < 0.05) { ++wp; continue; }
    const double turn = std::clamp(wrap_angle(std::atan2(dv.y(), dv.x()) - truth.th_rad), -0.3, 0.3);
    const double fwd = std::abs(turn) > 0.25 ? 0.0 : std::min(0.1, dv.norm());
    truth = truth * Pose2{fwd, 0.0, turn};
    const bool east = std::cos(truth.th_rad) > 0.9;
    odo = odo * Pose2{fwd * (east ? 1.005 : 1.0), 0.0, turn};
    f(truth, d.step(truth, odo));
  }
  return wp == 5;
}

}  // namespace

TEST_CASE("graph mapper: off, it keeps the estimates as they were and makes no node", "[core][localization]") {
  Drive d;
  GraphMapper g;  // enabled = false by default
  std::vector<Pose2> online;
  drive_loop(d, [&](int, const Pose2&, const LocalizationResult& r) {
    g.after_scan(d.loc, r);
    online.push_back(r.T_map_base);
  });
  REQUIRE(g.scan_count() == online.size());
  CHECK(g.graph().node_count() == 0);
  for (std::size_t i = 0; i < online.size(); i += 37) {
    CHECK(g.corrected_pose(i).x_m == online[i].x_m);
    CHECK(g.corrected_pose(i).th_rad == online[i].th_rad);
  }
}

TEST_CASE("graph mapper: nodes every half metre, submaps, loop edges on return, and a consistent trajectory", "[core][localization]") {
  Drive d;
  GraphMapperParams p;
  p.enabled = true;
  GraphMapper g(p);
  std::vector<Pose2> online, truths;
  int nodes = 0;
  drive_loop(d, [&](int, const Pose2& truth, const LocalizationResult& r) {
    const GraphStep st = g.after_scan(d.loc, r);
    nodes += st.node >= 0 ? 1 : 0;
    online.push_back(r.T_map_base);
    truths.push_back(truth);
  });
  // About 34 m of travel: a node every 0.5 m (and at the turns).
  CHECK(g.graph().node_count() == nodes);
  CHECK(nodes >= 60);
  CHECK(nodes <= 90);
  CHECK(g.submap_count() >= nodes / p.submap_nodes);
  // Back at the start the scan is matched against the first submaps: edges that close the loop.
  CHECK(g.loop_edges() > 0);
  // Every scan's pose hangs from a node; where nothing was optimized it is the online estimate,
  // and wherever it was, the graph keeps the trajectory as accurate as the estimate was.
  double sq_online = 0.0, sq_corrected = 0.0;
  for (std::size_t i = 0; i < online.size(); ++i) {
    sq_online += std::pow((online[i].translation() - truths[i].translation()).norm(), 2);
    sq_corrected += std::pow((g.corrected_pose(i).translation() - truths[i].translation()).norm(), 2);
  }
  const double n = static_cast<double>(online.size());
  WARN("loop: online ATE " << std::sqrt(sq_online / n) << " m, corrected " << std::sqrt(sq_corrected / n)
                           << " m, optimizations " << g.optimizations());
  CHECK(std::sqrt(sq_corrected / n) < 0.03);
  CHECK(std::sqrt(sq_corrected / n) <= std::sqrt(sq_online / n) + 0.005);
  if (g.optimizations() == 0)
    for (std::size_t i = 0; i < online.size(); i += 29) CHECK((g.corrected_pose(i).translation() - online[i].translation()).norm() < 1e-9);
}

TEST_CASE("graph mapper closes a loop: drift along a corridor too long to see its ends is taken back", "[core][localization]") {
  // A ring of 2 m corridors round a 24 x 2 m block. In the middle of the long sides no corner
  // is within the laser's 5.6 m, so the scans say nothing along the corridor and the estimate
  // follows the odometry, which runs 0.5 % long when driving east (and is exact otherwise). Back
  // at the start, the first walls mapped show the drift: the graph puts it back.
  Drive d(kLongRing);
  GraphMapperParams p;
  p.enabled = true;
  GraphMapper g(p);
  std::vector<Pose2> online, truths;
  // How far the map's far wall (the block's east end, x = 26) lies from where it is.
  const auto far_wall_error_m = [&]() {
    double nearest = 1e9;
    for (int s = 0; s < d.loc.map().slot_count(); ++s)
      if (d.loc.map().feature(s).alive) nearest = std::min(nearest, d.loc.map().closest(s, {26.0, 3.0}).distance_m);
    return nearest;
  };
  double far_wall_before_m = -1.0, worst_online_m = 0.0;
  REQUIRE(drive_long_ring(d, [&](const Pose2& truth, const LocalizationResult& r) {
    const double far_wall_m = far_wall_error_m();
    if (g.after_scan(d.loc, r).optimized && far_wall_before_m < 0.0) far_wall_before_m = far_wall_m;
    online.push_back(r.T_map_base);
    truths.push_back(truth);
    worst_online_m = std::max(worst_online_m, (r.T_map_base.translation() - truth.translation()).norm());
  }));
  // The drift was there, and the loop closed.
  CHECK(worst_online_m > 0.05);
  CHECK(g.loop_edges() > 0);
  CHECK(g.optimizations() > 0);
  double sq_online = 0.0, sq_corrected = 0.0;
  for (std::size_t i = 0; i < online.size(); ++i) {
    sq_online += (online[i].translation() - truths[i].translation()).squaredNorm();
    sq_corrected += (g.corrected_pose(i).translation() - truths[i].translation()).squaredNorm();
  }
  const double n = static_cast<double>(online.size());
  const double ate_online = std::sqrt(sq_online / n), ate_corrected = std::sqrt(sq_corrected / n);
  WARN("long loop: worst online error " << worst_online_m << " m, online ATE " << ate_online << " m, corrected "
                                        << ate_corrected << " m, optimizations " << g.optimizations());
  CHECK(ate_corrected < 0.7 * ate_online);
  // The map's far end came back too, part of the way: the odometry along both long corridors is
  // equally uncertain to the graph, so it shares the correction between them.
  WARN("far wall: " << far_wall_before_m << " m off before the loop closed, " << far_wall_error_m() << " m after");
  CHECK(far_wall_before_m > 0.05);
  CHECK(far_wall_error_m() < far_wall_before_m - 0.02);
}

namespace {

struct RingRun {
  std::vector<Pose2> online, truths, corrected, final_poses;
  std::uint64_t optimizations = 0;
  double worst_step_m = 0.0;         // between consecutive corrected poses
  double worst_online_step_m = 0.0;  // ... online estimates
  double worst_apply_added_m = -1.0; // the error an application added to the pose (negative: took)
};

/// The long ring with the step API: each optimization begun at the scan that closed the loop,
/// solved at once, and applied `delay` scans later (0: at that scan, as after_scan does).
RingRun ring_with_step_api(int delay, bool check_untouched) {
  Drive d(kLongRing);
  GraphMapperParams p;
  p.enabled = true;
  GraphMapper g(p);
  RingRun run;
  std::int64_t begun_at = -1, scan = 0;
  bool ok = drive_long_ring(d, [&](const Pose2& truth, const LocalizationResult& r) {
    g.record(d.loc, r);
    if (g.in_flight() && scan - begun_at >= delay) {
      const Pose2 pose_before = d.loc.pose();
      const Pose2 last_before = g.corrected_pose(g.scan_count() - 1);
      if (check_untouched) {
        // Solved but not applied: nothing the localizer or the trajectory shows has moved.
        CHECK(d.loc.pose().x_m == pose_before.x_m);
        CHECK(g.corrected_pose(g.scan_count() - 1).x_m == last_before.x_m);
      }
      g.apply_optimization(d.loc);
      // The pose moves toward the truth, or stays: the localizer may have corrected itself
      // meanwhile (reached the loop's old walls), and the correction must not count twice.
      run.worst_apply_added_m = std::max(run.worst_apply_added_m, (d.loc.pose().translation() - truth.translation()).norm() -
                                                                      (pose_before.translation() - truth.translation()).norm());
    }
    if (g.in_flight()) CHECK_FALSE(g.wants_optimization());  // one at a time
    if (g.wants_optimization()) {
      REQUIRE(g.begin_optimization());
      begun_at = scan;
      g.solve();
      if (delay == 0) g.apply_optimization(d.loc);
    }
    run.online.push_back(r.T_map_base);
    run.truths.push_back(truth);
    ++scan;
  });
  REQUIRE(ok);
  run.optimizations = g.optimizations();
  for (std::size_t i = 0; i < g.scan_count(); ++i) {
    run.corrected.push_back(g.corrected_pose(i));
    if (i == 0) continue;
    run.worst_step_m = std::max(run.worst_step_m, (run.corrected[i].translation() - run.corrected[i - 1].translation()).norm());
    run.worst_online_step_m = std::max(run.worst_online_step_m, (run.online[i].translation() - run.online[i - 1].translation()).norm());
  }
  for (int i = 0; i < g.graph().node_count(); ++i) run.final_poses.push_back(g.graph().pose(i));
  return run;
}

double ate_m(const std::vector<Pose2>& est, const std::vector<Pose2>& truth) {
  double sq = 0.0;
  for (std::size_t i = 0; i < est.size(); ++i) sq += (est[i].translation() - truth[i].translation()).squaredNorm();
  return std::sqrt(sq / static_cast<double>(est.size()));
}

}  // namespace

TEST_CASE("graph mapper step API: applied at the scan that began it, it is after_scan bit for bit", "[core][localization]") {
  Drive d(kLongRing);
  GraphMapperParams p;
  p.enabled = true;
  GraphMapper g(p);
  std::vector<Pose2> online;
  REQUIRE(drive_long_ring(d, [&](const Pose2&, const LocalizationResult& r) {
    g.after_scan(d.loc, r);
    online.push_back(r.T_map_base);
  }));
  const RingRun stepped = ring_with_step_api(0, false);
  REQUIRE(g.optimizations() > 0);
  CHECK(stepped.optimizations == g.optimizations());
  REQUIRE(stepped.online.size() == online.size());
  for (std::size_t i = 0; i < online.size(); ++i) {
    CHECK(stepped.online[i].x_m == online[i].x_m);
    CHECK(stepped.corrected[i].y_m == g.corrected_pose(i).y_m);
    CHECK(stepped.corrected[i].th_rad == g.corrected_pose(i).th_rad);
  }
}

TEST_CASE("graph mapper step API: applied scans later, the loop is still taken back and the path has no jump", "[core][localization]") {
  const RingRun now = ring_with_step_api(0, false);
  const RingRun later = ring_with_step_api(5, true);
  REQUIRE(later.optimizations > 0);
  const double ate_online = ate_m(later.online, later.truths);
  const double ate_now = ate_m(now.corrected, now.truths), ate_later = ate_m(later.corrected, later.truths);
  WARN("long ring: online ATE " << ate_online << " m, corrected at once " << ate_now << " m, 5 scans later "
                                << ate_later << " m (" << later.optimizations << " optimizations); worst step "
                                << later.worst_step_m << " m (online " << later.worst_online_step_m
                                << " m); an application added at most " << later.worst_apply_added_m << " m to the pose");
  CHECK(ate_later < 0.7 * ate_online);
  CHECK(ate_later < 1.5 * ate_now + 0.01);
  CHECK(later.worst_apply_added_m < 0.02);
  // The scans between the start of an optimization and its application are re-expressed with the
  // pose: applying late adds no step to the path beyond the localizer's own (0.1 m a scan, and
  // one snap onto the loop's old walls).
  CHECK(later.worst_step_m < later.worst_online_step_m + 0.01);
}
