#include "core/control/recovery.hpp"

#include <cmath>

namespace splam::core {

void Recovery::reset() {
  state_ = RecoveryState::kNominal;
  entered_ns_ = 0;
  seen_pose_ = false;
  good_poses_ = 0;
  turned_rad_ = 0.0;
}

void Recovery::set_target(const Vec2& p_map_last_good, bool segment_safe) {
  p_map_target_ = p_map_last_good;
  has_target_ = true;
  target_safe_ = segment_safe;
}

void Recovery::enter(RecoveryState s, std::int64_t now_ns) {
  state_ = s;
  entered_ns_ = now_ns;
  good_poses_ = 0;
  if (s == RecoveryState::kStopping) turned_rad_ = 0.0;
}

void Recovery::set_lost(bool lost, std::int64_t now_ns) {
  if (lost == (state_ == RecoveryState::kLost)) return;
  if (lost) {
    enter(RecoveryState::kLost, now_ns);
  } else {
    reset();
  }
}

void Recovery::drive_arrived() {
  if (state_ == RecoveryState::kDriveToLastGood) state_ = RecoveryState::kGaveUp;
}

RecoveryState Recovery::update(const RecoveryInput& in) {
  if (state_ == RecoveryState::kLost) return state_;  // until set_lost(false), whatever the quality
  const bool new_pose = !seen_pose_ || in.pose_stamp_ns != last_stamp_ns_;
  if (new_pose) {
    seen_pose_ = true;
    last_stamp_ns_ = in.pose_stamp_ns;
    if (state_ == RecoveryState::kNominal) {
      if (in.quality < params_.min_quality) enter(RecoveryState::kStopping, in.now_ns);
      return state_;
    }
    good_poses_ = in.quality >= params_.min_quality + params_.quality_margin ? good_poses_ + 1 : 0;
    if (good_poses_ >= params_.recover_poses) {
      enter(RecoveryState::kNominal, in.now_ns);
      return state_;
    }
  }
  const double elapsed_s = static_cast<double>(in.now_ns - entered_ns_) * 1e-9;
  switch (state_) {
    case RecoveryState::kStopping: {
      const bool rest = in.commanded_rest && std::abs(in.v_meas_mps) < params_.rest_mps &&
                        std::abs(in.w_meas_radps) < params_.rest_radps;
      // Odometry that never reports rest must not hold the recovery here: braking from v_max
      // takes v_max / a_max.
      const double bound_s = params_.v_max_mps / params_.a_max_mps2 + 1.0;
      if (rest || elapsed_s > bound_s) enter(RecoveryState::kTurning, in.now_ns);
      break;
    }
    case RecoveryState::kTurning: {
      // The turn is measured by the odometry (the pose is what is in doubt); bounded in time too.
      turned_rad_ += std::abs(in.w_meas_radps) * in.dt_s;
      const double bound_s = params_.recovery_turn_rad / params_.recovery_turn_radps +
                             2.0 * params_.recovery_turn_radps / params_.alpha_max_radps2 + 2.0;
      if (turned_rad_ >= params_.recovery_turn_rad || elapsed_s > bound_s)
        enter(has_target_ && target_safe_ ? RecoveryState::kDriveToLastGood : RecoveryState::kGaveUp, in.now_ns);
      break;
    }
    case RecoveryState::kDriveToLastGood:
      if (elapsed_s >= params_.recovery_timeout_s) enter(RecoveryState::kGaveUp, in.now_ns);
      break;
    case RecoveryState::kNominal:
    case RecoveryState::kGaveUp:
    case RecoveryState::kLost:
      break;
  }
  return state_;
}

}  // namespace splam::core
