#include "core/localization/localizer.hpp"

#include <Eigen/Eigenvalues>
#include <algorithm>
#include <cmath>
#include <limits>
#include <numbers>

namespace splam::core {

namespace {
constexpr int kObsSamples = 64;       // samples of an observed line (map frame)
constexpr int kCurveSamples = 32;     // samples of an observed curve
constexpr int kRecordCapacity = 1024;
constexpr int kMaxAssoc = 4;
constexpr double kClosedGapM = 0.25;  // a map curve whose ends are this close is closed

inline Vec2 perp(const Vec2& v) { return {-v.y(), v.x()}; }

// Copies the points within tol of the line through a and b into out; returns how many.
int points_near_line(std::span<const Vec2> points, const Vec2& a, const Vec2& b, double tol, std::span<Vec2> out) {
  if ((b - a).norm() < 1e-6) return 0;
  const Vec2 nrm = perp((b - a).normalized());
  int m = 0;
  for (const Vec2& p : points)
    if (std::abs(nrm.dot(p - a)) < tol && static_cast<std::size_t>(m) < out.size()) out[static_cast<std::size_t>(m++)] = p;
  return m;
}

// RMS distance of points to the line through a and b.
double rms_to_line(std::span<const Vec2> points, const Vec2& a, const Vec2& b) {
  if ((b - a).norm() < 1e-6 || points.empty()) return 0.0;
  const Vec2 nrm = perp((b - a).normalized());
  double sq = 0.0;
  for (const Vec2& p : points) sq += nrm.dot(p - a) * nrm.dot(p - a);
  return std::sqrt(sq / static_cast<double>(points.size()));
}

// A new map line keeps the points near its fit (outliers the fit dropped stay out of the map).
double new_line_tolerance(const Feature& f) { return std::max(3.0 * f.residual_rms_m, 0.03); }

// d(T * d)/dT for a pose T with heading th composed with the increment d (x, y, th).
Eigen::Matrix3d compose_jacobian(double th_rad, const Pose2& d) {
  const double c = std::cos(th_rad), s = std::sin(th_rad);
  Eigen::Matrix3d J = Eigen::Matrix3d::Identity();
  J(0, 2) = -s * d.x_m - c * d.y_m;
  J(1, 2) = c * d.x_m - s * d.y_m;
  return J;
}
}  // namespace

const char* loc_status_name(LocStatus s) {
  switch (s) {
    case LocStatus::kInitialized: return "initialized";
    case LocStatus::kLocalized: return "localized";
    case LocStatus::kPredictionOnly: return "prediction_only";
  }
  return "?";
}

struct Localizer::Association {
  int slot = -1;
  double score_m = 0.0;  // mean distance of the overlapping observed samples to the map curve
  double overlap_m = 0.0;
  int points = 0;        // points matched to it in the last solve
};

struct Localizer::Observation {
  int feature = 0;
  bool usable = false;
  int sample_count = 0;
  std::array<Vec2, kObsSamples> samples_laser;
  std::array<Vec2, kObsSamples> samples;  // map frame at the current pose
  std::array<Vec2, kMaxControlPoints> ctrl;  // map frame
  int ctrl_count = 0;
  Vec2 lo{0.0, 0.0}, hi{0.0, 0.0};  // bounding box of the samples
  int assoc_count = 0;
  std::array<Association, kMaxAssoc> assoc;
};

struct Localizer::Workspace {
  std::vector<Observation> obs;  // kMaxFeatures
  int obs_count = 0;
  std::vector<int> candidates;
  struct SolverPoint {
    Vec2 p_base;
    double w_range = 1.0;  // sampling-density weight (range_weight_ref_m)
    int obs;
    std::array<int, kMaxAssoc> seg;
    int assoc = -1;  // which association it matched last
  };
  std::vector<SolverPoint> points;
  int point_count = 0;
  struct SolverEnd {  // a located wall end of an associated observation
    Vec2 p_base;
    Vec2 out_base;  // unit, along the wall away from it
    double var_m2;  // its variance along the wall
    int obs;
  };
  std::vector<SolverEnd> ends;  // 2 * kMaxFeatures
  int end_count = 0;
  std::vector<Vec2> map_points;  // scratch: points of one feature in the map frame
  std::vector<Vec2> inliers;
  std::vector<float> beam_range;  // per beam, -1 unknown
  struct Recent {
    int slot;
    std::uint32_t id;
  };
  std::vector<Recent> recent;
  int recent_count = 0;
  std::vector<int> touched;  // slots updated or added this scan
  int touched_count = 0;
  std::vector<ScanRecord> records;
  int record_head = 0, record_count = 0;
  ScanGeometry geometry;
  const LaserScan* scan = nullptr;  // during process() only
  bool have_geometry = false;
  std::uint32_t beam_count = 0;
};

Localizer::Localizer(const FeatureParams& feature_params, const LocalizerParams& params, const MapParams& map_params)
    : params_(params),
      extractor_(feature_params),
      map_(map_params),
      prev_map_([&] {
        MapParams mp;
        mp.capacity = std::max(params.scan_to_scan_capacity, 16);
        mp.curve_capacity = mp.capacity / 2;
        return mp;
      }()),
      features_(std::make_unique<FeatureSet>()),
      ws_(std::make_unique<Workspace>()) {
  params_.max_associations = std::clamp(params_.max_associations, 1, kMaxAssoc);
  params_.max_candidates = std::max(params_.max_candidates, 1);
  params_.max_points = std::max(params_.max_points, 10);
  params_.recent_capacity = std::max(params_.recent_capacity, 1);
  ws_->obs.resize(kMaxFeatures);
  ws_->candidates.resize(static_cast<std::size_t>(params_.max_candidates) * 4);
  ws_->points.resize(static_cast<std::size_t>(params_.max_points));
  ws_->ends.resize(2 * static_cast<std::size_t>(kMaxFeatures));
  ws_->map_points.resize(kMaxBeams);
  ws_->inliers.resize(kMaxBeams);
  ws_->beam_range.resize(kMaxBeams);
  ws_->recent.resize(static_cast<std::size_t>(params_.recent_capacity));
  ws_->touched.resize(kMaxFeatures * 2);
  ws_->records.resize(kRecordCapacity);
  reset({});
}

Localizer::~Localizer() = default;

void Localizer::reset(const Pose2& T_map_base_initial) {
  map_.clear();
  prev_map_.clear();
  prev_valid_ = false;
  am_ = &map_;
  T_map_base_ = T_map_base_initial;
  P_.setZero();
  rot_scale_ = 1.0;
  rot_per_m_ = 0.0;
  cal_aa_ = cal_am_ = cal_mm_ = cal_ay_ = cal_my_ = 0.0;
  trans_scale_ = 1.0;
  scal_uu_ = scal_uv_ = 0.0;
  initialized_ = false;
  consecutive_fallbacks_ = 0;
  quality_ = 1.0;
  scan_count_ = 0;
  ws_->recent_count = 0;
  ws_->record_head = ws_->record_count = 0;
  last_ = {};
}

// The primary association: most points matched, else the best score.
int Localizer::primary_association(const Observation& o) {
  int best = 0;
  for (int ai = 1; ai < o.assoc_count; ++ai) {
    const Association& a = o.assoc[static_cast<std::size_t>(ai)];
    const Association& b = o.assoc[static_cast<std::size_t>(best)];
    if (a.points > b.points || (a.points == b.points && a.score_m < b.score_m)) best = ai;
  }
  return best;
}

int Localizer::associated_slot(int feature_index) const {
  const Workspace& w = *ws_;
  for (int oi = 0; oi < w.obs_count; ++oi) {
    const Observation& o = w.obs[static_cast<std::size_t>(oi)];
    if (o.feature != feature_index || o.assoc_count == 0) continue;
    return o.assoc[static_cast<std::size_t>(primary_association(o))].slot;
  }
  return -1;
}

int Localizer::matched_slots(std::span<int> slots, std::span<int> points) const {
  const Workspace& w = *ws_;
  const std::size_t cap = std::min(slots.size(), points.size());
  std::size_t n = 0;
  for (int oi = 0; oi < w.obs_count; ++oi) {
    const Observation& o = w.obs[static_cast<std::size_t>(oi)];
    for (int ai = 0; ai < o.assoc_count && n < cap; ++ai) {
      const Association& a = o.assoc[static_cast<std::size_t>(ai)];
      if (a.points <= 0) continue;
      slots[n] = a.slot;
      points[n] = a.points;
      ++n;
    }
  }
  return static_cast<int>(n);
}

int Localizer::record_count() const { return ws_->record_count; }
const ScanRecord& Localizer::record(int i) const {
  const int idx = (ws_->record_head + i) % kRecordCapacity;
  return ws_->records[static_cast<std::size_t>(idx)];
}

void Localizer::push_record(const LocalizationResult& r, std::int64_t stamp_ns, const Pose2& T_odom_base) {
  Workspace& w = *ws_;
  int idx;
  if (w.record_count < kRecordCapacity) {
    idx = (w.record_head + w.record_count++) % kRecordCapacity;
  } else {
    idx = w.record_head;
    w.record_head = (w.record_head + 1) % kRecordCapacity;
  }
  ScanRecord& rec = w.records[static_cast<std::size_t>(idx)];
  rec.stamp_ns = stamp_ns;
  rec.scan = scan_count_;
  rec.T_map_base = r.T_map_base;
  rec.T_odom_base = T_odom_base;
  rec.covariance = r.covariance;
  rec.quality = static_cast<float>(r.quality);
  rec.status = r.status;
}

LocalizationResult Localizer::process(const LaserScan& scan, const Pose2& T_odom_base) {
  return process_swept(scan, T_odom_base, Pose2{});
}

LocalizationResult Localizer::process(const LaserScan& scan, const Pose2& T_odom_base, const Pose2& T_odom_base_last) {
  // The laser's motion over the sweep, in its frame at the first beam.
  return process_swept(scan, T_odom_base,
                       params_.T_base_laser.inverse() * between(T_odom_base, T_odom_base_last) * params_.T_base_laser);
}

LocalizationResult Localizer::process_swept(const LaserScan& scan, const Pose2& T_odom_base, const Pose2& sweep) {
  ws_->geometry = scan.geometry;
  ws_->beam_count = scan.beam_count;
  ws_->have_geometry = true;
  ws_->scan = &scan;
  extractor_.extract(scan, sweep, interlace_motion(scan, T_odom_base), *features_);
  const LocalizationResult r = run(*features_, T_odom_base, nullptr);
  ws_->scan = nullptr;
  return r;
}

LocalizationResult Localizer::process_known_pose(const LaserScan& scan, const Pose2& T_map_base) {
  ws_->geometry = scan.geometry;
  ws_->beam_count = scan.beam_count;
  ws_->have_geometry = true;
  ws_->scan = &scan;
  extractor_.extract(scan, *features_);
  const LocalizationResult r = run(*features_, T_map_base, &T_map_base);
  ws_->scan = nullptr;
  return r;
}

LocalizationResult Localizer::process_features(const FeatureSet& features, const Pose2& T_odom_base) {
  ws_->have_geometry = false;
  return run(features, T_odom_base, nullptr);
}

Pose2 Localizer::interlace_motion(const LaserScan& scan, const Pose2& T_odom_base) const {
  const double tau_s = scan.geometry.interlace_delay_s;
  if (tau_s <= 0.0 || !initialized_ || scan_count_ == 0) return {};
  const double dt_s = 1e-9 * static_cast<double>(scan.stamp_ns - stamp_last_ns_);
  if (!(dt_s > 0.0) || dt_s > 1.0) return {};  // no rate to go by
  // The odometry's rate over the last scan interval (its turn errors, a few deg/s, move the
  // sweeps by hundredths of a degree), over tau, in the laser frame.
  const Pose2 d = odometry_increment(T_odom_base);
  const double f = tau_s / dt_s;
  const Pose2 d_tau{d.x_m * f, d.y_m * f, d.th_rad * f};
  return params_.T_base_laser.inverse() * d_tau * params_.T_base_laser;
}

Pose2 Localizer::odometry_increment(const Pose2& T_odom_base) const {
  Pose2 d = between(T_odom_last_, T_odom_base);
  // Distance scale learnt while localized (1 unless calibrate_odometry_scale).
  d.x_m *= trans_scale_;
  d.y_m *= trans_scale_;
  // Systematic odometry error learnt while localized (rotation scale, heading drift per metre).
  d.th_rad = d.th_rad * rot_scale_ + rot_per_m_ * std::hypot(d.x_m, d.y_m);
  return d;
}

int Localizer::match_from(const FeatureSet& fs, const Pose2& seed, Pose2& T_est, Eigen::Matrix3d& H, double& rms,
                          int& degenerate) {
  prepare_observations(fs, seed, true);
  associate();
  return solve_pose(seed, T_est, H, rms, degenerate);
}

int Localizer::match_submap(std::uint64_t first_lo, std::uint64_t first_hi, const Pose2& seed, Pose2& T_out,
                            Eigen::Matrix3d& information_out, int& degenerate) {
  information_out.setZero();
  T_out = seed;
  degenerate = 3;
  if (current_fs_ == nullptr || !initialized_) return 0;
  // The main solve's state is kept: this is a side computation.
  const Pose2 prior_T = prior_T_;
  const Eigen::Matrix3d prior_info = prior_info_s_, info_s = info_s_, Pc = Pc_;
  const int support = last_support_;
  prior_T_ = seed;
  prior_info_s_.setZero();
  assoc_first_lo_ = first_lo;
  assoc_first_hi_ = first_hi;
  Eigen::Matrix3d H;
  double rms = 0.0;
  int matched = match_from(*current_fs_, seed, T_out, H, rms, degenerate);
  matched = reassociate(*current_fs_, seed, matched, T_out, H, rms, degenerate);
  const double L = params_.rotation_scale_m;
  const Eigen::Matrix3d D = Eigen::Vector3d(1.0, 1.0, L).asDiagonal();
  information_out = D * info_s_ * D;
  assoc_first_lo_ = 0;
  assoc_first_hi_ = ~std::uint64_t{0};
  prior_T_ = prior_T;
  prior_info_s_ = prior_info;
  info_s_ = info_s;
  Pc_ = Pc;
  last_support_ = support;
  if (!acceptable(matched, degenerate, seed, T_out)) {
    information_out.setZero();
    T_out = seed;
    return 0;
  }
  return matched;
}

int Localizer::reassociate(const FeatureSet& fs, Pose2 seed, int matched, Pose2& T_est, Eigen::Matrix3d& H,
                           double& rms, int& degenerate) {
  // A large correction means the association was made far from the truth: associate again at
  // the corrected pose and solve once more from there.
  for (int round = 1; round < params_.association_rounds && matched >= params_.min_matches; ++round) {
    const Pose2 c_last = between(seed, T_est);
    if (std::hypot(c_last.x_m, c_last.y_m) < params_.reassociate_m && std::abs(c_last.th_rad) < params_.reassociate_rad) break;
    seed = T_est;
    matched = match_from(fs, seed, T_est, H, rms, degenerate);
  }
  return matched;
}

bool Localizer::acceptable(int matched, int degenerate, const Pose2& seed, const Pose2& T_est) const {
  const Pose2 corr = between(seed, T_est);
  return matched >= params_.min_matches && degenerate < 3 && std::hypot(corr.x_m, corr.y_m) <= params_.max_correction_m &&
         std::abs(corr.th_rad) <= params_.max_correction_rad;
}

Eigen::Matrix3d Localizer::motion_noise(const Pose2& d) const {
  const double dist = std::hypot(d.x_m, d.y_m);
  const double st = params_.noise_trans_floor_m + params_.noise_trans_per_m * dist;
  const double sr = params_.noise_rot_floor_rad + params_.noise_rot_per_m * dist +
                    params_.noise_rot_per_rad * std::abs(d.th_rad);
  return Eigen::Vector3d(st * st, st * st, sr * sr).asDiagonal();
}

Eigen::Matrix3d Localizer::prior_information(const Eigen::Matrix3d& P) const {
  if (!params_.use_prior) return Eigen::Matrix3d::Zero();
  const Eigen::Matrix3d Sinv = Eigen::Vector3d(1.0, 1.0, params_.rotation_scale_m).asDiagonal();
  return (Sinv * P * Sinv).inverse();
}

void Localizer::predict(const Pose2& T_odom_base, Pose2& T_pred, Eigen::Matrix3d& P_pred) const {
  const Pose2 d = odometry_increment(T_odom_base);
  T_pred = T_map_base_ * d;
  const Eigen::Matrix3d J = compose_jacobian(T_map_base_.th_rad, d);
  P_pred = J * P_ * J.transpose() + motion_noise(d);
}

void Localizer::predict_scan_to_scan(const FeatureSet& fs, const Pose2& T_odom_base, Pose2& T_pred,
                                     Eigen::Matrix3d& P_pred) {
  const Pose2 d_odo = odometry_increment(T_odom_base);
  // The odometry increment's own noise (no accumulated pose uncertainty: both scans' frames are
  // exact here) as the prior of the increment.
  prior_T_ = d_odo;
  prior_info_s_ = prior_information(motion_noise(d_odo));
  am_ = &prev_map_;
  Pose2 d_est = d_odo;
  Eigen::Matrix3d H;
  double rms = 0.0;
  int degenerate = 3;
  const int matched = match_from(fs, d_odo, d_est, H, rms, degenerate);
  am_ = &map_;
  if (!acceptable(matched, degenerate, d_odo, d_est)) return;  // the odometry prediction stands
  // The increment's covariance from the normal equations (scan and odometry prior), turned into
  // the map frame, replaces the odometry's motion noise.
  const Eigen::Matrix3d S = Eigen::Vector3d(1.0, 1.0, 1.0 / params_.rotation_scale_m).asDiagonal();
  const Eigen::Matrix3d C_inc = S * info_s_.inverse() * S * params_.scan_to_scan_cov_scale;
  const double c = std::cos(T_map_base_.th_rad), s = std::sin(T_map_base_.th_rad);
  Eigen::Matrix3d R = Eigen::Matrix3d::Identity();
  R(0, 0) = c; R(0, 1) = -s; R(1, 0) = s; R(1, 1) = c;
  const Eigen::Matrix3d J = compose_jacobian(T_map_base_.th_rad, d_est);
  T_pred = T_map_base_ * d_est;
  P_pred = J * P_ * J.transpose() + R * C_inc * R.transpose();
}

void Localizer::remember_scan(const FeatureSet& fs) {
  Workspace& w = *ws_;
  prev_map_.clear();
  prev_valid_ = false;
  for (int i = 0; i < std::min(fs.count, kMaxFeatures); ++i) {
    const Feature& f = fs.items[static_cast<std::size_t>(i)];
    if (f.curve.empty() || (f.last_point - f.first_point + 1) < params_.min_observed_points) continue;
    if (f.kind == FeatureKind::kLine) {
      int np = 0;
      for (int k = f.first_point; k <= f.last_point; ++k)
        w.map_points[static_cast<std::size_t>(np++)] = params_.T_base_laser.transform(fs.points[static_cast<std::size_t>(k)]);
      const int m = points_near_line({w.map_points.data(), static_cast<std::size_t>(np)},
                                     params_.T_base_laser.transform(f.curve.front()),
                                     params_.T_base_laser.transform(f.curve.back()), new_line_tolerance(f),
                                     {w.inliers.data(), w.inliers.size()});
      if (m >= 2) prev_map_.add_line({w.inliers.data(), static_cast<std::size_t>(m)}, scan_count_);
    } else {
      const double len = f.length_m > 0.0 ? f.length_m : f.curve.length();
      const double step = std::max(0.05, len / (kObsSamples - 1));
      const int n = f.curve.sample_equal_arclength(step, {w.inliers.data(), static_cast<std::size_t>(kObsSamples)});
      for (int k = 0; k < n; ++k)
        w.map_points[static_cast<std::size_t>(k)] = params_.T_base_laser.transform(w.inliers[static_cast<std::size_t>(k)]);
      if (n >= 2) prev_map_.add_curve({w.map_points.data(), static_cast<std::size_t>(n)}, scan_count_);
    }
  }
  prev_valid_ = prev_map_.size() > 0;
}

void Localizer::prepare_observations(const FeatureSet& fs, const Pose2& T_map_base, bool reset_assoc) {
  Workspace& w = *ws_;
  const Pose2 T_map_laser = T_map_base * params_.T_base_laser;
  if (reset_assoc) w.obs_count = std::min(fs.count, kMaxFeatures);
  for (int i = 0; i < w.obs_count; ++i) {
    const Feature& f = fs.items[static_cast<std::size_t>(i)];
    Observation& o = w.obs[static_cast<std::size_t>(i)];
    o.feature = i;
    if (reset_assoc) o.assoc_count = 0;
    if (reset_assoc) {
      // Samples of the observed curve in the sensor frame, about every 10 cm (lines: exact and
      // cheap; curves: equal arc length).
      const double len = f.length_m > 0.0 ? f.length_m : f.curve.length();
      if (f.curve.empty()) {
        o.sample_count = 0;
      } else if (f.curve.degree() == 1 && f.curve.control_count() == 2) {
        const int n = std::clamp(static_cast<int>(std::ceil(len / 0.1)) + 1, 2, kObsSamples);
        const Vec2 a = f.curve.front(), b = f.curve.back();
        for (int k = 0; k < n; ++k)
          o.samples_laser[static_cast<std::size_t>(k)] = a + (b - a) * (static_cast<double>(k) / (n - 1));
        o.sample_count = n;
      } else {
        const double step = std::max(0.08, len / (kCurveSamples - 1));
        o.sample_count = f.curve.sample_equal_arclength(step, {o.samples_laser.data(), static_cast<std::size_t>(kCurveSamples)});
      }
      o.usable = o.sample_count >= 2 && (f.last_point - f.first_point + 1) >= params_.min_observed_points;
    }
    for (int k = 0; k < o.sample_count; ++k)
      o.samples[static_cast<std::size_t>(k)] = T_map_laser.transform(o.samples_laser[static_cast<std::size_t>(k)]);
    o.lo = o.hi = o.samples[0];
    for (int k = 1; k < o.sample_count; ++k) {
      o.lo = o.lo.cwiseMin(o.samples[static_cast<std::size_t>(k)]);
      o.hi = o.hi.cwiseMax(o.samples[static_cast<std::size_t>(k)]);
    }
    const auto cps = f.curve.control_points();
    o.ctrl_count = static_cast<int>(cps.size());
    for (int k = 0; k < o.ctrl_count; ++k)
      o.ctrl[static_cast<std::size_t>(k)] = T_map_laser.transform(cps[static_cast<std::size_t>(k)]);
  }
}

// Fig. 5 and 6 of the paper on the polylines of both curves.
bool Localizer::concordance(Observation& o, int slot, Association& a) {
  const std::span<const Vec2> obs{o.samples.data(), static_cast<std::size_t>(o.sample_count)};
  const std::span<const Vec2> mp = am_->polyline(slot);
  const double len_o = polyline_length(obs);
  const double len_m = polyline_length(mp);
  if (len_o <= 0.0 || len_m <= 0.0) return false;
  constexpr double kEndTol = 0.01;
  // A closed map curve (a column seen all round) has no ends: arc lengths wrap at its seam, and
  // the overlap runs the shorter way round.
  const double gap = (mp.front() - mp.back()).norm();
  const bool closed = len_m > 1.0 && gap < kClosedGapM;
  const double len_c = len_m + gap;  // the closed curve's length, seam included
  auto is_map_end = [&](const FeatureClosest& c) {
    return !closed && (c.at_end != 0 || c.s_m <= kEndTol || c.s_m >= len_m - kEndTol);
  };
  auto map_point = [&](double s_m) {
    if (!closed) return point_at_length(mp, s_m);
    s_m = std::fmod(s_m, len_c);
    if (s_m < 0.0) s_m += len_c;
    if (s_m <= len_m) return point_at_length(mp, s_m);
    const double u = (s_m - len_m) / std::max(gap, 1e-9);  // on the seam
    return Vec2(mp.back() + (mp.front() - mp.back()) * u);
  };
  // a: the observed start; b its closest point on the map curve.
  const FeatureClosest b = closest_on_polyline(mp, obs.front());
  double so0 = 0.0, sm0 = b.s_m;
  if (is_map_end(b)) so0 = closest_on_polyline(obs, b.point).s_m;  // c
  // d: the observed end; e its closest point on the map curve.
  const FeatureClosest e = closest_on_polyline(mp, obs.back());
  double so1 = len_o, sm1 = e.s_m;
  if (is_map_end(e)) so1 = closest_on_polyline(obs, e.point).s_m;  // f
  if (!closed && len_m < len_o && mp.size() > 2) {
    // The map curve wholly inside a longer observation (a room's wall seen all round, mapped in
    // pieces): b and e may both fall on one end of the map curve (the observation's ends are
    // near each other, at the door). Then the overlap runs between the map curve's ends, c and f.
    // (Curves only: a short map line inside a long observed one is as often a cabinet before
    // the wall.)
    const FeatureClosest c0 = closest_on_polyline(obs, mp.front());
    const FeatureClosest c1 = closest_on_polyline(obs, mp.back());
    if (c0.at_end == 0 && c1.at_end == 0 && c0.distance_m < params_.d_min_m && c1.distance_m < params_.d_min_m &&
        std::abs(c1.s_m - c0.s_m) > so1 - so0) {
      so0 = std::min(c0.s_m, c1.s_m);
      so1 = std::max(c0.s_m, c1.s_m);
      sm0 = c0.s_m <= c1.s_m ? 0.0 : len_m;
      sm1 = len_m - sm0;
    }
  }
  if (so1 - so0 < params_.min_overlap_m) return false;
  bool forward = sm1 >= sm0;
  double lm = std::abs(sm1 - sm0);
  if (closed) {
    const double fw = std::fmod(sm1 - sm0 + len_c, len_c);  // going forward from b to e
    forward = fw <= 0.5 * len_c;
    lm = forward ? fw : len_c - fw;
  }
  double lo = so1 - so0;
  if (lm < params_.min_overlap_m) return false;
  // Equal arc lengths: trim the longer at both ends when they differ by more than l_max.
  if (std::abs(lo - lm) > params_.l_max_m) {
    if (lo > lm) {
      const double cut = 0.5 * (lo - lm);
      so0 += cut;
      so1 -= cut;
      lo = lm;
    } else {
      const double cut = 0.5 * (lm - lo);
      if (forward) { sm0 += cut; sm1 -= cut; } else { sm0 -= cut; sm1 += cut; }
      if (closed && forward && sm1 < sm0) sm1 += len_c;  // still the forward way round
      if (closed && !forward && sm1 > sm0) sm1 -= len_c;
      lm = lo;
    }
  }
  // Fig. 6: each end of the (trimmed) observed part close to the matching end of the map part.
  const Vec2 o0 = point_at_length(obs, so0), o1 = point_at_length(obs, so1);
  const Vec2 m0 = map_point(sm0), m1 = map_point(sm1);
  const double d0 = (o0 - m0).norm(), d1 = (o1 - m1).norm();
  if (d0 > params_.end_check_m || d1 > params_.end_check_m) return false;
  // Score: mean distance of the overlapping observed samples to the map curve.
  double sum = 0.0;
  int n = 0;
  double acc = 0.0;
  int hint = -1;
  for (int k = 0; k < o.sample_count; ++k) {
    if (k > 0) acc += (obs[static_cast<std::size_t>(k)] - obs[static_cast<std::size_t>(k - 1)]).norm();
    if (acc < so0 - 1e-9 || acc > so1 + 1e-9) continue;
    const FeatureClosest c = closest_on_polyline(mp, obs[static_cast<std::size_t>(k)], hint);
    hint = closed ? -1 : c.segment;  // a local search cannot step across a closed curve's seam
    sum += c.distance_m;
    ++n;
  }
  if (n == 0) return false;
  a.slot = slot;
  a.score_m = sum / n;
  a.overlap_m = std::min(lo, lm);
  a.points = 0;
  return a.score_m <= params_.d_min_m;
}

void Localizer::associate() {
  Workspace& w = *ws_;
  const double dmin = params_.d_min_m;
  const std::span<int> cand{w.candidates.data(), static_cast<std::size_t>(params_.max_candidates)};
  for (int oi = 0; oi < w.obs_count; ++oi) {
    Observation& o = w.obs[static_cast<std::size_t>(oi)];
    o.assoc_count = 0;
    if (!o.usable) continue;
    const int nc = am_->query_points({o.samples.data(), static_cast<std::size_t>(o.sample_count)}, dmin, cand);
    for (int ci = 0; ci < nc; ++ci) {
      const int slot = cand[static_cast<std::size_t>(ci)];
      const MapFeature& mf = am_->feature(slot);
      if (!mf.alive || mf.first_scan < assoc_first_lo_ || mf.first_scan > assoc_first_hi_) continue;
      if (mf.bb_min.x() > o.hi.x() + dmin || mf.bb_max.x() < o.lo.x() - dmin || mf.bb_min.y() > o.hi.y() + dmin ||
          mf.bb_max.y() < o.lo.y() - dmin)
        continue;
      // Crude: control points closer than d_min (the paper) ...
      bool crude = false;
      const auto mcp = mf.curve.control_points();
      for (int i = 0; i < o.ctrl_count && !crude; ++i)
        for (const Vec2& q : mcp)
          if ((o.ctrl[static_cast<std::size_t>(i)] - q).squaredNorm() < dmin * dmin) { crude = true; break; }
      // ... or, for a long map feature seen in part, observed points within d_min of its curve.
      if (!crude) {
        const std::span<const Vec2> mp = am_->polyline(slot);
        int near = 0;
        const int stride = std::max(1, o.sample_count / 8);
        for (int k = 0; k < o.sample_count && near < 3; k += stride)
          if (closest_on_polyline(mp, o.samples[static_cast<std::size_t>(k)]).distance_m < dmin) ++near;
        crude = near >= 2;
      }
      if (!crude) continue;
      Association a;
      if (!concordance(o, slot, a)) continue;
      // Keep the best max_associations by score.
      if (o.assoc_count < params_.max_associations) {
        o.assoc[static_cast<std::size_t>(o.assoc_count++)] = a;
      } else {
        int worst = 0;
        for (int k = 1; k < o.assoc_count; ++k)
          if (o.assoc[static_cast<std::size_t>(k)].score_m > o.assoc[static_cast<std::size_t>(worst)].score_m) worst = k;
        if (a.score_m < o.assoc[static_cast<std::size_t>(worst)].score_m) o.assoc[static_cast<std::size_t>(worst)] = a;
      }
    }
  }
}

int Localizer::solve_pose(const Pose2& T_pred, Pose2& T_est, Eigen::Matrix3d& H_out, double& rms, int& degenerate) {
  Workspace& w = *ws_;
  const FeatureSet& fs = *current_fs_;
  // Points of the associated observations, thinned evenly to the budget.
  int total = 0;
  for (int oi = 0; oi < w.obs_count; ++oi) {
    const Observation& o = w.obs[static_cast<std::size_t>(oi)];
    if (o.assoc_count == 0) continue;
    const Feature& f = fs.items[static_cast<std::size_t>(o.feature)];
    total += f.last_point - f.first_point + 1;
  }
  const double stride = std::max(1.0, static_cast<double>(total) / params_.max_points);
  w.point_count = 0;
  double next = 0.0;
  int idx = 0;
  for (int oi = 0; oi < w.obs_count; ++oi) {
    const Observation& o = w.obs[static_cast<std::size_t>(oi)];
    if (o.assoc_count == 0) continue;
    const Feature& f = fs.items[static_cast<std::size_t>(o.feature)];
    for (int k = f.first_point; k <= f.last_point; ++k, ++idx) {
      if (idx < next) continue;
      next += stride;
      if (w.point_count >= params_.max_points) break;
      Workspace::SolverPoint& sp = w.points[static_cast<std::size_t>(w.point_count++)];
      sp.p_base = params_.T_base_laser.transform(fs.points[static_cast<std::size_t>(k)]);
      // Beams sample a wall every r * dphi: a point far away stands for more wall (and constrains
      // the heading more) than one nearby; equal weight per beam lets near clutter dominate.
      sp.w_range = params_.range_weight_ref_m > 0.0
                       ? std::clamp(fs.points[static_cast<std::size_t>(k)].norm() / params_.range_weight_ref_m,
                                    params_.range_weight_min, params_.range_weight_max)
                       : 1.0;
      sp.obs = oi;
      sp.seg.fill(-1);
      sp.assoc = -1;
    }
  }

  // Located wall ends of the associated observations (end_weight > 0).
  w.end_count = 0;
  if (params_.end_weight > 0.0) {
    for (int oi = 0; oi < w.obs_count; ++oi) {
      const Observation& o = w.obs[static_cast<std::size_t>(oi)];
      if (o.assoc_count == 0) continue;
      const Feature& f = fs.items[static_cast<std::size_t>(o.feature)];
      for (int side = 0; side < 2; ++side) {
        if (!(f.end_sigma_m[side] > 0.0f)) continue;
        Vec2 q, t_out;
        feature_end(f, side, q, t_out);
        Workspace::SolverEnd& se = w.ends[static_cast<std::size_t>(w.end_count++)];
        se.p_base = params_.T_base_laser.transform(f.end_point[static_cast<std::size_t>(side)]);
        se.out_base = params_.T_base_laser.transform(t_out) - params_.T_base_laser.translation();
        se.var_m2 = static_cast<double>(f.end_sigma_m[side]) * f.end_sigma_m[side];
        se.obs = oi;
      }
    }
  }

  T_est = T_pred;
  double gate = params_.point_gate_m;
  const double L = params_.rotation_scale_m;
  Eigen::Matrix3d H = Eigen::Matrix3d::Zero();
  int matched = 0;
  rms = 0.0;
  degenerate = 0;
  for (int it = 0; it < params_.iterations; ++it) {
    H.setZero();
    Eigen::Matrix3d H_geo = Eigen::Matrix3d::Zero();
    Eigen::Vector3d g = Eigen::Vector3d::Zero();
    double ss = 0.0, wsum = 0.0;
    matched = 0;
    int support = 0;
    const double c = std::cos(T_est.th_rad), s = std::sin(T_est.th_rad);
    const Vec2 t(T_est.x_m, T_est.y_m);
    for (int pi = 0; pi < w.point_count; ++pi) {
      Workspace::SolverPoint& sp = w.points[static_cast<std::size_t>(pi)];
      const Observation& o = w.obs[static_cast<std::size_t>(sp.obs)];
      const Vec2 pm(t.x() + c * sp.p_base.x() - s * sp.p_base.y(), t.y() + s * sp.p_base.x() + c * sp.p_base.y());
      FeatureClosest best;
      best.distance_m = std::numeric_limits<double>::infinity();
      int best_a = -1;
      for (int ai = 0; ai < o.assoc_count; ++ai) {
        const FeatureClosest cl = am_->closest(o.assoc[static_cast<std::size_t>(ai)].slot, pm, sp.seg[static_cast<std::size_t>(ai)]);
        sp.seg[static_cast<std::size_t>(ai)] = cl.segment;
        if (cl.distance_m < best.distance_m) {
          best = cl;
          best_a = ai;
        }
      }
      sp.assoc = -1;
      if (best_a < 0 || best.at_end != 0) continue;  // past the map curve's end: no information
      const double r = best.normal.dot(pm - best.point);
      const double ar = std::abs(r);
      support += ar < params_.support_m ? 1 : 0;
      if (ar > gate) continue;
      sp.assoc = best_a;
      // Established map features anchor the pose; young ones (possibly clutter or placed while
      // drifting) count less.
      const int slot = o.assoc[static_cast<std::size_t>(best_a)].slot;
      const double obs_n = params_.young_by_part ? am_->observations_at(slot, best.segment)
                                                 : static_cast<double>(am_->feature(slot).observations);
      const double conf = obs_n / (obs_n + params_.young_feature_observations);
      const double wgt_geo = (ar <= params_.huber_m ? 1.0 : params_.huber_m / ar) * sp.w_range;
      const double wgt = conf * wgt_geo;
      const Eigen::Vector3d J(best.normal.x(), best.normal.y(), best.normal.dot(perp(pm - t)) / L);
      H.noalias() += wgt * J * J.transpose();
      H_geo.noalias() += wgt_geo * J * J.transpose();
      g.noalias() += wgt * r * J;
      ss += wgt * r * r;
      wsum += wgt;
      ++matched;
    }
    last_support_ = support;
    if (matched < 3) break;
    // Wall ends against the map's marks (information in m^-2, not in points).
    Eigen::Matrix3d H_end = Eigen::Matrix3d::Zero();
    Eigen::Vector3d g_end = Eigen::Vector3d::Zero();
    const double end_gate = std::max(params_.end_gate_min_m, std::min(params_.end_gate_m, gate));
    for (int ei = 0; ei < w.end_count; ++ei) {
      const Workspace::SolverEnd& se = w.ends[static_cast<std::size_t>(ei)];
      const Observation& o = w.obs[static_cast<std::size_t>(se.obs)];
      const Vec2 pm(t.x() + c * se.p_base.x() - s * se.p_base.y(), t.y() + s * se.p_base.x() + c * se.p_base.y());
      const Vec2 out_m(c * se.out_base.x() - s * se.out_base.y(), s * se.out_base.x() + c * se.out_base.y());
      const EndMark* mark = nullptr;
      double best = end_gate;
      for (int ai = 0; ai < o.assoc_count; ++ai) {
        const int slot = o.assoc[static_cast<std::size_t>(ai)].slot;
        const int k = am_->find_mark(slot, pm, out_m, end_gate);
        if (k < 0) continue;
        const EndMark& m = am_->feature(slot).marks[static_cast<std::size_t>(k)];
        const double d = (m.p - pm).norm();
        if (d <= best) {
          best = d;
          mark = &m;
        }
      }
      if (!mark) continue;
      const double r = mark->out.dot(pm - mark->p);
      const double sigma = std::sqrt(se.var_m2 + (params_.end_scatter ? mark->variance_m2() : 1.0 / mark->weight));
      const double k_h = params_.end_huber_sigmas * sigma;
      const double wgt = params_.end_weight / (sigma * sigma) * (std::abs(r) <= k_h ? 1.0 : k_h / std::abs(r));
      const Eigen::Vector3d J(mark->out.x(), mark->out.y(), mark->out.dot(perp(pm - t)) / L);
      H_end.noalias() += wgt * J * J.transpose();
      g_end.noalias() += wgt * r * J;
    }
    rms = std::sqrt(ss / std::max(wsum, 1e-9));
    // Solve in the directions the matches constrain; the others keep the prediction. The
    // prediction also enters as a prior (odometry is precise over one scan): the MAP estimate.
    // Degeneracy is judged on the geometry (robust weights only), not on the feature ages.
    // Points are not independent (map and model errors are shared along a wall): their
    // information is capped at that of independent_points points of point_sigma_m.
    const double info = 1.0 / (params_.point_sigma_m * params_.point_sigma_m *
                               std::max(1.0, wsum / params_.independent_points));
    // The ends in the points' units (what that many points would tell).
    H.noalias() += H_end / info;
    g.noalias() += g_end / info;
    H_geo.noalias() += H_end / info;
    Eigen::SelfAdjointEigenSolver<Eigen::Matrix3d> es(H_geo);
    const Eigen::Vector3d lam = es.eigenvalues();
    const Eigen::Matrix3d V = es.eigenvectors();
    Eigen::Matrix3d Pc = Eigen::Matrix3d::Zero();  // projector on the constrained directions
    degenerate = 0;
    for (int k = 0; k < 3; ++k) {
      if (lam(k) < params_.degenerate_eig) {
        ++degenerate;
        continue;
      }
      Pc += V.col(k) * V.col(k).transpose();
    }
    const Eigen::Matrix3d Hc = Pc * H * Pc;
    const Eigen::Vector3d gc = Pc * g;
    const Eigen::Vector3d e(T_est.x_m - prior_T_.x_m, T_est.y_m - prior_T_.y_m,
                            L * wrap_angle(T_est.th_rad - prior_T_.th_rad));
    Eigen::Matrix3d A = info * Hc + prior_info_s_;
    Eigen::Vector3d b = info * gc + prior_info_s_ * e;
    if (prior_info_s_.isZero()) {  // no prior: plain Gauss-Newton in the constrained subspace
      A = Hc + (Eigen::Matrix3d::Identity() - Pc);
      b = gc;
    }
    if (lock_rotation_) {  // the heading hypothesis of the prediction: translation only
      A.row(2).setZero();
      A.col(2).setZero();
      A(2, 2) = 1.0;
      b(2) = 0.0;
    }
    const Eigen::Vector3d dx = -A.ldlt().solve(b);
    info_s_ = info * Hc + prior_info_s_;
    Pc_ = Pc;
    T_est.x_m += dx(0);
    T_est.y_m += dx(1);
    T_est.th_rad = wrap_angle(T_est.th_rad + dx(2) / L);
    gate = std::max(params_.point_gate_min_m, std::min(gate, 4.0 * rms + 0.02));
    if (std::hypot(dx(0), dx(1)) < params_.converge_m && std::abs(dx(2) / L) < params_.converge_rad && it > 0) break;
  }
  H_out = H;
  // Matched points per association, for the map update.
  for (int oi = 0; oi < w.obs_count; ++oi)
    for (int ai = 0; ai < w.obs[static_cast<std::size_t>(oi)].assoc_count; ++ai)
      w.obs[static_cast<std::size_t>(oi)].assoc[static_cast<std::size_t>(ai)].points = 0;
  for (int pi = 0; pi < w.point_count; ++pi) {
    const Workspace::SolverPoint& sp = w.points[static_cast<std::size_t>(pi)];
    if (sp.assoc >= 0) w.obs[static_cast<std::size_t>(sp.obs)].assoc[static_cast<std::size_t>(sp.assoc)].points++;
  }
  return matched;
}

LocalizationResult Localizer::run(const FeatureSet& fs, const Pose2& T_odom_base, const Pose2* known_pose) {
  Workspace& w = *ws_;
  current_fs_ = &fs;
  ++scan_count_;
  stamp_last_ns_ = fs.stamp_ns;
  LocalizationResult r;
  r.observed = fs.count;
  w.touched_count = 0;

  if (!initialized_ || known_pose != nullptr) {
    // First scan: the pose is taken as exact (the paper); known poses: no correction.
    if (known_pose) T_map_base_ = *known_pose;
    prepare_observations(fs, T_map_base_, true);
    if (initialized_) associate();
    r.T_map_base = T_map_base_;
    r.status = initialized_ ? LocStatus::kLocalized : LocStatus::kInitialized;
    r.covariance = Eigen::Matrix3d::Identity() * 1e-6;
    r.quality = 1.0;
    for (int oi = 0; oi < w.obs_count; ++oi) r.matched += w.obs[static_cast<std::size_t>(oi)].assoc_count > 0;
    P_ = r.covariance;
    T_odom_last_ = T_odom_base;
    initialized_ = true;
    consecutive_fallbacks_ = 0;
    quality_ = 1.0;
    if (params_.update_map) {
      update_map(fs, T_map_base_, r);
      check_contradictions(fs, T_map_base_, r);
    }
    if (params_.scan_to_scan) remember_scan(fs);
    push_record(r, fs.stamp_ns, T_odom_base);
    last_ = r;
    return r;
  }

  Pose2 T_pred;
  Eigen::Matrix3d P_pred;
  predict(T_odom_base, T_pred, P_pred);
  if (params_.scan_to_scan && prev_valid_) predict_scan_to_scan(fs, T_odom_base, T_pred, P_pred);
  T_odom_prev_ = T_odom_last_;
  T_odom_last_ = T_odom_base;

  prepare_observations(fs, T_pred, true);
  associate();
  Pose2 T_est = T_pred;
  prior_T_ = T_pred;
  prior_info_s_ = prior_information(P_pred);
  Eigen::Matrix3d H = Eigen::Matrix3d::Zero();
  double rms = 0.0;
  int degenerate = 3;
  int matched_points = 0;
  bool any_assoc = false;
  for (int oi = 0; oi < w.obs_count; ++oi) any_assoc |= w.obs[static_cast<std::size_t>(oi)].assoc_count > 0;
  if (any_assoc) matched_points = solve_pose(T_pred, T_est, H, rms, degenerate);
  matched_points = reassociate(fs, T_pred, matched_points, T_est, H, rms, degenerate);

  // A large heading correction is either the odometry's error (real logs turn badly) or a wrong
  // basin (points slid onto neighbouring walls). Both hypotheses are solved and the one that puts
  // more points on the map wins; a tie keeps the smaller correction.
  if (params_.recheck_rotation_rad > 0.0 && matched_points >= params_.min_matches &&
      std::abs(wrap_angle(T_est.th_rad - T_pred.th_rad)) > params_.recheck_rotation_rad) {
    const Pose2 T_a = T_est;
    const int support_a = last_support_;
    Pose2 T_b = T_pred;
    Eigen::Matrix3d H_b;
    double rms_b = 0.0;
    int degenerate_b = 3;
    lock_rotation_ = true;
    int matched_b = match_from(fs, T_pred, T_b, H_b, rms_b, degenerate_b);
    lock_rotation_ = false;
    // Free the heading again from the locked solution (it may still turn a little).
    if (matched_b >= params_.min_matches) matched_b = solve_pose(T_b, T_b, H_b, rms_b, degenerate_b);
    const int support_b = last_support_;
    const bool keep_b = matched_b >= params_.min_matches &&
                        std::abs(wrap_angle(T_b.th_rad - T_pred.th_rad)) < std::abs(wrap_angle(T_a.th_rad - T_pred.th_rad)) &&
                        static_cast<double>(support_b) >= params_.recheck_support_ratio * support_a;
    if (keep_b) {
      T_est = T_b;
      H = H_b;
      rms = rms_b;
      degenerate = degenerate_b;
      matched_points = matched_b;
    } else {
      matched_points = match_from(fs, T_a, T_est, H, rms, degenerate);
    }
  }

  const bool accepted = acceptable(matched_points, degenerate, T_pred, T_est);
  r.matched_points = matched_points;
  r.residual_rms_m = rms;
  r.degenerate_dims = degenerate;
  if (accepted) {
    // Learn the odometry's systematic rotation error from well-constrained scans.
    if (params_.calibrate_odometry && degenerate == 0) {
      const Pose2 d_odo = between(T_odom_prev_, T_odom_base);
      const Pose2 d_est = between(T_map_base_, T_est);
      const double a = d_odo.th_rad, m = std::hypot(d_odo.x_m, d_odo.y_m);
      const double k = params_.calibration_forgetting;
      // Least squares of d_est.th = s * a + b * m, with exponential forgetting.
      cal_aa_ = k * cal_aa_ + a * a;
      cal_am_ = k * cal_am_ + a * m;
      cal_mm_ = k * cal_mm_ + m * m;
      cal_ay_ = k * cal_ay_ + a * d_est.th_rad;
      cal_my_ = k * cal_my_ + m * d_est.th_rad;
      const double reg = params_.calibration_regularization;  // pulls toward s = 1, b = 0
      const double A11 = cal_aa_ + reg, A12 = cal_am_, A22 = cal_mm_ + reg;
      const double b1 = cal_ay_ + reg, b2 = cal_my_;
      const double det = A11 * A22 - A12 * A12;
      if (det > 0.0) {
        rot_scale_ = std::clamp((b1 * A22 - A12 * b2) / det, 0.9, 1.1);
        rot_per_m_ = std::clamp((A11 * b2 - A12 * b1) / det, -0.05, 0.05);
      }
    }
    if (params_.calibrate_odometry_scale && degenerate == 0)
      update_scale_calibration(between(T_odom_prev_, T_odom_base), between(T_map_base_, T_est), H);
    T_map_base_ = T_est;
    // Covariance: the inverse of the information of the last solve (scan + prediction).
    const double L = params_.rotation_scale_m;
    const Eigen::Matrix3d S = Eigen::Vector3d(1.0, 1.0, 1.0 / L).asDiagonal();
    const Eigen::Matrix3d Q = Eigen::Matrix3d::Identity() - Pc_;  // unconstrained directions
    Eigen::Matrix3d C;
    if (params_.use_prior) {
      C = info_s_.inverse();
    } else {
      // The scan's information in the constrained directions, the prediction in the others.
      const Eigen::Matrix3d Sinv = Eigen::Vector3d(1.0, 1.0, L).asDiagonal();
      C = (info_s_ + Q).inverse() - Q + Q * (Sinv * P_pred * Sinv) * Q;
    }
    P_ = S * C * S;
    r.covariance = P_;
    for (int oi = 0; oi < w.obs_count; ++oi) {
      const Observation& o = w.obs[static_cast<std::size_t>(oi)];
      bool m = false;
      for (int ai = 0; ai < o.assoc_count; ++ai) m |= o.assoc[static_cast<std::size_t>(ai)].points > 0;
      r.matched += m;
    }
    // Quality: share of the feature points explained, fit, and constrained directions.
    int feature_points = 0;
    for (int i = 0; i < fs.count; ++i)
      feature_points += fs.items[static_cast<std::size_t>(i)].last_point - fs.items[static_cast<std::size_t>(i)].first_point + 1;
    const double share = std::min(1.0, static_cast<double>(matched_points) /
                                           std::max(1.0, std::min<double>(feature_points, params_.max_points)));
    const double fit = 1.0 / (1.0 + (rms / params_.quality_sigma_m) * (rms / params_.quality_sigma_m));
    const double dims = degenerate == 0 ? 1.0 : (degenerate == 1 ? 0.7 : 0.4);
    r.quality = std::clamp(std::sqrt(share) * fit * dims, 0.0, 1.0);
    consecutive_fallbacks_ = 0;
    r.status = LocStatus::kLocalized;
  } else {
    T_map_base_ = T_pred;
    P_ = P_pred;
    r.covariance = P_;
    ++consecutive_fallbacks_;
    // One miss is common (a featureless view); several in a row mean the estimate drifts.
    r.quality = std::clamp(quality_ * params_.fallback_quality_decay, 0.0, 1.0);
    r.status = LocStatus::kPredictionOnly;
  }
  quality_ = r.quality;
  r.consecutive_fallbacks = consecutive_fallbacks_;
  r.T_map_base = T_map_base_;
  if (params_.update_map) {
    prepare_observations(fs, T_map_base_, false);  // associations kept, samples moved
    update_map(fs, T_map_base_, r);
    check_contradictions(fs, T_map_base_, r);
  }
  if (params_.scan_to_scan) remember_scan(fs);
  push_record(r, fs.stamp_ns, T_odom_base);
  last_ = r;
  return r;
}

void Localizer::update_scale_calibration(const Pose2& d_odo, const Pose2& d_est, const Eigen::Matrix3d& H) {
  // Only scans that constrain the direction of travel teach the scale: elsewhere the estimate
  // follows the (scaled) prediction and would only confirm the current scale.
  const double step = std::hypot(d_odo.x_m, d_odo.y_m);
  if (step < 1e-4) return;
  const double c = std::cos(T_map_base_.th_rad), s = std::sin(T_map_base_.th_rad);
  const Eigen::Vector2d u((c * d_odo.x_m - s * d_odo.y_m) / step, (s * d_odo.x_m + c * d_odo.y_m) / step);
  if (u.dot(H.topLeftCorner<2, 2>() * u) < params_.scale_calibration_min_info) return;
  // Least squares of the estimated step on the odometry step (d_est = s d_odo, translations),
  // with exponential forgetting and a prior toward s = 1.
  const double k = params_.scale_calibration_forgetting;
  scal_uu_ = k * scal_uu_ + d_odo.x_m * d_odo.x_m + d_odo.y_m * d_odo.y_m;
  scal_uv_ = k * scal_uv_ + d_odo.x_m * d_est.x_m + d_odo.y_m * d_est.y_m;
  const double reg = params_.scale_calibration_regularization_m2;
  const double m = params_.scale_calibration_max;
  trans_scale_ = std::clamp((scal_uv_ + reg) / (scal_uu_ + reg), 1.0 - m, 1.0 + m);
}

void Localizer::remember_recent(int slot) {
  Workspace& w = *ws_;
  if (w.recent_count >= params_.recent_capacity) return;  // watch list full: not watched
  w.recent[static_cast<std::size_t>(w.recent_count++)] = {slot, map_.feature(slot).id};
}

void Localizer::update_map(const FeatureSet& fs, const Pose2& T_map_base, LocalizationResult& r) {
  Workspace& w = *ws_;
  const bool refine = r.status != LocStatus::kPredictionOnly;
  const Pose2 T_map_laser = T_map_base * params_.T_base_laser;
  const std::span<int> cand{w.candidates.data(), w.candidates.size()};
  for (int oi = 0; oi < w.obs_count; ++oi) {
    Observation& o = w.obs[static_cast<std::size_t>(oi)];
    if (!o.usable) continue;
    const Feature& f = fs.items[static_cast<std::size_t>(o.feature)];
    int np = 0;
    for (int k = f.first_point; k <= f.last_point; ++k)
      w.map_points[static_cast<std::size_t>(np++)] = T_map_laser.transform(fs.points[static_cast<std::size_t>(k)]);
    const std::span<const Vec2> samples{o.samples.data(), static_cast<std::size_t>(o.sample_count)};

    if (o.assoc_count > 0) {
      if (!refine) continue;
      const int best = primary_association(o);
      const int slot = o.assoc[static_cast<std::size_t>(best)].slot;
      const MapFeature& mf = map_.feature(slot);
      if (!mf.alive) continue;
      const double len_before = mf.length_m;
      if (mf.kind == MapFeatureKind::kLine && f.kind == FeatureKind::kLine) {
        const int m = points_near_line({w.map_points.data(), static_cast<std::size_t>(np)}, mf.ends[0], mf.ends[1],
                                       params_.map_inlier_m, {w.inliers.data(), w.inliers.size()});
        if (m >= 2) map_.update_line(slot, {w.inliers.data(), static_cast<std::size_t>(m)}, scan_count_);
        else map_.touch(slot, scan_count_);
      } else if (mf.kind == MapFeatureKind::kCurve) {
        map_.update_curve(slot, samples, params_.curve_gain_min, scan_count_);
        add_unmapped_ends(o, r);
      } else if (line_is_wrong_shape(mf, f, {w.map_points.data(), static_cast<std::size_t>(np)})) {
        // A column first seen from afar (a few noisy beams: a line) and now seen close as a
        // curve that the line does not fit: the map takes the curve's shape.
        map_.remove(slot);
        const int ns = add_map_curve(samples, r);
        if (ns < 0) continue;
        observe_ends(f, ns, T_map_laser);
        r.reshaped++;
        mark_touched(ns);
        continue;
      } else {
        map_.touch(slot, scan_count_);
      }
      if (map_.feature(slot).length_m > len_before + 0.05) r.extended++;
      observe_ends(f, slot, T_map_laser);
      mark_touched(slot);
      for (int ai = 0; ai < o.assoc_count; ++ai)
        if (ai != best && o.assoc[static_cast<std::size_t>(ai)].points > 0) {
          const int s2 = o.assoc[static_cast<std::size_t>(ai)].slot;
          if (map_.feature(s2).last_scan != scan_count_) map_.touch(s2, scan_count_);
          mark_touched(s2);
        }
      continue;
    }

    // Unmatched: a new feature, unless it lies on what the map already holds.
    if (f.length_m < params_.min_new_feature_length_m || np < params_.min_new_feature_points) continue;
    const int nc = map_.query_points(samples, params_.known_point_m, cand);
    int known = 0;
    const double kp = params_.known_point_m;
    for (int k = 0; k < o.sample_count && 2 * known < o.sample_count; ++k) {
      const Vec2& p = o.samples[static_cast<std::size_t>(k)];
      if (2 * (known + o.sample_count - k) < o.sample_count) break;  // cannot reach half any more
      for (int ci = 0; ci < nc; ++ci) {
        const MapFeature& mf = map_.feature(cand[static_cast<std::size_t>(ci)]);
        if (p.x() < mf.bb_min.x() - kp || p.x() > mf.bb_max.x() + kp || p.y() < mf.bb_min.y() - kp ||
            p.y() > mf.bb_max.y() + kp)
          continue;
        if (map_.closest(cand[static_cast<std::size_t>(ci)], p).distance_m < kp) { ++known; break; }
      }
    }
    if (2 * known >= o.sample_count) continue;
    int slot = -1;
    MapStatus st = MapStatus::kOk;
    if (f.kind == FeatureKind::kLine) {
      // Points near the fitted line only (outliers the fit dropped stay out of the map).
      const int m = points_near_line({w.map_points.data(), static_cast<std::size_t>(np)}, samples.front(),
                                     samples.back(), new_line_tolerance(f), {w.inliers.data(), w.inliers.size()});
      slot = map_.add_line({w.inliers.data(), static_cast<std::size_t>(m)}, scan_count_, &st);
    } else {
      slot = map_.add_curve(samples, scan_count_, &st);
    }
    if (slot < 0) {
      if (st == MapStatus::kFull) r.map_full = true;
      continue;
    }
    r.added++;
    observe_ends(f, slot, T_map_laser);
    mark_touched(slot);
    remember_recent(slot);
  }
  for (int i = 0; i < w.touched_count; ++i) {
    const int slot = w.touched[static_cast<std::size_t>(i)];
    if (map_.feature(slot).alive) merge_around(slot, r);
  }
}

void Localizer::observe_ends(const Feature& f, int slot, const Pose2& T_map_laser) {
  for (int side = 0; side < 2; ++side) {
    if (!(f.end_sigma_m[side] > 0.0f)) continue;
    Vec2 q, t_out;
    feature_end(f, side, q, t_out);
    const Vec2 p_map = T_map_laser.transform(f.end_point[static_cast<std::size_t>(side)]);
    const Vec2 out_map = T_map_laser.transform(t_out) - T_map_laser.translation();
    map_.observe_end(slot, p_map, out_map, f.end_sigma_m[side]);
  }
}

bool Localizer::line_is_wrong_shape(const MapFeature& mf, const Feature& f, std::span<const Vec2> map_points) const {
  if (mf.kind != MapFeatureKind::kLine || f.kind != FeatureKind::kCurve) return false;
  if (mf.length_m > f.length_m + params_.reshape_extra_length_m) return false;  // a long wall seen in part
  // A long wall is no column: a curve over it and a corner is a bad segmentation, not its shape.
  if (mf.length_m > params_.reshape_max_length_m) return false;
  const double off = rms_to_line(map_points, mf.ends[0], mf.ends[1]);
  return off > params_.reshape_rms_m && off > 3.0 * f.residual_rms_m;
}

int Localizer::add_map_curve(std::span<const Vec2> points, LocalizationResult& r) {
  MapStatus st = MapStatus::kOk;
  const int slot = map_.add_curve(points, scan_count_, &st);
  if (slot < 0 && st == MapStatus::kFull) r.map_full = true;  // refused: counted by the map, reported here
  return slot;
}

void Localizer::mark_touched(int slot) {
  Workspace& w = *ws_;
  if (w.touched_count < static_cast<int>(w.touched.size())) w.touched[static_cast<std::size_t>(w.touched_count++)] = slot;
}

void Localizer::add_unmapped_ends(const Observation& o, LocalizationResult& r) {
  // The observed curve's ends that no map feature explains (past a curve that has reached its
  // vertex budget) become new curves, so the map keeps growing along a long wall.
  Workspace& w = *ws_;
  const std::span<int> cand{w.candidates.data(), w.candidates.size()};
  const std::span<const Vec2> samples{o.samples.data(), static_cast<std::size_t>(o.sample_count)};
  const double kp = params_.known_point_m;
  const int nc = map_.query_points(samples, kp, cand);
  auto known = [&](const Vec2& p) {
    for (int ci = 0; ci < nc; ++ci) {
      const MapFeature& mf = map_.feature(cand[static_cast<std::size_t>(ci)]);
      if (!mf.alive || p.x() < mf.bb_min.x() - kp || p.x() > mf.bb_max.x() + kp || p.y() < mf.bb_min.y() - kp ||
          p.y() > mf.bb_max.y() + kp)
        continue;
      if (map_.closest(cand[static_cast<std::size_t>(ci)], p).distance_m < kp) return true;
    }
    return false;
  };
  int lead = 0;
  while (lead < o.sample_count && !known(o.samples[static_cast<std::size_t>(lead)])) ++lead;
  if (lead == o.sample_count) return;  // nothing known: not an extension (left as it is)
  int trail = 0;
  while (trail < o.sample_count - lead && !known(o.samples[static_cast<std::size_t>(o.sample_count - 1 - trail)])) ++trail;
  for (int end = 0; end < 2; ++end) {
    const int count = end == 0 ? lead : trail;
    const std::span<const Vec2> part = end == 0 ? samples.first(static_cast<std::size_t>(count))
                                                : samples.last(static_cast<std::size_t>(count));
    if (count < 3 || polyline_length(part) < params_.min_new_feature_length_m) continue;
    const int slot = add_map_curve(part, r);
    if (slot < 0) continue;
    r.added++;
    mark_touched(slot);
    remember_recent(slot);
  }
}

void Localizer::merge_around(int slot, LocalizationResult& r) {
  Workspace& w = *ws_;
  const std::span<int> cand{w.candidates.data(), w.candidates.size()};
  const double pad = params_.merge_gap_m + params_.merge_offset_m;
  const MapFeature& a0 = map_.feature(slot);
  const int nc = map_.query_box(a0.bb_min - Vec2(pad, pad), a0.bb_max + Vec2(pad, pad), cand);
  for (int ci = 0; ci < nc; ++ci) {
    const int other = cand[static_cast<std::size_t>(ci)];
    if (other == slot) continue;
    const MapFeature& a = map_.feature(slot);
    const MapFeature& b = map_.feature(other);
    if (!a.alive || !b.alive) continue;
    bool dup = false;
    if (a.kind == MapFeatureKind::kLine && b.kind == MapFeatureKind::kLine) {
      const Vec2 da = (a.ends[1] - a.ends[0]).normalized(), db = (b.ends[1] - b.ends[0]).normalized();
      if (std::abs(da.x() * db.y() - da.y() * db.x()) > std::sin(params_.merge_angle_rad)) continue;
      const Vec2 na(-da.y(), da.x()), nb(-db.y(), db.x());
      const double off = std::max({std::abs(na.dot(b.ends[0] - a.ends[0])), std::abs(na.dot(b.ends[1] - a.ends[0])),
                                   std::abs(nb.dot(a.ends[0] - b.ends[0])), std::abs(nb.dot(a.ends[1] - b.ends[0]))});
      if (off > params_.merge_offset_m) continue;
      const double la = a.length_m;
      const double t0 = da.dot(b.ends[0] - a.ends[0]), t1 = da.dot(b.ends[1] - a.ends[0]);
      const double gap = std::max(std::min(t0, t1) - la, -std::max(t0, t1));
      dup = gap <= params_.merge_gap_m;
    } else {
      // Curves (or a curve and a line): the shorter lies along the longer for most of its length.
      const int shorter = a.length_m <= b.length_m ? slot : other;
      const int longer = shorter == slot ? other : slot;
      const double near_m = 1.5 * params_.merge_offset_m;
      // Boxes apart by more than near_m: no probe can be near (most candidates of the query).
      const MapFeature& sf = map_.feature(shorter);
      const MapFeature& lf = map_.feature(longer);
      if ((sf.bb_min.array() > lf.bb_max.array() + near_m).any() || (sf.bb_max.array() < lf.bb_min.array() - near_m).any())
        continue;
      const std::span<const Vec2> sp = map_.polyline(shorter);
      const double ls = sf.length_m;
      int near = 0, missed = 0;
      constexpr int kProbe = 10, kNeed = 8;
      for (int k = 0; k < kProbe && missed <= kProbe - kNeed; ++k) {
        const Vec2 p = point_at_length(sp, ls * (k + 0.5) / kProbe);
        const FeatureClosest c = map_.closest(longer, p);
        if (c.at_end == 0 && c.distance_m < near_m) ++near; else ++missed;
      }
      dup = near >= kNeed;
      if (dup) {
        map_.merge(longer, shorter);
        r.merged++;
        if (shorter == slot) return;
        continue;
      }
    }
    if (!dup) continue;
    const bool keep_a = a.observations >= b.observations;
    const int keep = keep_a ? slot : other, drop = keep_a ? other : slot;
    map_.merge(keep, drop);
    r.merged++;
    if (drop == slot) return;  // this feature is gone; the kept one is checked when next touched
  }
}

void Localizer::check_contradictions(const FeatureSet& fs, const Pose2& T_map_base, LocalizationResult& r) {
  Workspace& w = *ws_;
  if (w.recent_count == 0 || fs.point_count < 2) return;
  // Beam geometry: from the scan, or recovered from two points' bearings.
  double a_min, a_step;
  int beams;
  if (w.have_geometry) {
    a_min = w.geometry.angle_min_rad;
    a_step = w.geometry.angle_step_rad;
    beams = static_cast<int>(w.beam_count);
  } else {
    // The step from the first two points with different beams; the bearing of the first.
    int i1 = 1;
    while (i1 < fs.point_count && fs.point_beam[static_cast<std::size_t>(i1)] == fs.point_beam[0]) ++i1;
    if (i1 >= fs.point_count) return;
    const int b0 = fs.point_beam[0], b1 = fs.point_beam[static_cast<std::size_t>(i1)];
    const double p0 = std::atan2(fs.points[0].y(), fs.points[0].x());
    const double p1 = std::atan2(fs.points[static_cast<std::size_t>(i1)].y(), fs.points[static_cast<std::size_t>(i1)].x());
    a_step = wrap_angle(p1 - p0) / (b1 - b0);
    a_min = p0 - b0 * a_step;
    const int bl = fs.point_beam[static_cast<std::size_t>(fs.point_count - 1)];
    beams = bl + 1;
  }
  if (a_step == 0.0 || beams <= 0) return;
  beams = std::min(beams, static_cast<int>(kMaxBeams));
  std::fill(w.beam_range.begin(), w.beam_range.begin() + beams, -1.0f);
  if (w.scan != nullptr) {
    // Nothing hit within range: the beam passed through whatever the map holds in front.
    const float far = static_cast<float>(w.geometry.range_max_m > 0.0 ? w.geometry.range_max_m : 1e3);
    for (int b = 0; b < beams; ++b)
      if (w.scan->code[static_cast<std::size_t>(b)] == kBeamNoReturn) w.beam_range[static_cast<std::size_t>(b)] = far;
  }
  for (int k = 0; k < fs.point_count; ++k) {
    const int b = fs.point_beam[static_cast<std::size_t>(k)];
    if (b >= 0 && b < beams) w.beam_range[static_cast<std::size_t>(b)] = fs.point_range_m[static_cast<std::size_t>(k)];
  }
  const Pose2 T_laser_map = (T_map_base * params_.T_base_laser).inverse();
  int i = 0;
  while (i < w.recent_count) {
    const Workspace::Recent rec = w.recent[static_cast<std::size_t>(i)];
    const MapFeature& mf = map_.feature(rec.slot);
    const bool drop = !mf.alive || mf.id != rec.id || mf.observations > 1 ||
                      scan_count_ - mf.first_scan > params_.recent_scans;
    if (drop) {
      w.recent[static_cast<std::size_t>(i)] = w.recent[static_cast<std::size_t>(--w.recent_count)];
      continue;
    }
    if (mf.first_scan == scan_count_) { ++i; continue; }
    const std::span<const Vec2> poly = map_.polyline(rec.slot);
    int through = 0;
    constexpr int kProbe = 5;
    for (int k = 0; k < kProbe; ++k) {
      const Vec2 q = T_laser_map.transform(point_at_length(poly, mf.length_m * (k + 0.5) / kProbe));
      const double rho = q.norm();
      // Bearing from beam 0 in the direction of the steps, in [0, 2 pi): fields of view over 180 deg.
      double rel = wrap_angle(std::atan2(q.y(), q.x()) - a_min) * (a_step > 0.0 ? 1.0 : -1.0);
      if (rel < 0.0) rel += 2.0 * std::numbers::pi;
      const int b = static_cast<int>(std::lround(rel / std::abs(a_step)));
      if (b < 0 || b >= beams) continue;
      const float rr = w.beam_range[static_cast<std::size_t>(b)];
      if (rr >= 0.0f && rr > rho + params_.see_through_m) ++through;
    }
    if (through >= 3) {
      map_.contradict(rec.slot);
      if (map_.feature(rec.slot).contradictions >= params_.prune_contradictions) {
        map_.remove(rec.slot);
        r.pruned++;
        w.recent[static_cast<std::size_t>(i)] = w.recent[static_cast<std::size_t>(--w.recent_count)];
        continue;
      }
    }
    ++i;
  }
}

}  // namespace splam::core
