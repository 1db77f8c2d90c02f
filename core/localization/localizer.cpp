#include "core/localization/localizer.hpp"

#include <algorithm>
#include <cmath>

#include "core/localization/localizer_internal.hpp"

// The per-scan sequence (run) and what surrounds it; each step of localizer.hpp's list is a file
// of its own (localizer_internal.hpp).

namespace splam::core {

using localization::kMaxAssoc;

namespace {
constexpr int kRecordCapacity = 1024;
}  // namespace

const char* loc_status_name(LocStatus s) {
  switch (s) {
    case LocStatus::kInitialized: return "initialized";
    case LocStatus::kLocalized: return "localized";
    case LocStatus::kPredictionOnly: return "prediction_only";
  }
  return "?";
}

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

void Localizer::reset_pose(const Pose2& T_map_base, const Eigen::Matrix3d& covariance) {
  T_map_base_ = T_map_base;
  P_ = covariance;
  consecutive_fallbacks_ = 0;
  quality_ = 1.0;
}

int Localizer::drop_features_since(std::uint64_t first_scan) {
  int n = 0;
  const std::span<const MapFeature> slots = map_.slots();
  for (std::size_t i = 0; i < slots.size(); ++i) {
    if (!slots[i].alive || slots[i].first_scan < first_scan) continue;
    map_.remove(static_cast<int>(i));
    ++n;
  }
  return n;
}

LocalizationResult Localizer::run(const FeatureSet& fs, const Pose2& T_odom_base, const Pose2* known_pose) {
  Workspace& w = *ws_;
  current_fs_ = &fs;
  ++scan_count_;
  stamp_last_ns_ = fs.stamp_ns;
  LocalizationResult r;
  r.observed = fs.count;
  w.touched_count = 0;

  const bool given = !initialized_ || known_pose != nullptr;
  if (given) adopt_pose(fs, T_odom_base, known_pose, r);  // 1. the first scan, or a known pose
  else localize(fs, T_odom_base, r);                       // 2-5. prediction, association, pose
  if (params_.update_map) {                                // 6. the map at the pose taken
    if (!given) prepare_observations(fs, T_map_base_, false);  // associations kept, samples moved
    update_map(fs, T_map_base_, r);
    check_contradictions(fs, T_map_base_, r);
  }
  if (params_.scan_to_scan) remember_scan(fs);
  push_record(r, fs.stamp_ns, T_odom_base);
  last_ = r;
  return r;
}

// First scan: the pose is taken as exact (the paper); known poses: no correction.
void Localizer::adopt_pose(const FeatureSet& fs, const Pose2& T_odom_base, const Pose2* known_pose,
                           LocalizationResult& r) {
  Workspace& w = *ws_;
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
}

// One scan against the map: the prediction, association and pose solve from it; the solved pose
// taken when acceptable, else the prediction kept.
void Localizer::localize(const FeatureSet& fs, const Pose2& T_odom_base, LocalizationResult& r) {
  Workspace& w = *ws_;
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
  matched_points = recheck_heading(fs, T_pred, matched_points, T_est, H, rms, degenerate);

  const bool accepted = acceptable(matched_points, degenerate, T_pred, T_est);
  r.matched_points = matched_points;
  r.residual_rms_m = rms;
  r.degenerate_dims = degenerate;
  if (accepted) {
    if (!held_) learn_odometry(T_odom_base, T_est, H, degenerate);  // not while lost (the pose is not to be trusted)
    T_map_base_ = T_est;
    P_ = posterior_covariance(P_pred);
    r.covariance = P_;
    r.matched = matched_observations();
    r.quality = scan_quality(fs, matched_points, rms, degenerate);
    consecutive_fallbacks_ = 0;
    r.status = LocStatus::kLocalized;
  } else {
    T_map_base_ = T_pred;
    P_ = P_pred;
    r.covariance = P_;
    ++consecutive_fallbacks_;
    r.quality = fallback_quality();
    r.status = LocStatus::kPredictionOnly;
  }
  quality_ = r.quality;
  r.consecutive_fallbacks = consecutive_fallbacks_;
  r.T_map_base = T_map_base_;
}

}  // namespace splam::core
