#pragma once
// Localization against the feature map, and the map update (paper section 3, from "Once the
// data from the sensor are segmented"). Per scan:
//   1. features (FeatureExtractor), in the sensor frame;
//   2. prediction: the odometry increment since the last scan applied to the last estimate, with
//      a motion-noise model for the covariance;
//   3. crude association (paper): an observed and a map feature are candidates when two of their
//      control points are closer than d_min, or (a long map feature seen in part) when most of the
//      observed curve lies within d_min of the map curve; candidates come from the map's grid;
//   4. fine association: the concordance of Fig. 5 (ends a, d of the observed curve, closest points
//      b, e on the map curve; where b or e is an end of the map curve, the closest point c, f of the
//      observed curve to it; the overlaps brought to equal arc length, trimming the longer when
//      they differ by more than l_max), then the end-to-end check of Fig. 6;
//   5. pose correction: robust Gauss-Newton, point to curve, of the observed points of the
//      associated features onto their map curves, seeded by the prediction; directions the
//      matches leave unconstrained (the smallest eigenvalues of the normal matrix: a long straight
//      corridor) keep the prediction; covariance from the normal equations; a quality in [0, 1];
//   6. map update at the corrected pose: unmatched features added, matched ones refined and
//      extended, overlapping duplicates merged, features seen once and seen through later pruned.
// Everything is allocated at construction; process() does not allocate, lock, log or throw.
// Each step is a file of its own: localizer_internal.hpp lists them.
#include <Eigen/Core>
#include <array>
#include <cstdint>
#include <memory>
#include <span>
#include <vector>

#include "core/features/feature.hpp"
#include "core/features/feature_extractor.hpp"
#include "core/geometry/pose2.hpp"
#include "core/map/feature_map.hpp"
#include "core/scan/laser_scan.hpp"

namespace splam::core {

struct LocalizerParams {
  Pose2 T_base_laser{};            // laser mounting on the base

  // Association (paper).
  int min_observed_points = 3;     // observed features with fewer points are not associated
  double d_min_m = 0.5;            // crude: control points (or observed points) this close
  double l_max_m = 0.3;            // fine: overlaps differing by more are trimmed to equal length
  double end_check_m = 0.45;       // fine: end-to-end distance check (Fig. 6)
  double min_overlap_m = 0.15;     // an association must share at least this much curve
  int max_candidates = 64;         // map features examined per observed feature
  int max_associations = 4;        // accepted map features per observed feature

  // Pose correction.
  int iterations = 12;
  int association_rounds = 2;      // re-associate at the corrected pose when it moved by more than:
  double reassociate_m = 0.02;
  double reassociate_rad = 0.01;
  double point_gate_m = 0.35;      // residual beyond which a point is dropped (first iteration)
  double point_gate_min_m = 0.12;  // the gate shrinks to max(this, 4 sigma)
  double huber_m = 0.03;           // robust kernel (Huber) threshold on point residuals
  bool use_prior = true;           // the odometry prediction as a prior in the pose solve
  double point_sigma_m = 0.05;     // noise of one point-to-curve residual (map error included)
  double independent_points = 100; // the scan's information is capped at this many points
  double young_feature_observations = 2.0;  // point weight obs / (obs + this)
  // ... obs of the part of the map curve the point falls on (its vertices' observations), not of
  // the whole feature: the tip a curve was just extended by, placed from the current pose, holds
  // the pose no more than a new feature would (with exact odometry round a ring of concentric
  // walls, 0.045 m ATE RMSE and 0.60 deg at worst without this, 0.017 m and 0.39 deg with it).
  bool young_by_part = true;
  int max_points = 500;            // points used per scan (evenly thinned beyond)
  int min_matches = 25;            // matched points below this: prediction only
  double degenerate_eig = 15.0;    // normal-matrix eigenvalue (in effective points) below which a
                                   // direction is unconstrained and keeps the prediction
  double rotation_scale_m = 2.0;   // lever arm that makes a rotation comparable to a translation
  double range_weight_ref_m = 0.0;  // point weight range / this (clamped below): 0 = equal weights
  double range_weight_min = 0.25, range_weight_max = 4.0;
  double support_m = 0.05;          // a point this close to its map curve supports the pose
  double recheck_rotation_rad = 0.0; // heading corrections beyond this are checked against the
                                     // prediction's heading (solved with it locked first): 0 = off
  double recheck_support_ratio = 0.95;  // ... which wins with this share of the support
  double max_correction_m = 0.6;   // corrections beyond these are refused (wrong association)
  double max_correction_rad = 0.25;
  double converge_m = 1e-4, converge_rad = 1e-5;
  // Wall ends (a corner, a door jamb: Feature::end_point) held along the wall to the map's end
  // marks: the only constraint along a corridor, or round a ring of concentric walls, where the
  // points on the walls say nothing. An end's information is end_weight / (its sigma^2 + the
  // mark's); 0 leaves ends out of the solve (marks are still kept in the map).
  double end_weight = 0.0;
  double end_gate_m = 0.25;     // an observed end this close to a mark is held to it ...
  double end_gate_min_m = 0.06; // ... the gate shrinking with the point gate, not below this
  double end_huber_sigmas = 2.0;  // robust kernel on end residuals, in their sigmas
  // A mark's variance scaled up by its observations' scatter beyond their sigmas
  // (EndMark::variance_m2): an end that moves with the viewpoint (a wall end half hidden behind
  // another wall's corner) holds the pose that much less.
  bool end_scatter = true;

