// Quality and uncertainty of a localized scan (localizer.hpp, step 5): the pose's covariance from
// the last solve's information, the observed features matched, and a quality in [0, 1]; and the
// quality's decay while only the prediction is kept.
#include <Eigen/LU>  // inverse()
#include <algorithm>
#include <cmath>

#include "core/localization/localizer_internal.hpp"

namespace splam::core {

Eigen::Matrix3d Localizer::posterior_covariance(const Eigen::Matrix3d& P_pred) const {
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
  return S * C * S;
}

int Localizer::matched_observations() const {
  const Workspace& w = *ws_;
  int matched = 0;
  for (int oi = 0; oi < w.obs_count; ++oi) {
    const Observation& o = w.obs[static_cast<std::size_t>(oi)];
    bool m = false;
    for (int ai = 0; ai < o.assoc_count; ++ai) m |= o.assoc[static_cast<std::size_t>(ai)].points > 0;
    matched += m;
  }
  return matched;
}

double Localizer::scan_quality(const FeatureSet& fs, int matched_points, double rms, int degenerate) const {
  // Quality: share of the feature points explained, fit, and constrained directions.
  int feature_points = 0;
  for (int i = 0; i < fs.count; ++i)
    feature_points += fs.items[static_cast<std::size_t>(i)].last_point - fs.items[static_cast<std::size_t>(i)].first_point + 1;
  const double share = std::min(1.0, static_cast<double>(matched_points) /
                                         std::max(1.0, std::min<double>(feature_points, params_.max_points)));
  const double fit = 1.0 / (1.0 + (rms / params_.quality_sigma_m) * (rms / params_.quality_sigma_m));
  const double dims = degenerate == 0 ? 1.0 : (degenerate == 1 ? 0.7 : 0.4);
  return std::clamp(std::sqrt(share) * fit * dims, 0.0, 1.0);
}

// One miss is common (a featureless view); several in a row mean the estimate drifts.
double Localizer::fallback_quality() const {
  return std::clamp(quality_ * params_.fallback_quality_decay, 0.0, 1.0);
}

}  // namespace splam::core
