#include "firmware_host/eval/laser_latency.hpp"

#include <algorithm>
#include <cmath>

#include "core/geometry/pose2.hpp"

namespace splam::host::eval {

LaserLatencyEstimator::LaserLatencyEstimator(double max_s, double step_s, int min_pairs, double initial_s)
    : step_s_(step_s > 0.0 ? step_s : 0.01),
      count_(std::clamp(static_cast<int>(std::floor(std::max(max_s, 0.0) / step_s_ + 1e-9)) + 1, 1, kMaxCandidates)),
      min_pairs_(std::max(min_pairs, 1)),
      latency_s_(initial_s) {}

double LaserLatencyEstimator::score(int i) const {
  if (i < 0 || i >= count_ || n_[static_cast<std::size_t>(i)] == 0) return 0.0;
  return sum_sq_[static_cast<std::size_t>(i)] / n_[static_cast<std::size_t>(i)];
}

void LaserLatencyEstimator::add(std::int64_t stamp_ns, double est_heading_rad, bool localized,
                                const core::OdometryBuffer& odometry) {
  const bool pair = localized && have_prev_ && stamp_ns > prev_ns_ && stamp_ns - prev_ns_ <= 1'000'000'000;
  if (pair) {
    const double d_est = core::wrap_angle(est_heading_rad - prev_heading_rad_);
    bool scored = false;
    for (int i = 0; i < count_; ++i) {
      const std::int64_t lag_ns = std::llround(i * step_s_ * 1e9);
      core::Pose2 a, b;
      if (odometry.lookup(prev_ns_ - lag_ns, a) != core::OdomStatus::kOk ||
          odometry.lookup(stamp_ns - lag_ns, b) != core::OdomStatus::kOk)
        continue;
      const double e = core::wrap_angle(b.th_rad - a.th_rad) - d_est;
      sum_sq_[static_cast<std::size_t>(i)] += e * e;
      n_[static_cast<std::size_t>(i)]++;
      scored = true;
    }
    if (scored) ++pairs_;
    if (pairs_ >= min_pairs_) {
      int best = -1;
      for (int i = 0; i < count_; ++i)
        if (n_[static_cast<std::size_t>(i)] > 0 && (best < 0 || score(i) < score(best))) best = i;
      if (best >= 0) latency_s_ = best * step_s_;
    }
  }
  have_prev_ = localized;
  prev_ns_ = stamp_ns;
  prev_heading_rad_ = est_heading_rad;
}

}  // namespace splam::host::eval