  // Motion noise (standard deviations, per metre travelled / per radian turned). Loose on purpose:
  // the real logs' odometry turns badly (FR079: 2.3 deg per 10 s); tighter values cost accuracy.
  double noise_trans_per_m = 0.2;
  double noise_rot_per_m = 0.1;
  double noise_rot_per_rad = 0.5;
  double noise_trans_floor_m = 0.002;  // per scan, even standing still
  double noise_rot_floor_rad = 0.01;

  // Scan-to-scan prediction: the increment since the last scan measured by matching this scan's
  // features to the last scan's (seeded by the odometry) replaces the odometry increment in the
  // prediction, with its covariance. For odometry that turns badly (the CARMEN logs).
  bool scan_to_scan = false;
  int scan_to_scan_capacity = 512;  // features kept of the last scan
  double scan_to_scan_cov_scale = 1.0;  // the increment's covariance times this in the prediction

  // Online odometry calibration: the rotation scale and heading drift per metre, learnt by least
  // squares from well-constrained scans and applied to the prediction.
  bool calibrate_odometry = false;  // on in sim.toml and splamd.toml (the P3DX): validated on the sim tours
  double calibration_forgetting = 0.998;   // per scan
  double calibration_regularization = 0.05;  // rad^2 / m^2 of prior toward no correction
  // Online calibration of the odometry's distance scale (wheel radius error), learnt the same way
  // from well-constrained scans: without it a direction the scans leave unconstrained (along a
  // corridor) drifts with the whole scale error. Off by default (behaviour unchanged).
  bool calibrate_odometry_scale = false;
  double scale_calibration_forgetting = 0.998;  // per scan
  double scale_calibration_regularization_m2 = 0.5;  // m^2 of travel worth of prior toward scale 1
  double scale_calibration_max = 0.1;           // the learnt scale stays within 1 +- this
  double scale_calibration_min_info = 50.0;     // normal-matrix information (points) along the
                                                // step below which a scan does not teach the scale

  // Quality.
  double quality_sigma_m = 0.03;     // residual RMS at which quality halves
  double fallback_quality_decay = 0.7;  // each consecutive prediction-only scan multiplies by this

