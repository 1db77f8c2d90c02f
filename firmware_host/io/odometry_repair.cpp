#include "firmware_host/io/odometry_repair.hpp"

namespace splam::host::io {

using core::Pose2;

Pose2 OdometryRepair::step(const Pose2& from_raw, const Pose2& to_raw, bool reversing, bool* flipped) const {
  Pose2 d = core::between(from_raw, to_raw);
  // Reversing with a forward displacement: the log integrated |tv|. Backwards along the same arc
  // is the step mirrored through the start (x and y negated, to first order in the turn).
  const bool flip = reversing && d.x_m > kMinStepM;
  if (flip) {
    d.x_m = -d.x_m;
    d.y_m = -d.y_m;
  }
  if (flipped) *flipped = flip;
  return d;
}

void OdometryRepair::on_odom(const Pose2& raw, double tv_mps) {
  const bool reversing = tv_mps < -kReverseSpeedMps;
  if (!have_) {
    raw_last_ = fixed_last_ = raw;
    reversing_ = reversing;
    have_ = true;
    return;
  }
  // The step ending at this line was driven at this line's velocity (at a change of direction
  // a guess within one ODOM period).
  bool flipped = false;
  const Pose2 d = step(raw_last_, raw, reversing, &flipped);
  fixed_last_ = fixed_last_ * d;
  fixed_last_.th_rad = core::wrap_angle(fixed_last_.th_rad);
  raw_last_ = raw;
  reversing_ = reversing;
  ++odom_steps_;
  reversed_steps_ += flipped ? 1 : 0;
}

Pose2 OdometryRepair::at(const Pose2& raw) const {
  if (!have_) return raw;
  Pose2 p = fixed_last_ * step(raw_last_, raw, reversing_, nullptr);
  p.th_rad = core::wrap_angle(p.th_rad);
  return p;
}

}  // namespace splam::host::io
