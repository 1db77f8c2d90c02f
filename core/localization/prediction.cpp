// Prediction (localizer.hpp, step 2): the odometry increment since the last scan, with the
// learnt corrections, applied to the last estimate, and its motion noise; or, for odometry that
// turns badly, the increment measured by matching this scan to the last one.
#include <Eigen/LU>  // inverse()
#include <algorithm>
#include <cmath>

#include "core/localization/localizer_internal.hpp"

namespace splam::core {

using localization::kObsSamples;
using localization::new_line_tolerance;
using localization::points_near_line;

namespace {
// d(T * d)/dT for a pose T with heading th composed with the increment d (x, y, th).
Eigen::Matrix3d compose_jacobian(double th_rad, const Pose2& d) {
  const double c = std::cos(th_rad), s = std::sin(th_rad);
  Eigen::Matrix3d J = Eigen::Matrix3d::Identity();
  J(0, 2) = -s * d.x_m - c * d.y_m;
  J(1, 2) = c * d.x_m - s * d.y_m;
  return J;
}
}  // namespace

Pose2 Localizer::odometry_increment(const Pose2& T_odom_base) const {
  Pose2 d = between(T_odom_last_, T_odom_base);
  // Distance scale learnt while localized (1 unless calibrate_odometry_scale).
  d.x_m *= trans_scale_;
  d.y_m *= trans_scale_;
  // Systematic odometry error learnt while localized (rotation scale, heading drift per metre).
  d.th_rad = d.th_rad * rot_scale_ + rot_per_m_ * std::hypot(d.x_m, d.y_m);
  return d;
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

}  // namespace splam::core