  // Map update.
  double min_new_feature_length_m = 0.25;
  int min_new_feature_points = 6;
  double known_point_m = 0.08;       // an unmatched feature mostly this close to the map is not new
  double map_inlier_m = 0.06;        // points within this of a map line refine it
  double reshape_rms_m = 0.02;       // a map line observed as a curve whose points lie this far
                                     // (RMS, and 3x the curve's own fit) from it ...
  double reshape_extra_length_m = 0.3;  // ... and no longer than the curve plus this is replaced
                                        // by the curve (a column first seen from afar as a line)
  double reshape_max_length_m = 4.0;    // ... when the map line is no longer than this
  double curve_gain_min = 0.05;      // weighted averaging of curves: each vertex moves by 1/(its obs+1), at least this
  double merge_angle_rad = 0.035;    // lines this parallel ...
  double merge_offset_m = 0.05;      // ... and this close ...
  double merge_gap_m = 0.15;         // ... with a gap at most this are one line
  double see_through_m = 0.25;       // a beam this much longer than a feature saw through it
  int prune_contradictions = 2;      // seen-once features seen through this often are pruned
  int recent_capacity = 512;         // seen-once features watched for contradictions
  std::uint64_t recent_scans = 50;   // ... for this many scans
  bool update_map = true;            // false: localize only (a fixed map)
};

enum class LocStatus : std::uint8_t {
  kInitialized,     // first scan after reset(): the pose is the given one, the map starts here
  kLocalized,       // corrected against the map
  kPredictionOnly,  // too few matches (or a refused correction): odometry prediction kept
};
const char* loc_status_name(LocStatus s);

struct LocalizationResult {
  Pose2 T_map_base{};
  Eigen::Matrix3d covariance = Eigen::Matrix3d::Identity();  // x, y, th
  double quality = 0.0;      // [0, 1]
  int observed = 0;          // features extracted
  int matched = 0;           // observed features associated to the map
  int matched_points = 0;    // points in the final pose correction
  double residual_rms_m = 0.0;
  int degenerate_dims = 0;   // directions left to the prediction
  int consecutive_fallbacks = 0;
  LocStatus status = LocStatus::kInitialized;
  bool map_full = false;     // a new feature was refused this scan
  int added = 0, extended = 0, merged = 0, pruned = 0;
  int reshaped = 0;          // map lines replaced by the curve they were observed as
};

/// Per-scan summary kept for a later global matcher / pose graph (off the hot path: a ring the
/// caller may read after process()).
struct ScanRecord {
  std::int64_t stamp_ns = 0;
  std::uint64_t scan = 0;
  Pose2 T_map_base{};
  Pose2 T_odom_base{};
  Eigen::Matrix3d covariance = Eigen::Matrix3d::Identity();
  float quality = 0.0f;
  LocStatus status = LocStatus::kInitialized;
};

class Localizer {
 public:
  Localizer(const FeatureParams& feature_params, const LocalizerParams& params, const MapParams& map_params);
  ~Localizer();
  Localizer(const Localizer&) = delete;
  Localizer& operator=(const Localizer&) = delete;

  /// Clears the map; the next scan is taken at this pose, exactly (the paper).
  void reset(const Pose2& T_map_base_initial);

  /// [rt] One scan with the odometry pose at the scan's time.
  LocalizationResult process(const LaserScan& scan, const Pose2& T_odom_base);
  /// [rt] As above for a scan swept while the robot moved: T_odom_base at its first beam (the
  /// scan's time) and T_odom_base_last at its last; each beam is placed from the pose interpolated
  /// at its time (motion-skew correction), all in the frame of the first beam.
  LocalizationResult process(const LaserScan& scan, const Pose2& T_odom_base, const Pose2& T_odom_base_last);
  /// [rt] Mapping from given poses (logs with corrected poses and no odometry): no correction.
  LocalizationResult process_known_pose(const LaserScan& scan, const Pose2& T_map_base);
  /// [rt] As process(), on features already extracted from `scan` (tests, shared extraction).
  LocalizationResult process_features(const FeatureSet& features, const Pose2& T_odom_base);

