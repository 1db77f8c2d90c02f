#include "core/control/controller.hpp"

#include <algorithm>
#include <cmath>

namespace splam::core {

Controller::Controller(const ControlParams& params) : params_(sanitized(params)), recovery_(params_) {}

void Controller::set_goal(const SegmentGoal& goal) {
  goal_ = goal;
  phase_ = Phase::kTrack;
  turning_ = false;
  turn_pending_ = false;
  turn_relative_ = false;
  turn_target_rad_ = goal.final_heading_rad;
  if (recovery_.state() == RecoveryState::kGaveUp) recovery_.reset();
}

void Controller::turn_in_place(double target_heading_rad) {
  phase_ = Phase::kFinalTurn;
  turn_target_rad_ = target_heading_rad;
  turn_relative_ = false;
  turn_pending_ = false;
  if (recovery_.state() == RecoveryState::kGaveUp) recovery_.reset();
}

void Controller::turn_by(double delta_rad) {
  phase_ = Phase::kFinalTurn;
  turn_relative_ = true;
  turn_pending_ = true;
  turn_delta_rad_ = delta_rad;
  if (recovery_.state() == RecoveryState::kGaveUp) recovery_.reset();
}

void Controller::cancel() {
  phase_ = Phase::kIdle;
  turning_ = false;
  turn_pending_ = false;
  recovery_.reset();
  last_recovery_ = RecoveryState::kNominal;
}

void Controller::set_recovery_target(const Vec2& p_map_last_good, bool segment_safe) {
  recovery_.set_target(p_map_last_good, segment_safe);
}

double Controller::cycle_dt(std::int64_t now_ns) {
  double dt_s = params_.nominal_dt_s;
  if (have_now_) dt_s = std::clamp(static_cast<double>(now_ns - last_now_ns_) * 1e-9, params_.dt_min_s, params_.dt_max_s);
  last_now_ns_ = now_ns;
  have_now_ = true;
  return dt_s;
}

void Controller::follow_heading(const Pose2& T_map_base) {
  if (!have_heading_) {
    th_unwrapped_rad_ = T_map_base.th_rad;
    have_heading_ = true;
  } else {
    th_unwrapped_rad_ += wrap_angle(T_map_base.th_rad - th_last_rad_);
  }
  th_last_rad_ = T_map_base.th_rad;
}

bool Controller::localization_late(const ControlInput& in) const {
  return in.unlocalized_since_ns >= 0 && in.now_ns > in.localizer_waiting_until_ns &&
         in.now_ns - in.unlocalized_since_ns > std::llround(params_.localization_timeout_s * 1e9);
}

bool Controller::pose_stale(const ControlInput& in) const {
  return static_cast<double>(in.now_ns - in.pose_stamp_ns) * 1e-9 > params_.pose_timeout_s;
}

Controller::Desired Controller::goal_motion(const ControlInput& in) {
  const double v_max = params_.v_max_mps, w_max = params_.w_max_radps;
  if (phase_ == Phase::kTrack) {
    tracking_ = track_segment(in.T_map_base, goal_, turning_, v_max, w_max, params_);
    turning_ = tracking_.turning;
    if (!tracking_.arrived) {
      if (turning_) return {tracking_.v_mps, tracking_.w_radps, CommandReason::kTurning, ControllerState::kTurning};
      return {tracking_.v_mps, tracking_.w_radps, CommandReason::kTracking, ControllerState::kTracking};
    }
    turning_ = false;
    phase_ = goal_.has_final_heading ? Phase::kFinalTurn : Phase::kArrived;
  }
  if (phase_ == Phase::kFinalTurn) {
    if (turn_pending_) {
      turn_target_rad_ = th_unwrapped_rad_ + turn_delta_rad_;
      turn_pending_ = false;
    }
    const double e = turn_relative_ ? turn_target_rad_ - th_unwrapped_rad_ : wrap_angle(turn_target_rad_ - in.T_map_base.th_rad);
    if (std::abs(e) > params_.heading_tol_rad)
      return {0.0, turn_rate_radps(e, w_max, params_), CommandReason::kTurning, ControllerState::kTurning};
    phase_ = Phase::kArrived;
  }
  if (phase_ == Phase::kArrived) return {0.0, 0.0, CommandReason::kArrived, ControllerState::kArrived};
  return {0.0, 0.0, CommandReason::kIdle, ControllerState::kIdle};
}

Controller::Desired Controller::recovery_motion(const ControlInput& in, RecoveryState rs) {
  switch (rs) {
    case RecoveryState::kStopping:
      return {0.0, 0.0, CommandReason::kRecovery, ControllerState::kRecovering};
    case RecoveryState::kTurning:
      return {0.0, params_.recovery_turn_radps, CommandReason::kRecovery, ControllerState::kRecovering};
    case RecoveryState::kDriveToLastGood: {
      if (last_recovery_ != RecoveryState::kDriveToLastGood) {
        drive_goal_ = SegmentGoal{in.T_map_base.translation(), recovery_.target(), false, 0.0};
        drive_turning_ = false;
      }
      // Forward only, turning in place first: the laser sees nothing behind.
      tracking_ = track_segment(in.T_map_base, drive_goal_, drive_turning_, params_.v_max_mps, params_.w_max_radps, params_);
      drive_turning_ = tracking_.turning;
      if (!tracking_.arrived)
        return {tracking_.v_mps, tracking_.w_radps, CommandReason::kRecovery, ControllerState::kRecovering};
      recovery_.drive_arrived();
      return {0.0, 0.0, CommandReason::kRecovery, ControllerState::kGaveUp};
    }
    case RecoveryState::kLost: {
      // Stop first, then turn in place (the pose is not to be trusted: no translation at all).
      const bool rest = std::abs(in.v_meas_mps) < params_.rest_mps;
      return {0.0, rest ? params_.recovery_turn_radps : 0.0, CommandReason::kRecovery, ControllerState::kRecovering};
    }
    case RecoveryState::kGaveUp:
      return {0.0, 0.0, CommandReason::kRecovery, ControllerState::kGaveUp};
    case RecoveryState::kNominal:
      break;
  }
  return {0.0, 0.0, CommandReason::kIdle, ControllerState::kIdle};
}

VelocityCommand Controller::step(const ControlInput& in) {
  const double dt_s = cycle_dt(in.now_ns);
  follow_heading(in.T_map_base);

  // 1. What the goal (or the recovery) wants.
  Desired d;
  const bool goal_active = phase_ == Phase::kTrack || phase_ == Phase::kFinalTurn;
  RecoveryState rs = RecoveryState::kNominal;
  if (recovery_.state() == RecoveryState::kLost) {
    rs = RecoveryState::kLost;
  } else if (goal_active) {
    rs = recovery_.update({in.now_ns, in.pose_stamp_ns, in.quality, dt_s, in.v_meas_mps, in.w_meas_radps,
                           v_prev_mps_ == 0.0 && w_prev_radps_ == 0.0});
  }
  if (rs == RecoveryState::kNominal) {
    if (last_recovery_ != RecoveryState::kNominal) turning_ = false;  // re-decide from the current heading
    d = goal_motion(in);
  } else {
    d = recovery_motion(in, rs);
  }
  last_recovery_ = recovery_.state();
  const bool moving_on_pose = d.reason == CommandReason::kTracking || d.reason == CommandReason::kTurning ||
                              (d.reason == CommandReason::kRecovery && rs == RecoveryState::kDriveToLastGood);
  if (moving_on_pose && pose_stale(in)) {
    d.v_mps = 0.0;
    d.w_radps = 0.0;
    d.reason = CommandReason::kStalePose;
  }

  // 2. Motion bounds from the last command; never in reverse.
  const double dv = params_.a_max_mps2 * dt_s, dw = params_.alpha_max_radps2 * dt_s;
  double v = std::clamp(d.v_mps, v_prev_mps_ - dv, v_prev_mps_ + dv);
  double w = std::clamp(d.w_radps, w_prev_radps_ - dw, w_prev_radps_ + dw);
  v = std::clamp(v, 0.0, params_.v_max_mps);
  w = std::clamp(w, -params_.w_max_radps, params_.w_max_radps);

  // 3. Safety, whatever was wanted.
  CommandReason reason = d.reason;
  clearance_ = path_clearance(in.laser_base, in.sonars, params_);
  const SafetyLimit lim = limit_translation(v, v_prev_mps_, in.v_meas_mps, dt_s, clearance_, params_);
  if (lim.limited) {
    v = lim.v_mps;
    reason = lim.reason;
  }
  if (localization_late(in)) {
    v = 0.0;
    w = 0.0;
    reason = CommandReason::kLocalizationLate;
  }
  if (in.bumper || in.stall) {
    v = 0.0;
    w = 0.0;
    reason = in.bumper ? CommandReason::kBumper : CommandReason::kStall;
  }

  v_prev_mps_ = v;
  w_prev_radps_ = w;
  state_ = d.state;
  VelocityCommand cmd;
  cmd.v_mps = v;
  cmd.w_radps = w;
  cmd.stamp_ns = in.pose_stamp_ns;
  cmd.reason = reason;
  cmd.state = state_;
  cmd.recovery = recovery_.state();
  return cmd;
}

}  // namespace splam::core
