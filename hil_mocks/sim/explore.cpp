#include "hil_mocks/sim/explore.hpp"

#include <algorithm>
#include <bit>
#include <chrono>
#include <cmath>
#include <memory>
#include <numbers>

#include "core/control/controller.hpp"
#include "core/localization/graph_mapper.hpp"
#include "core/planner/srt_explorer.hpp"
#include "hil_mocks/p3dx/sonar_ring.hpp"
#include "hil_mocks/sim/frontier_explorer.hpp"
#include "hil_mocks/world/free_space.hpp"
#include "rt/alloc_counter.hpp"

namespace splam::hil::sim {

using core::Pose2;
using core::Vec2;

namespace {

constexpr double kDegToRad = std::numbers::pi / 180.0;
// A goal the controller keeps braking for this long (an obstacle the tree did not know) is given up.
constexpr double kBlockedGiveUp_s = 6.0;
constexpr double kSonarRange_m = 5.0;

void hash_command(std::uint64_t& h, double v, double w) {
  for (const double x : {v, w}) {
    std::uint64_t bits = std::bit_cast<std::uint64_t>(x);
    for (int i = 0; i < 8; ++i) {
      h ^= bits & 0xFF;
      h *= 0x100000001B3ull;
      bits >>= 8;
    }
  }
}

/// The frontier baseline (Yamauchi): the nearest reachable frontier of an occupancy grid built
/// from the localized scans, driven to as straight legs; replanned when a leg ends, fails or is
/// blocked on the updated grid; done when no reachable frontier is left. The grid covers the
/// world's bounding box (the baseline is told it; the SRT needs no such thing).
class FrontierDriver {
 public:
  explicit FrontierDriver(const World& world) : grid_(padded(world.bounds())) {}

  void on_scan(const core::LaserScan& scan, const Pose2& T_map_base, const Pose2& T_base_laser) {
    if (done_) return;
    grid_.integrate(scan, T_map_base * T_base_laser);
    if (goal_.kind == core::MotionGoal::Kind::kSegment) {
      // What is left of the path, from where the robot is, must still be clear on the grid.
      rest_.assign(1, T_map_base.translation());
      rest_.insert(rest_.end(), path_.begin() + static_cast<std::ptrdiff_t>(leg_ + 1), path_.end());
      if (grid_.path_clear(rest_)) return;
    }
    if (!grid_.next_path(T_map_base, path_) || path_.size() < 2) {
      done_ = true;
      goal_.kind = core::MotionGoal::Kind::kNone;
      return;
    }
    ++plans_;
    leg_ = 0;
    set_leg();
  }
  void on_goal_result(bool reached) {
    goal_.kind = core::MotionGoal::Kind::kNone;  // replanned at the next scan unless legs remain
    if (reached && leg_ + 2 < path_.size()) {
      ++leg_;
      set_leg();
    }
  }
  const core::MotionGoal& goal() const { return goal_; }
  bool done() const { return done_; }
  std::uint64_t plans() const { return plans_; }