  const FeatureMap& map() const { return map_; }
  FeatureMap& mutable_map() { return map_; }
  const LocalizerParams& params() const { return params_; }
  const FeatureSet& last_features() const { return *features_; }
  const LocalizationResult& last_result() const { return last_; }
  Pose2 pose() const { return T_map_base_; }
  std::uint64_t scans() const { return scan_count_; }
  /// The learnt odometry correction: rotation scale and heading drift (rad per metre).
  double odometry_rotation_scale() const { return rot_scale_; }
  double odometry_rotation_per_m() const { return rot_per_m_; }
  /// The learnt odometry distance scale (calibrate_odometry_scale; 1 otherwise).
  double odometry_translation_scale() const { return trans_scale_; }
  /// The map slot an observed feature (index into last_features() or the FeatureSet given) was
  /// associated with in the last scan (its primary association), or -1.
  int associated_slot(int feature_index) const;
  /// The map slots the last scan's points were matched to (every association that holds points)
  /// with those points; returns how many were written (at most the spans' size).
  int matched_slots(std::span<int> slots, std::span<int> points) const;
  /// [rt] The last scan's features matched only against the map features first seen in scans
  /// [first_lo, first_hi] (a submap: a pose graph's edge), from `seed`, with no odometry prior.
  /// Returns the matched points, or 0 when the match is not acceptable (too few points, wholly
  /// degenerate, a correction beyond the bounds); T_out is the pose, information_out the scan's
  /// information on it (map frame x, y, th; zero in the directions it leaves unconstrained).
  /// Replaces the last scan's associations (associated_slot); the FeatureSet of the last
  /// process_features() call must still exist.
  int match_submap(std::uint64_t first_lo, std::uint64_t first_hi, const Pose2& seed, Pose2& T_out,
                   Eigen::Matrix3d& information_out, int& degenerate);
  /// Moves the current estimate (a pose graph's correction); the covariance is kept.
  void set_pose(const Pose2& T_map_base) { T_map_base_ = T_map_base; }
  /// Relocalized (a global matcher's confirmed pose at the last scan): the estimate moves there
  /// with this covariance, and the fallback count and quality start afresh. The map is kept.
  void reset_pose(const Pose2& T_map_base, const Eigen::Matrix3d& covariance);
  /// Removes the map features first seen at or after scan `first_scan` (mapped from a pose found
  /// wrong later: a kidnap detected a few scans late); returns how many.
  int drop_features_since(std::uint64_t first_scan);
  /// Map update on or off while running (off: the daemon is lost; the map and the odometry
  /// calibration hold until it is found again). LocalizerParams::update_map is the fixed-map mode.
  void set_update_map(bool on) {
    params_.update_map = on;
    held_ = !on;
  }
  /// The last scans' records, oldest first (capacity 1024).
  int record_count() const;
  const ScanRecord& record(int i) const;

 private:
  struct Association;
  struct Observation;
  struct Workspace;

  // The steps live in one file each (localizer_internal.hpp lists them).
  /// process() with the laser's motion over the sweep (identity: none).
  LocalizationResult process_swept(const LaserScan& scan, const Pose2& T_odom_base, const Pose2& sweep);
  LocalizationResult run(const FeatureSet& fs, const Pose2& T_odom_base, const Pose2* known_pose);
  /// The first scan's pose (or a known pose) taken as it is, with the observations placed there.
  void adopt_pose(const FeatureSet& fs, const Pose2& T_odom_base, const Pose2* known_pose, LocalizationResult& r);
  /// Prediction, association and pose solve; the solved pose or the prediction taken.
  void localize(const FeatureSet& fs, const Pose2& T_odom_base, LocalizationResult& r);
  void predict(const Pose2& T_odom_base, Pose2& T_pred, Eigen::Matrix3d& P_pred) const;
  /// Motion-noise covariance of an odometry increment (x, y, th).
  Eigen::Matrix3d motion_noise(const Pose2& d) const;
  /// The pose solve's prior information (scaled variables x, y, L th) for covariance P; zero
  /// without use_prior.
  Eigen::Matrix3d prior_information(const Eigen::Matrix3d& P) const;
  void predict_scan_to_scan(const FeatureSet& fs, const Pose2& T_odom_base, Pose2& T_pred, Eigen::Matrix3d& P_pred);
  void remember_scan(const FeatureSet& fs);
  Pose2 odometry_increment(const Pose2& T_odom_base) const;
  /// The odd sweep's pose in the even sweep's frame (laser) for an interlaced scan, from the
  /// odometry's rate since the last scan; identity when not interlaced or no rate is known.
  Pose2 interlace_motion(const LaserScan& scan, const Pose2& T_odom_base) const;
  void prepare_observations(const FeatureSet& fs, const Pose2& T_map_base, bool reset_assoc);
  void associate();
  bool concordance(Observation& o, int slot, Association& a);
  static int primary_association(const Observation& o);  // index into o.assoc (assoc_count > 0)
  int solve_pose(const Pose2& T_pred, Pose2& T_est, Eigen::Matrix3d& H_out, double& rms, int& degenerate);
  /// Observations placed at seed, associated against *am_, pose solved from seed.
  int match_from(const FeatureSet& fs, const Pose2& seed, Pose2& T_est, Eigen::Matrix3d& H, double& rms, int& degenerate);
  /// Further association rounds (up to association_rounds in all) while the solve from `seed`
  /// moved the pose to T_est by more than reassociate_m / reassociate_rad; returns the matched
  /// points of the last solve.
  int reassociate(const FeatureSet& fs, Pose2 seed, int matched, Pose2& T_est, Eigen::Matrix3d& H, double& rms,
                  int& degenerate);
  /// A large heading correction solved again with the prediction's heading locked; the
  /// hypothesis with the smaller correction wins unless it loses support. Returns the matched points.
  int recheck_heading(const FeatureSet& fs, const Pose2& T_pred, int matched_points, Pose2& T_est,
                      Eigen::Matrix3d& H, double& rms, int& degenerate);
  /// A solved pose is taken: enough points, not wholly degenerate, correction within bounds.
  bool acceptable(int matched, int degenerate, const Pose2& seed, const Pose2& T_est) const;
  /// The accepted pose's covariance (x, y, th) from the last solve's information.
  Eigen::Matrix3d posterior_covariance(const Eigen::Matrix3d& P_pred) const;
  /// Observed features with points in the last solve.
  int matched_observations() const;
  double scan_quality(const FeatureSet& fs, int matched_points, double rms, int degenerate) const;
  double fallback_quality() const;
  /// The odometry's systematic errors learnt from an accepted, well-constrained scan.
  void learn_odometry(const Pose2& T_odom_base, const Pose2& T_est, const Eigen::Matrix3d& H, int degenerate);
  void update_map(const FeatureSet& fs, const Pose2& T_map_base, LocalizationResult& r);
  void check_contradictions(const FeatureSet& fs, const Pose2& T_map_base, LocalizationResult& r);
  void merge_around(int slot, LocalizationResult& r);
  void add_unmapped_ends(const Observation& o, LocalizationResult& r);
  /// [rt] A new map curve from points (map frame), or -1; a refusal of a full map sets r.map_full.
  int add_map_curve(std::span<const Vec2> points, LocalizationResult& r);
  /// [rt] The located wall ends of observation f (laser frame) into the end marks of map slot.
  void observe_ends(const Feature& f, int slot, const Pose2& T_map_laser);
  /// [rt] Notes a slot updated or added this scan (merged around after the update).
  void mark_touched(int slot);
  /// A map line observed as curve f (points map_points, map frame) that it does not fit.
  bool line_is_wrong_shape(const MapFeature& mf, const Feature& f, std::span<const Vec2> map_points) const;
  void remember_recent(int slot);
  void push_record(const LocalizationResult& r, std::int64_t stamp_ns, const Pose2& T_odom_base);
  void update_scale_calibration(const Pose2& d_odo, const Pose2& d_est, const Eigen::Matrix3d& H);

