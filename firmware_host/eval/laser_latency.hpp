#pragma once
// The laser's latency against the odometry, learnt from the run itself. A log's laser stamps may
// run late (ACES about 0.085 s, FR079 0.12 s: the scans' headings turn like the odometry that
// much earlier) or carry no such delay (Intel, whose lines are logged in bursts of a few ms):
// one fixed value does not fit every log. Each candidate latency in [0, max] (steps of step_s)
// scores the squared difference between the odometry's heading change, looked up that much
// before two consecutive localized scans, and the change the localizer estimated between them;
// the latency used is the best candidate once enough pairs are in. No allocation after
// construction.
#include <array>
#include <cstdint>

#include "core/localization/odometry_buffer.hpp"

namespace splam::host::eval {

class LaserLatencyEstimator {
 public:
  static constexpr int kMaxCandidates = 64;

  /// Candidates 0, step_s, ... up to max_s (at most kMaxCandidates); initial_s is used until
  /// min_pairs scan pairs have been scored.
  LaserLatencyEstimator(double max_s, double step_s, int min_pairs, double initial_s);

  /// After each scan: its stamp, the estimated heading, whether it was localized (a scan on the
  /// prediction alone only repeats the odometry), and the odometry by time.
  void add(std::int64_t stamp_ns, double est_heading_rad, bool localized, const core::OdometryBuffer& odometry);

  /// The latency to look the odometry up with (seconds).
  double latency_s() const { return latency_s_; }
  int pairs() const { return pairs_; }
  int candidates() const { return count_; }
  /// Mean squared heading mismatch (rad^2) of candidate i (0 when nothing scored).
  double score(int i) const;

 private:
  double step_s_;
  int count_;
  int min_pairs_;
  double latency_s_;
  std::array<double, kMaxCandidates> sum_sq_{};
  std::array<int, kMaxCandidates> n_{};
  int pairs_ = 0;
  bool have_prev_ = false;
  std::int64_t prev_ns_ = 0;
  double prev_heading_rad_ = 0.0;
};

}  // namespace splam::host::eval
