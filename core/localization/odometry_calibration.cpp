// Odometry calibration: the odometry's systematic errors (rotation scale, heading drift per
// metre, distance scale) learnt by least squares from well-constrained localized scans, and
// applied in the prediction (odometry_increment).
#include <algorithm>
#include <cmath>

#include "core/localization/localizer_internal.hpp"

namespace splam::core {

// Called before the estimate moves to T_est: the increments are the last scan's to this one's.
void Localizer::learn_odometry(const Pose2& T_odom_base, const Pose2& T_est, const Eigen::Matrix3d& H, int degenerate) {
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

}  // namespace splam::core
