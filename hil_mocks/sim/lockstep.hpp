#pragma once
// The lockstep simulation harness: a P3DX (unicycle kinematics) driven through a tour's waypoints
// in a World, odometry with systematic and random error, URG-04LX scans by ray casting from the
// true pose, and the core Localizer fed scan by scan in the same thread: no drivers, no ptys, no
// clock (simulated time only), so a run is exactly reproducible from its seed.
//
// The follower steers on the true pose (the harness tests localization, not control: the robot
// must stay on the collision-checked tour whatever the estimate does).
#include <cstdint>
#include <memory>
#include <random>
#include <span>
#include <vector>

#include "core/features/feature_params.hpp"
#include "core/geometry/pose2.hpp"
#include "core/localization/graph_mapper.hpp"
#include "core/localization/localizer.hpp"
#include "core/map/feature_map.hpp"
#include "core/scan/laser_scan.hpp"
#include "hil_mocks/sim/sim_config.hpp"
#include "hil_mocks/world/tour.hpp"
#include "hil_mocks/world/world.hpp"

namespace splam::hil::sim {

/// The URG-04LX as the harness sees it: steps 44..725 of 1024 per turn, 1% range noise.
struct UrgParams {
  int beams = 682;
  double step_rad = 2.0 * 3.14159265358979323846 / 1024.0;  // 0.3516 deg
  int first_step_from_front = 44 - 384;                      // beam 0 at -119.5 deg
  double range_max_m = 5.6;
  double range_min_m = 0.02;
  double noise_fraction = 0.01;   // sigma = noise_fraction * range
  double noise_min_m = 0.003;
  std::int64_t period_ns = 100'000'000;
  // Time between beams in the geometry the scans carry: 0 for scan() (all beams from one pose);
  // the exploration harness casts beam by beam at 100 ms / 1024 steps (motion skew) and sets it.
  double beam_period_s = 0.0;
};

/// The URG-04LX's time between steps: one turn of 1024 steps in 100 ms.
inline constexpr double kUrgBeamPeriod_s = 0.1 / 1024.0;

/// Exact unicycle motion (an arc of length ds turning dth) from p.
core::Pose2 unicycle_advance(const core::Pose2& p, double ds, double dth);

struct FollowerParams {
  double v_max_mps = 0.5;
  double w_max_radps = 1.0;
  double k_heading = 2.5;           // w = k * heading error
  double turn_in_place_rad = 0.15;  // above this heading error: stop and turn
  double reach_m = 0.03;            // waypoint reached
  double k_cross = 1.5;             // steering toward the leg (cross-track gain, rad per m)
};

struct SimParams {
  OdometryErrorParams odometry;
  UrgParams urg;
  FollowerParams follower;
  core::FeatureParams features;
  core::LocalizerParams localizer;
  core::MapParams map;
  core::GraphMapperParams graph;  // loop closure (off unless enabled)
  std::int64_t physics_step_ns = 10'000'000;
  std::uint32_t seed = 1;
  double max_sim_s = 7200.0;  // stop even if the tour is not finished
};

/// One scan's figures.
struct SimSample {
  double t_s = 0.0;
  core::Pose2 truth, odom, estimate;  // estimate: as the localizer gave it at this scan
  core::Pose2 corrected;              // the estimate as the pose graph places it at the end
  double distance_m = 0.0;  // travelled (truth) so far
  double pos_err_m = 0.0, heading_err_rad = 0.0;
  double odom_pos_err_m = 0.0;
  int matched = 0;
  int matched_points = 0;
  int degenerate_dims = 0;
  double residual_rms_m = 0.0;
  double quality = 0.0;
  // The localizer's learnt odometry calibration after this scan (1, 0, 1 when off).
  double rot_scale = 1.0, rot_per_m = 0.0, trans_scale = 1.0;
  // The map update of this scan.
  int observed = 0, added = 0, extended = 0, merged = 0, pruned = 0, reshaped = 0;
  core::LocStatus status = core::LocStatus::kInitialized;
  double latency_us = 0.0;
};

struct SimResult {
  std::vector<SimSample> samples;
  bool tour_finished = false;
  bool collided = false;
  double distance_m = 0.0;
  // Of the trajectory as the pose graph places it at the end (the online estimates without loop
  // closure), and of the online estimates (each as given at its scan).
  double ate_rmse_m = 0.0, odom_ate_rmse_m = 0.0;
  double online_ate_rmse_m = 0.0, online_max_heading_err_deg = 0.0;
  // After the rigid motion that best aligns the estimates with the truth (aligned_ate_rmse_m).
  double ate_aligned_rmse_m = 0.0, ate_alignment_deg = 0.0;
  double max_pos_err_m = 0.0, max_heading_err_deg = 0.0;
  double final_pos_err_m = 0.0, final_heading_err_deg = 0.0;
  std::uint64_t prediction_only = 0;
  std::uint64_t allocations_in_localizer = 0;  // heap allocations inside process() calls
  std::uint64_t loop_edges = 0, optimizations = 0;  // the pose graph's
  int graph_nodes = 0;
  int features = 0;
  double odometry_scale = 1.0;  // the localizer's learnt distance scale at the end
  double odometry_rotation_scale = 1.0, odometry_rotation_per_m = 0.0;  // and rotation correction
};

/// A simulated P3DX: true pose, odometry with error. Deterministic from its seed.
class SimRobot {
 public:
  SimRobot(const core::Pose2& start, const OdometryErrorParams& params, std::uint32_t seed);
  /// Advances the truth by the unicycle motion (v, w) over dt and the odometry by its measurement.
  void step(double v_mps, double w_radps, double dt_s);
  const core::Pose2& truth() const { return truth_; }
  const core::Pose2& odom() const { return odom_; }
  double distance_m() const { return distance_m_; }

