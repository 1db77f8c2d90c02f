#include "hil_mocks/sim/lockstep.hpp"

#include <algorithm>
#include <chrono>
#include <cmath>
#include <numbers>
#include <stdexcept>

#include "rt/alloc_counter.hpp"

namespace splam::hil::sim {

using core::Pose2;
using core::Vec2;

SimRobot::SimRobot(const Pose2& start, const OdometryErrorParams& params, std::uint32_t seed)
    : p_(params), truth_(start), odom_(start), rng_(seed) {}

Pose2 unicycle_advance(const Pose2& p, double ds, double dth) {
  const double mid = p.th_rad + 0.5 * dth;
  // Chord of the arc: 2 sin(dth/2) / dth * ds (-> ds for a straight step).
  const double chord = std::abs(dth) > 1e-9 ? ds * std::sin(0.5 * dth) / (0.5 * dth) : ds;
  return {p.x_m + chord * std::cos(mid), p.y_m + chord * std::sin(mid), core::wrap_angle(p.th_rad + dth)};
}

void SimRobot::step(double v_mps, double w_radps, double dt_s) {
  const double ds = v_mps * dt_s, dth = w_radps * dt_s;
  truth_ = unicycle_advance(truth_, ds, dth);
  distance_m_ += std::abs(ds);
  const double ads = std::abs(ds), adth = std::abs(dth);
  const double ds_o = ds * (1.0 + p_.scale_error) + gauss_(rng_) * p_.trans_noise_m_per_sqrt_m * std::sqrt(ads);
  const double dth_o = dth * (1.0 + p_.rot_scale_error) + p_.heading_bias_rad_per_m * ads +
                       gauss_(rng_) * p_.rot_noise_rad_per_sqrt_m * std::sqrt(ads) +
                       gauss_(rng_) * p_.rot_noise_rad_per_sqrt_rad * std::sqrt(adth);
  odom_ = unicycle_advance(odom_, ds_o, dth_o);
}

WaypointFollower::WaypointFollower(const Tour& tour, const FollowerParams& params) : tour_(tour), p_(params) {}

bool WaypointFollower::command(const Pose2& pose, double& v, double& w) {
  v = w = 0.0;
  const auto& wp = tour_.waypoints;
  while (next_ < wp.size()) {
    const Vec2 a = wp[next_ - 1], b = wp[next_];
    const Vec2 to_b = b - pose.translation();
    const Vec2 leg = b - a;
    // Reached, or past the end of the leg (its projection beyond b).
    const bool passed = leg.squaredNorm() > 1e-12 && leg.dot(to_b) < 0.0;
    if (to_b.norm() < p_.reach_m || passed) {
      ++next_;
      continue;
    }
    const double dist = to_b.norm();
    const double desired = std::atan2(to_b.y(), to_b.x());
    const double err = core::wrap_angle(desired - pose.th_rad);
    w = std::clamp(p_.k_heading * err, -p_.w_max_radps, p_.w_max_radps);
    if (std::abs(err) > p_.turn_in_place_rad && dist > 0.15) return true;  // turn in place first
    v = std::min(p_.v_max_mps, 0.8 * dist + 0.05) * std::max(0.0, std::cos(err));
    return true;
  }
  return false;
}

UrgSimulator::UrgSimulator(const World& world, const UrgParams& params, std::uint32_t seed)
    : world_(world), p_(params), rng_(seed) {}

core::ScanGeometry UrgSimulator::geometry() const {
  core::ScanGeometry g;
  g.angle_min_rad = p_.first_step_from_front * p_.step_rad;
  g.angle_step_rad = p_.step_rad;
  g.range_min_m = p_.range_min_m;
  g.range_max_m = p_.range_max_m;
  g.beam_period_s = p_.beam_period_s;  // 0: scan() casts every beam from one pose (no motion skew)
  return g;
}

void UrgSimulator::begin_scan(std::int64_t stamp_ns, core::LaserScan& out) {
  out.geometry = geometry();
  out.beam_count = static_cast<std::uint32_t>(std::min<int>(p_.beams, static_cast<int>(core::kMaxBeams)));
  out.stamp_ns = stamp_ns;
  out.sequence = sequence_++;
}

double UrgSimulator::beam(const Pose2& T_world_laser, std::uint32_t i, core::LaserScan& out) {
  const double a = T_world_laser.th_rad + out.geometry.angle(i);
  const auto hit = world_.ray_cast(T_world_laser.translation(), a, p_.range_max_m);
  if (!hit) {
    out.range_m[i] = 0.0f;
    out.code[i] = core::kBeamNoReturn;
    return -1.0;
  }
  const double sigma = std::max(p_.noise_min_m, p_.noise_fraction * hit->range_m);
  const double r = hit->range_m + sigma * gauss_(rng_);
  if (r < p_.range_min_m || r > p_.range_max_m) {
    out.range_m[i] = 0.0f;
    out.code[i] = r > p_.range_max_m ? core::kBeamNoReturn : core::kBeamOutOfRange;
  } else {
    out.range_m[i] = static_cast<float>(r);
    out.code[i] = core::kBeamValid;
  }
  return hit->range_m;
}

void UrgSimulator::scan(const Pose2& T_world_laser, std::int64_t stamp_ns, core::LaserScan& out) {
  begin_scan(stamp_ns, out);
  for (std::uint32_t i = 0; i < out.beam_count; ++i) beam(T_world_laser, i, out);
}

SimParams sim_params(const SimConfig& sim, const core::FeatureParams& features, const core::LocalizerParams& localizer,
                     const core::MapParams& map, std::uint32_t seed) {
  SimParams p;
  p.odometry = sim.odometry;
  p.features = features;
  p.localizer = localizer;
  p.map = map;
  p.seed = seed;
  return p;
}

std::unique_ptr<core::Localizer> make_localizer(const SimParams& params) {
  return std::make_unique<core::Localizer>(params.features, params.localizer, params.map);
}

namespace {

/// The robot starts on the first waypoint facing the second.
Pose2 tour_start(const Tour& tour) {
  const Vec2 w0 = tour.waypoints[0], w1 = tour.waypoints[1];
  return {w0.x(), w0.y(), std::atan2(w1.y() - w0.y(), w1.x() - w0.x())};
}


/// The tour in lockstep (see run_tour); `on_scan(scan, truth, odom, distance_m)` runs at every
/// scan. Returns whether the tour finished; `collided` is set when the robot's disk touched a wall.
template <typename OnScan>
bool drive_tour(const World& world, const Tour& tour, const SimParams& params, std::uint32_t urg_seed,
                bool& collided, OnScan&& on_scan) {
  SimRobot robot(tour_start(tour), params.odometry, params.seed);
  WaypointFollower follower(tour, params.follower);
  UrgSimulator urg(world, params.urg, urg_seed);
  const Pose2 T_base_laser = params.localizer.T_base_laser;
  auto scan = std::make_unique<core::LaserScan>();
  const double dt_s = static_cast<double>(params.physics_step_ns) * 1e-9;
  const std::int64_t max_ns = static_cast<std::int64_t>(params.max_sim_s * 1e9);
  std::int64_t now_ns = 0, next_scan_ns = 0;
  bool driving = true;
  int steps = 0;
  while (now_ns <= max_ns) {
    if (now_ns >= next_scan_ns) {
      urg.scan(robot.truth() * T_base_laser, now_ns, *scan);
      on_scan(*scan, robot.truth(), robot.odom(), robot.distance_m());
      next_scan_ns += params.urg.period_ns;
      if (!driving) break;  // one last scan at the end of the tour
    }
    double v = 0.0, w = 0.0;
    driving = follower.command(robot.truth(), v, w);
    if (driving) {
      robot.step(v, w, dt_s);
      if (++steps % 10 == 0 && world.disk_collides(robot.truth().translation())) collided = true;
    }
    now_ns += params.physics_step_ns;
  }
  return !driving;
}

}  // namespace

void map_tour_from_truth(const World& world, const Tour& tour, const SimParams& params, core::Localizer& mapper) {
  if (tour.waypoints.size() < 2) return;
  mapper.reset(tour_start(tour));
  bool collided = false;
  // Scans of their own noise: the localizing run's scans are not the ones the map was made of.
  drive_tour(world, tour, params, urg_seed_of(params.seed) ^ 0x5a5a5a5au, collided,
             [&](const core::LaserScan& scan, const Pose2& truth, const Pose2&, double) {
               mapper.process_known_pose(scan, truth);
             });
}

SimResult run_tour_on_truth_map(const World& world, const Tour& tour, const SimParams& params,
                                std::unique_ptr<core::Localizer>& localizer) {
  auto mapper = make_localizer(params);
  map_tour_from_truth(world, tour, params, *mapper);
  SimParams fixed = params;
  fixed.localizer.update_map = false;
  localizer = make_localizer(fixed);
  return run_tour(world, tour, fixed, *localizer, &mapper->map());
}

double aligned_ate_rmse_m(std::span<const SimSample> samples, double* rotation_rad, core::Pose2 SimSample::*pose) {
  if (rotation_rad != nullptr) *rotation_rad = 0.0;
  if (samples.empty()) return 0.0;
  const double n = static_cast<double>(samples.size());
  Eigen::Vector2d me = Eigen::Vector2d::Zero(), mt = Eigen::Vector2d::Zero();
  for (const SimSample& s : samples) {
    me += (s.*pose).translation();
    mt += s.truth.translation();
  }
  me /= n;
  mt /= n;
  // The rotation that maximises sum t_i . R e_i (centred): atan2 of the summed cross and dot.
  double dot = 0.0, cross = 0.0;
  for (const SimSample& s : samples) {
    const Eigen::Vector2d e = (s.*pose).translation() - me, t = s.truth.translation() - mt;
    dot += e.dot(t);
    cross += e.x() * t.y() - e.y() * t.x();
  }
  const double th = std::atan2(cross, dot);
  const double c = std::cos(th), sn = std::sin(th);
  Eigen::Matrix2d R;
  R << c, -sn, sn, c;
  double sq = 0.0;
  for (const SimSample& s : samples)
    sq += (R * ((s.*pose).translation() - me) + mt - s.truth.translation()).squaredNorm();
  if (rotation_rad != nullptr) *rotation_rad = th;
  return std::sqrt(sq / n);
}

std::uint32_t urg_seed_of(std::uint32_t seed) { return seed * 7919u + 17u; }

SimSample make_sample(const core::LaserScan& scan, const core::LocalizationResult& r, const core::Localizer& localizer,
                      const Pose2& truth, const Pose2& odom, double distance_m, double latency_us) {
  SimSample s;
  s.t_s = static_cast<double>(scan.stamp_ns) * 1e-9;
  s.truth = truth;
  s.odom = odom;
  s.estimate = r.T_map_base;
  s.distance_m = distance_m;
  s.pos_err_m = (r.T_map_base.translation() - truth.translation()).norm();
  s.heading_err_rad = std::abs(core::wrap_angle(r.T_map_base.th_rad - truth.th_rad));
  s.odom_pos_err_m = (odom.translation() - truth.translation()).norm();
  s.matched = r.matched;
  s.matched_points = r.matched_points;
  s.degenerate_dims = r.degenerate_dims;
  s.residual_rms_m = r.residual_rms_m;
  s.quality = r.quality;
  s.rot_scale = localizer.odometry_rotation_scale();
  s.rot_per_m = localizer.odometry_rotation_per_m();
  s.trans_scale = localizer.odometry_translation_scale();
  s.observed = r.observed;
  s.added = r.added;
  s.extended = r.extended;
  s.merged = r.merged;
  s.pruned = r.pruned;
  s.reshaped = r.reshaped;
  s.status = r.status;
  s.latency_us = latency_us;
  return s;
}

void finish_result(SimResult& res, const core::GraphMapper& graph, const core::Localizer& localizer) {
  const double n = static_cast<double>(std::max<std::size_t>(res.samples.size(), 1));
  // The online figures, from each sample's errors as given at its scan (before the graph's).
  double sq = 0.0, sq_odo = 0.0;
  for (const SimSample& s : res.samples) {
    if (s.status == core::LocStatus::kPredictionOnly) ++res.prediction_only;
    sq += s.pos_err_m * s.pos_err_m;
    sq_odo += s.odom_pos_err_m * s.odom_pos_err_m;
    res.online_max_heading_err_deg =
        std::max(res.online_max_heading_err_deg, s.heading_err_rad * 180.0 / std::numbers::pi);
  }
  res.online_ate_rmse_m = std::sqrt(sq / n);
  res.odom_ate_rmse_m = std::sqrt(sq_odo / n);
  // The trajectory as the graph places it now (the online estimates where it is off).
  double sq_c = 0.0;
  for (std::size_t i = 0; i < res.samples.size(); ++i) {
    SimSample& s = res.samples[i];
    s.corrected = i < graph.scan_count() ? graph.corrected_pose(i) : s.estimate;
    s.pos_err_m = (s.corrected.translation() - s.truth.translation()).norm();
    s.heading_err_rad = std::abs(core::wrap_angle(s.corrected.th_rad - s.truth.th_rad));
    sq_c += s.pos_err_m * s.pos_err_m;
    res.max_pos_err_m = std::max(res.max_pos_err_m, s.pos_err_m);
    res.max_heading_err_deg = std::max(res.max_heading_err_deg, s.heading_err_rad * 180.0 / std::numbers::pi);
  }
  res.ate_rmse_m = std::sqrt(sq_c / n);
  res.loop_edges = graph.loop_edges();
  res.optimizations = graph.optimizations();
  res.graph_nodes = graph.graph().node_count();
  double alignment_rad = 0.0;
  res.ate_aligned_rmse_m = aligned_ate_rmse_m(res.samples, &alignment_rad, &SimSample::corrected);
  res.ate_alignment_deg = alignment_rad * 180.0 / std::numbers::pi;
  if (!res.samples.empty()) {
    res.final_pos_err_m = res.samples.back().pos_err_m;
    res.final_heading_err_deg = res.samples.back().heading_err_rad * 180.0 / std::numbers::pi;
  }
  res.features = localizer.map().size();
  res.odometry_scale = localizer.odometry_translation_scale();
  res.odometry_rotation_scale = localizer.odometry_rotation_scale();
  res.odometry_rotation_per_m = localizer.odometry_rotation_per_m();
}

SimResult run_tour(const World& world, const Tour& tour, const SimParams& params, core::Localizer& localizer,
                   const core::FeatureMap* fixed_map) {
  SimResult res;
  if (tour.waypoints.size() < 2) return res;
  if (fixed_map != nullptr && localizer.params().update_map)
    throw std::invalid_argument("run_tour: a fixed map needs a localizer with update_map off");
  localizer.reset(tour_start(tour));
  if (fixed_map != nullptr) localizer.mutable_map() = *fixed_map;
  core::GraphMapperParams gp = params.graph;
  if (fixed_map != nullptr) gp.enabled = false;  // a fixed map is not corrected
  core::GraphMapper graph(gp);
  res.samples.reserve(static_cast<std::size_t>(params.max_sim_s * 1e9 / static_cast<double>(params.urg.period_ns)) + 2);
  const bool finished = drive_tour(
      world, tour, params, urg_seed_of(params.seed), res.collided,
      [&](const core::LaserScan& scan, const Pose2& truth, const Pose2& odom, double distance_m) {
        const std::uint64_t a0 = rt::thread_allocations();
        const auto t0 = std::chrono::steady_clock::now();
        const core::LocalizationResult r = localizer.process(scan, odom);
        const auto t1 = std::chrono::steady_clock::now();
        res.allocations_in_localizer += rt::thread_allocations() - a0;
        graph.after_scan(localizer, r);  // loop closure: may move the map and the pose
        SimSample s = make_sample(scan, r, localizer, truth, odom, distance_m,
                                  std::chrono::duration<double, std::micro>(t1 - t0).count());
        res.samples.push_back(s);
        res.distance_m = distance_m;
      });
  res.tour_finished = finished;
  finish_result(res, graph, localizer);
  return res;
}

}  // namespace splam::hil::sim