 private:
  static Box2 padded(Box2 b) {
    b.min -= Vec2(0.5, 0.5);
    b.max += Vec2(0.5, 0.5);
    return b;
  }
  void set_leg() {
    const std::uint32_t id = goal_.id + 1;
    goal_ = core::MotionGoal{};
    goal_.kind = core::MotionGoal::Kind::kSegment;
    goal_.from = path_[leg_];
    goal_.to = path_[leg_ + 1];
    goal_.id = id;
  }
  FrontierExplorer grid_;
  std::vector<Vec2> path_, rest_;
  std::size_t leg_ = 0;
  core::MotionGoal goal_;
  bool done_ = false;
  std::uint64_t plans_ = 0;
};

}  // namespace

ExploreResult run_exploration(const World& world, const ExploreParams& P, core::Localizer& localizer) {
  ExploreResult res;
  const SimParams& sp = P.sim;
  const Pose2 start = world.start();
  SimRobot robot(start, sp.odometry, sp.seed);
  UrgParams up = sp.urg;
  up.beam_period_s = P.motion_skew ? kUrgBeamPeriod_s : 0.0;
  UrgSimulator urg(world, up, urg_seed_of(sp.seed));
  localizer.reset(start);
  core::GraphMapper graph(sp.graph);
  core::SrtExplorer srt(P.planner);
  srt.reset(sp.seed);
  const bool frontier = P.explorer == ExplorerKind::kFrontier;
  FrontierDriver baseline(world);
  // The explorer the run drives by.
  auto goal = [&]() -> const core::MotionGoal& { return frontier ? baseline.goal() : srt.goal(); };
  auto goal_result = [&](bool reached, const Pose2& pose) {
    if (frontier)
      baseline.on_goal_result(reached);
    else
      srt.on_goal_result(reached, pose);
  };
  auto complete = [&] { return frontier ? baseline.done() : srt.exploration_complete(); };
  core::Controller ctl(P.control);
  const FreeSpace free_space = FreeSpace::compute(world);
  CoverageTracker coverage(free_space);

  auto scan = std::make_unique<core::LaserScan>();
  const Pose2 T_bl = sp.localizer.T_base_laser;
  const std::int64_t step_ns = sp.physics_step_ns;
  const double dt_s = static_cast<double>(step_ns) * 1e-9;
  const double max_s = P.stop_at_s > 0.0 ? std::min(P.stop_at_s, sp.max_sim_s) : sp.max_sim_s;
  const auto max_ns = static_cast<std::int64_t>(max_s * 1e9);
  res.sim.samples.reserve(static_cast<std::size_t>(max_s * 1e9 / static_cast<double>(up.period_ns)) + 2);

  std::int64_t now_ns = 0, scan_start_ns = 0;
  std::uint32_t next_beam = 0;
  urg.begin_scan(scan_start_ns, *scan);
  Pose2 odom_beam0 = robot.odom(), odom_last = robot.odom(), truth_beam0 = robot.truth();
  double frac_beam0 = -1.0, frac_last = -1.0;

  // The last localized pose and the odometry at its time: the control pose is it moved by the
  // odometry since (dead reckoning between scans), stamped with the scan's time.
  Pose2 est = start, odom_at_est = robot.odom();
  std::int64_t est_stamp_ns = 0;
  double quality = 1.0;
  std::vector<Vec2> laser_base;
  laser_base.reserve(core::kMaxBeams);
  std::array<core::SonarReading, kSonarCount> sonars{};
  double v = 0.0, w = 0.0;
  std::uint32_t goal_seen = 0;
  bool goal_active = false;
  double goal_started_s = 0.0, goal_budget_s = 0.0, blocked_s = 0.0;
  bool contact = false;
  std::uint64_t optimizations_seen = 0;
  core::RecoveryState recovery_seen = core::RecoveryState::kNominal;
  bool complete_seen = false;
  std::uint64_t scan_index = 0;

  while (now_ns <= max_ns) {
    const double t_s = static_cast<double>(now_ns) * 1e-9;
    // --- Control cycle ------------------------------------------------------------------------
    const core::MotionGoal& g = goal();
    if (g.id != goal_seen) {
      goal_seen = g.id;
      goal_active = g.kind != core::MotionGoal::Kind::kNone;
      goal_started_s = t_s;
      blocked_s = 0.0;
      if (P.verbose_events)
        res.events.push_back({t_s, "goal " + std::to_string(g.id) + " (" + core::explorer_state_name(srt.state()) +
                                       "): " + (g.kind == core::MotionGoal::Kind::kTurn ? "turn to " + std::to_string(g.heading_rad)
                                                : "(" + std::to_string(g.from.x()) + ", " + std::to_string(g.from.y()) + ") -> (" +
                                                      std::to_string(g.to.x()) + ", " + std::to_string(g.to.y()) + ") node " +
                                                      std::to_string(g.target_node)) +
                                       ", at node " + std::to_string(srt.current_node()) + " of " + std::to_string(srt.tree().size()) +
                                       ", draws " + std::to_string(srt.last_plan().draws) + " valid " + std::to_string(srt.last_plan().valid) +
                                       " arcs " + std::to_string(srt.last_plan().free_arc_bins)});
      if (g.kind == core::MotionGoal::Kind::kSegment) {
        ctl.set_goal(core::SegmentGoal{g.from, g.to, false, 0.0});
        // Generous: the way at a quarter of the top speed, plus turns.
        goal_budget_s = 30.0 + 4.0 * (g.to - g.from).norm() / P.control.v_max_mps;
      } else if (g.kind == core::MotionGoal::Kind::kTurn) {
        ctl.turn_in_place(g.heading_rad);
        goal_budget_s = 30.0;
      } else {
        ctl.cancel();
      }
    } else if (goal_active && g.kind == core::MotionGoal::Kind::kNone) {
      ctl.cancel();
      goal_active = false;
    }
    core::ControlInput in;
    in.T_map_base = est * core::between(odom_at_est, robot.odom());
    in.pose_stamp_ns = est_stamp_ns;
    in.quality = quality;
    in.now_ns = now_ns;
    in.v_meas_mps = v;
    in.w_meas_radps = w;
    in.laser_base = laser_base;
    in.sonars = sonars;
    in.bumper = contact;
    const core::VelocityCommand cmd = ctl.step(in);
    ++res.commands;
    hash_command(res.command_hash, cmd.v_mps, cmd.w_radps);
    if (cmd.reason == core::CommandReason::kSafetyStop) ++res.safety_stops;
    if (cmd.recovery != recovery_seen) {
      res.events.push_back({t_s, std::string("recovery: ") + core::recovery_state_name(cmd.recovery)});
      recovery_seen = cmd.recovery;
    }
    if (goal_active) {
      blocked_s = cmd.reason == core::CommandReason::kSafetyStop ? blocked_s + dt_s : 0.0;
      const bool gave_up = cmd.state == core::ControllerState::kGaveUp || blocked_s > kBlockedGiveUp_s ||
                           t_s - goal_started_s > goal_budget_s;
      if (cmd.state == core::ControllerState::kArrived) {
        if (P.verbose_events) res.events.push_back({t_s, "goal " + std::to_string(g.id) + " reached"});
        goal_active = false;
        goal_result(true, in.T_map_base);
      } else if (gave_up) {
        res.events.push_back({t_s, "goal " + std::to_string(g.id) + " given up (" +
                                       core::command_reason_name(cmd.reason) + ")"});
        ctl.cancel();
        goal_active = false;
        goal_result(false, in.T_map_base);
      }
    }
    v = cmd.v_mps;
    w = cmd.w_radps;

    // --- Physics: the beams swept during this step, from the pose at each beam's time ---------
    const Pose2 truth0 = robot.truth(), odom0 = robot.odom();
    bool scan_done = false;
    while (next_beam < scan->beam_count) {
      const auto tb_ns = P.motion_skew ? scan_start_ns + static_cast<std::int64_t>(std::llround(next_beam * up.beam_period_s * 1e9))
                                       : scan_start_ns;
      if (tb_ns >= now_ns + step_ns) break;
      const double tau_s = static_cast<double>(tb_ns - now_ns) * 1e-9;
      const Pose2 T_wb = unicycle_advance(truth0, v * tau_s, w * tau_s);
      const Pose2 T_wl = T_wb * T_bl;
      const double hit_m = urg.beam(T_wl, next_beam, *scan);
      coverage.add_beam(T_wl.translation(), T_wl.th_rad + scan->geometry.angle(next_beam),
                        hit_m >= 0.0 ? hit_m : up.range_max_m);
      if (next_beam == 0) {
        frac_beam0 = tau_s / dt_s;
        truth_beam0 = T_wb;
      }
      if (next_beam + 1 == scan->beam_count) {
        frac_last = tau_s / dt_s;
        scan_done = true;
      }
      ++next_beam;
    }
    robot.step(v, w, dt_s);
    if (frac_beam0 >= 0.0) {
      odom_beam0 = core::interpolate(odom0, robot.odom(), frac_beam0);
      frac_beam0 = -1.0;
    }
    const bool touching = world.disk_collides(robot.truth().translation());
    if (touching && !contact) {
      ++res.collisions;
      res.events.push_back({t_s, "collision with a wall (bumper)"});
    }
    contact = touching;
    now_ns += step_ns;
    if (!scan_done) continue;

    // --- A scan is complete: localize, close loops, plan --------------------------------------
    odom_last = core::interpolate(odom0, robot.odom(), frac_last);
    const std::uint64_t a0 = rt::thread_allocations();
    const auto t0 = std::chrono::steady_clock::now();
    const core::LocalizationResult r =
        P.motion_skew && P.deskew ? localizer.process(*scan, odom_beam0, odom_last) : localizer.process(*scan, odom_beam0);
    const auto t1 = std::chrono::steady_clock::now();
    res.sim.allocations_in_localizer += rt::thread_allocations() - a0;
    graph.after_scan(localizer, r);
    if (graph.optimizations() != optimizations_seen) {
      optimizations_seen = graph.optimizations();
      srt.relocate([&](std::uint64_t i) { return graph.corrected_pose(static_cast<std::size_t>(i)); });
    }
    est = localizer.pose();
    odom_at_est = odom_beam0;
    est_stamp_ns = scan->stamp_ns;
    quality = r.quality;
    if (quality < P.control.min_quality) ++res.low_quality_scans;
    laser_base.clear();
    for (std::uint32_t i = 0; i < scan->beam_count; ++i) {
      if (!scan->valid(i)) continue;
      const double a = scan->geometry.angle(i), rr = scan->range_m[i];
      laser_base.push_back(T_bl.transform(Vec2(rr * std::cos(a), rr * std::sin(a))));
    }
    const Pose2 truth_now = robot.truth();
    for (int k = 0; k < kSonarCount; ++k) {
      const SonarMount& m = kSonars[k];
      const Vec2 o = truth_now.transform({m.x_mm * 1e-3, m.y_mm * 1e-3});
      const auto hit = world.ray_cast(o, truth_now.th_rad + m.th_deg * kDegToRad, kSonarRange_m);
      sonars[static_cast<std::size_t>(k)] = {m.x_mm * 1e-3, m.y_mm * 1e-3, m.th_deg * kDegToRad,
                                             hit ? hit->range_m : 0.0};
    }
    const double scan_t_s = static_cast<double>(scan->stamp_ns) * 1e-9;
    if (frontier)
      baseline.on_scan(*scan, est, T_bl);
    else
      srt.on_scan(*scan, est, T_bl, scan_index, scan_t_s, localizer.map());
    if (!frontier && srt.current_node() >= 0) {
      const Vec2 home = srt.tree().node(srt.current_node()).T_map_node.translation();
      ctl.set_recovery_target(home, srt.segment_in_safe_region(est.translation(), home));
    }
    if (P.on_scan) P.on_scan(srt, truth_beam0, scan_t_s);
    res.sim.samples.push_back(make_sample(*scan, r, localizer, truth_beam0, odom_beam0, robot.distance_m(),
                                          std::chrono::duration<double, std::micro>(t1 - t0).count()));
    ++scan_index;
    if (res.time_to_95_s < 0.0 && coverage.coverage() >= 0.95) {
      res.time_to_95_s = scan_t_s;
      res.path_to_95_m = robot.distance_m();
    }
    if (complete() && !complete_seen) {
      complete_seen = true;
      res.events.push_back({scan_t_s, "exploration finished: " +
                                          (frontier ? std::to_string(baseline.plans()) + " frontier plans"
                                                    : std::to_string(srt.tree().size()) + " nodes") +
                                          ", coverage " +
                                          std::to_string(coverage.coverage())});
    }
    // The next sweep.
    scan_start_ns += up.period_ns;
    next_beam = 0;
    urg.begin_scan(scan_start_ns, *scan);
    const bool finished = frontier ? baseline.done() : srt.state() == core::ExplorerState::kFinished;
    if (finished && std::abs(v) < 1e-3 && std::abs(w) < 1e-3) break;
  }
  res.end_s = static_cast<double>(now_ns) * 1e-9;
  res.sim.distance_m = robot.distance_m();
  res.sim.collided = res.collisions > 0;
  res.sim.tour_finished = frontier ? baseline.done() : srt.state() == core::ExplorerState::kFinished;
  finish_result(res.sim, graph, localizer);
  res.coverage = coverage.coverage();
  res.exploration_complete = complete();
  res.srt_nodes = srt.tree().size();
  res.tree_full = srt.tree_full();
  res.plans = frontier ? baseline.plans() : srt.plans();
  for (int i = 1; i < srt.tree().size(); ++i) {
    const core::SrtNode& n = srt.tree().node(i);
    res.tree_edges.push_back({srt.tree().node(n.parent).T_map_node.translation(), n.T_map_node.translation()});
  }
  if (res.tree_full) res.events.push_back({res.end_s, "the tree is full: it stopped growing"});
  return res;
}

}  // namespace splam::hil::sim
