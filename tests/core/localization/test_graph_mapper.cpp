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
  Drive d(R"({"format": "splam-world/1", "name": "long", "start": {"x": 1, "y": 1, "theta": 0},
    "walls": [
      {"type": "polyline", "points": [[0, 0], [28, 0], [28, 6], [0, 6]], "closed": true},
      {"type": "polyline", "points": [[2, 2], [26, 2], [26, 4], [2, 4]], "closed": true}]})");
  GraphMapperParams p;
  p.enabled = true;
  GraphMapper g(p);
  const Vec2 wps[] = {{27, 1}, {27, 5}, {1, 5}, {1, 1}, {6, 1}};
  Pose2 truth{1, 1, 0}, odo{};
  d.loc.reset(truth);
  std::vector<Pose2> online, truths;
  // How far the map's far wall (the block's east end, x = 26) lies from where it is.
  const auto far_wall_error_m = [&]() {
    double nearest = 1e9;
    for (int s = 0; s < d.loc.map().slot_count(); ++s)
      if (d.loc.map().feature(s).alive) nearest = std::min(nearest, d.loc.map().closest(s, {26.0, 3.0}).distance_m);
    return nearest;
  };
  double far_wall_before_m = -1.0;
  const auto record = [&](const LocalizationResult& r) {
    const double far_wall_m = far_wall_error_m();
    if (g.after_scan(d.loc, r).optimized && far_wall_before_m < 0.0) far_wall_before_m = far_wall_m;
    online.push_back(r.T_map_base);
    truths.push_back(truth);
  };
  record(d.step(truth, odo));
  int wp = 0;
  double worst_online_m = 0.0;
  for (int k = 0; k < 3000 && wp < 5; ++k) {
    const Vec2 dv = wps[wp] - truth.translation();
    if (dv.norm() < 0.05) { ++wp; continue; }
    const double turn = std::clamp(wrap_angle(std::atan2(dv.y(), dv.x()) - truth.th_rad), -0.3, 0.3);
    const double fwd = std::abs(turn) > 0.25 ? 0.0 : std::min(0.1, dv.norm());
    truth = truth * Pose2{fwd, 0.0, turn};
    const bool east = std::cos(truth.th_rad) > 0.9;
    odo = odo * Pose2{fwd * (east ? 1.005 : 1.0), 0.0, turn};
    record(d.step(truth, odo));
    worst_online_m = std::max(worst_online_m, (online.back().translation() - truth.translation()).norm());
  }
  REQUIRE(wp == 5);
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