  LocalizerParams params_;
  bool held_ = false;  // set_update_map(false): lost, so the odometry is not learnt from the pose either
  bool lock_rotation_ = false;  // solve_pose(): translation only
  // associate(): only map features first seen in these scans (match_submap).
  std::uint64_t assoc_first_lo_ = 0, assoc_first_hi_ = ~std::uint64_t{0};
  int last_support_ = 0;        // solve_pose(): points within support_m at the last iteration
  FeatureExtractor extractor_;
  FeatureMap map_;
  FeatureMap prev_map_;       // the last scan's features in its base frame (scan_to_scan)
  FeatureMap* am_ = &map_;    // the map association and the pose solve work against
  bool prev_valid_ = false;
  std::unique_ptr<FeatureSet> features_;
  std::unique_ptr<Workspace> ws_;
  const FeatureSet* current_fs_ = nullptr;

  Pose2 T_map_base_{};
  Pose2 T_odom_last_{};
  Pose2 T_odom_prev_{};
  std::int64_t stamp_last_ns_ = 0;  // the last scan's time (interlace_motion)
  double rot_scale_ = 1.0, rot_per_m_ = 0.0;
  double cal_aa_ = 0.0, cal_am_ = 0.0, cal_mm_ = 0.0, cal_ay_ = 0.0, cal_my_ = 0.0;
  double trans_scale_ = 1.0, scal_uu_ = 0.0, scal_uv_ = 0.0;
  Pose2 prior_T_{};
  Eigen::Matrix3d prior_info_s_ = Eigen::Matrix3d::Zero();  // scaled variables (x, y, L th)
  Eigen::Matrix3d info_s_ = Eigen::Matrix3d::Identity();
  Eigen::Matrix3d Pc_ = Eigen::Matrix3d::Identity();  // projector on the constrained directions
  Eigen::Matrix3d P_ = Eigen::Matrix3d::Zero();
  bool initialized_ = false;
  int consecutive_fallbacks_ = 0;
  double quality_ = 1.0;
  std::uint64_t scan_count_ = 0;
  LocalizationResult last_{};
};

}  // namespace splam::core
