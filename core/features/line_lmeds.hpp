#pragma once
// Robust line fit: random-sampling least median of squares (Rousseeuw), the paper's
// min med r_i^2, followed by a least-squares refit on the inliers. Pure; the caller owns the
// scratch and the random state (seeds come in as arguments).
#include <cstdint>
#include <span>

#include "core/features/feature_params.hpp"
#include "core/geometry/pose2.hpp"

namespace splam::core {

struct LmedsLine {
  Vec2 point = Vec2::Zero();       // a point of the line (the inliers' centroid)
  Vec2 direction = Vec2::UnitX();  // unit
  double sigma_m = 0.0;            // robust scale of the residuals
  double rms_m = 0.0;              // RMS residual of the inliers
  int inliers = 0;
  bool ok = false;
};

/// Draws for confidence P with outlier fraction e: ceil(log(1 - P) / log(1 - (1 - e)^2)).
int lmeds_draw_count(double confidence, double outlier_fraction);

/// Small, fast, seedable generator (splitmix64); state advances on every call.
std::uint64_t next_random(std::uint64_t& state);

/// [rt] LMedS line through points (at least 3). scratch needs points.size() doubles; inlier
/// (same size, may be empty) gets 1 for inliers, 0 for outliers. sigma_floor_m keeps exact data
/// from giving a zero inlier band.
LmedsLine fit_line_lmeds(std::span<const Vec2> points, const FeatureParams& params, std::uint64_t& rng,
                         std::span<double> scratch, std::span<std::uint8_t> inlier,
                         double sigma_floor_m = 1e-4);

}  // namespace splam::core
