#pragma once
// Odometry of a CARMEN log made consistent with the log's own velocities. Some logs rebuilt from
// the original messages integrate the speed's magnitude: while the robot reverses (ODOM tv < 0)
// their pose still advances along the heading (FR079: all 392 such ODOM steps, 41 s of driving,
// and the FLASER odometry interpolated from them). The relations and the scans show the robot
// going backwards, so the log's odometry points the prediction the wrong way by up to 1 m/s.
// The rule is generic: a step whose displacement along the heading disagrees in sign with the
// reported tv has its translation reversed (the heading change is kept). Logs whose odometry
// agrees with its velocities (every other log here) pass through unchanged. Counted and reported.
#include <cstdint>

#include "core/geometry/pose2.hpp"

namespace splam::host::io {

class OdometryRepair {
 public:
  /// tv below -this (m/s) is reversing; between this and +this the sign is not trusted.
  static constexpr double kReverseSpeedMps = 0.02;
  /// Displacements shorter than this (m) along the heading carry no sign worth checking.
  static constexpr double kMinStepM = 1e-4;

  /// An ODOM line: its pose and its translational velocity.
  void on_odom(const core::Pose2& raw, double tv_mps);
  /// The repaired pose for a laser line's odometry `raw` (interpolated by the log from the ODOM
  /// lines around it): the step from the last ODOM pose is reversed while reversing.
  core::Pose2 at(const core::Pose2& raw) const;

  std::uint64_t reversed_steps() const { return reversed_steps_; }
  std::uint64_t odom_steps() const { return odom_steps_; }

 private:
  core::Pose2 step(const core::Pose2& from_raw, const core::Pose2& to_raw, bool reversing, bool* flipped) const;

  bool have_ = false;
  bool reversing_ = false;
  core::Pose2 raw_last_{}, fixed_last_{};
  std::uint64_t reversed_steps_ = 0, odom_steps_ = 0;
};

}  // namespace splam::host::io