 private:
  OdometryErrorParams p_;
  core::Pose2 truth_, odom_;
  double distance_m_ = 0.0;
  std::mt19937 rng_;
  std::normal_distribution<double> gauss_{0.0, 1.0};
};

/// Follows a tour's waypoints in order: turn in place toward the next one, then drive to it.
class WaypointFollower {
 public:
  WaypointFollower(const Tour& tour, const FollowerParams& params);
  /// The command for the robot at `pose`; false once the last waypoint is reached.
  bool command(const core::Pose2& pose, double& v_mps, double& w_radps);
  std::size_t next_waypoint() const { return next_; }

 private:
  const Tour& tour_;
  FollowerParams p_;
  std::size_t next_ = 1;
};

/// Fills a URG-04LX scan from the true laser pose by ray casting (no-return beyond range_max_m).
class UrgSimulator {
 public:
  UrgSimulator(const World& world, const UrgParams& params, std::uint32_t seed);
  /// [rt] One scan from T_world_laser, stamped stamp_ns.
  void scan(const core::Pose2& T_world_laser, std::int64_t stamp_ns, core::LaserScan& out);
  /// [rt] A scan cast beam by beam as the laser moves: begin_scan() sets its header, beam() casts
  /// beam i from the laser's pose at that beam's time and returns the true range (-1: no hit).
  void begin_scan(std::int64_t stamp_ns, core::LaserScan& out);
  double beam(const core::Pose2& T_world_laser, std::uint32_t i, core::LaserScan& out);
  core::ScanGeometry geometry() const;

 private:
  const World& world_;
  UrgParams p_;
  std::uint64_t sequence_ = 0;
  std::mt19937 rng_;
  std::normal_distribution<double> gauss_{0.0, 1.0};
};

/// The harness's parameters from a config's sections (config/sim.toml: [sim], [features],
/// [localization], [map]); the rest (URG-04LX, follower, steps) keeps the built-in values.
SimParams sim_params(const SimConfig& sim, const core::FeatureParams& features, const core::LocalizerParams& localizer,
                     const core::MapParams& map, std::uint32_t seed = 1);

/// A localizer with the harness's parameters (laser mounted at the base centre).
std::unique_ptr<core::Localizer> make_localizer(const SimParams& params);

/// ATE RMSE of the estimates after the rigid 2-D motion that best fits them to the truth (the
/// closed-form least-squares rotation and translation: the TUM RGB-D benchmark's ATE). The raw
/// ATE needs no alignment here (the estimate starts at the true pose); this one leaves out an
/// error shared by the whole run, such as the map turned about a point. rotation_rad (optional)
/// receives the alignment's rotation.
double aligned_ate_rmse_m(std::span<const SimSample> samples, double* rotation_rad = nullptr,
                          core::Pose2 SimSample::*pose = &SimSample::estimate);

/// The simulated laser's noise seed for a run's seed.
std::uint32_t urg_seed_of(std::uint32_t seed);
/// One scan's figures from the localizer's result (the online estimate; corrected is set later).
SimSample make_sample(const core::LaserScan& scan, const core::LocalizationResult& r, const core::Localizer& localizer,
                      const core::Pose2& truth, const core::Pose2& odom, double distance_m, double latency_us);
/// The run's figures from its samples: the online ones (ATE, worst heading, prediction-only
/// scans), the trajectory as the graph places it at the end (ATE, worst errors, alignment), the
/// graph's and the localizer's figures.
void finish_result(SimResult& res, const core::GraphMapper& graph, const core::Localizer& localizer);

/// Runs the tour in lockstep: physics every physics_step_ns, a scan and a localizer step every
/// urg.period_ns. The robot starts on the first waypoint facing the second; the localizer is reset
/// to that true pose (the map frame is the world frame). The localizer is the caller's (its map is
/// there to read after the run). With `fixed_map`, the localizer (update_map off, or
/// std::invalid_argument) localizes against a copy of that map instead of mapping.
SimResult run_tour(const World& world, const Tour& tour, const SimParams& params, core::Localizer& localizer,
                   const core::FeatureMap* fixed_map = nullptr);

/// Maps the tour from the true poses (Localizer::process_known_pose, on scans of their own noise):
/// a map with no drift in it. run_tour against it measures the localizer alone, apart from the
/// drift that mapping from estimated poses leaves in the map.
void map_tour_from_truth(const World& world, const Tour& tour, const SimParams& params, core::Localizer& mapper);

/// Both steps: the tour mapped from the true poses, then run_tour against that fixed map with a
/// localizer of `params` that does not map (returned in `localizer`, holding a copy of the map).
SimResult run_tour_on_truth_map(const World& world, const Tour& tour, const SimParams& params,
                                std::unique_ptr<core::Localizer>& localizer);

}  // namespace splam::hil::sim
