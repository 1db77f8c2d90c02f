#pragma once
// The motion controller for the exploration: one step() per pose (scan), pure and deterministic
// (time comes in ControlInput::now_ns). Per cycle:
//   1. the goal's desired (v, w): track the segment `from -> to` (turning in place first when the
//      heading is far off), then the optional final heading; or a turn-in-place goal; or the
//      recovery's motions while the localization quality is low (Recovery);
//   2. the motion bounds: |v| <= v_max, |w| <= w_max (capped at the P3DX's), |dv/dt| <= a_max,
//      |dw/dt| <= alpha_max, from the last command; never in reverse;
//   3. the safety filter on translation (laser and sonars: Safety), which may brake harder, at
//      brake_decel; bumper or stall: zero at once.
// A stale pose (older than pose_timeout_s) brakes to rest; a scan left unlocalized for
// localization_timeout_s (a stalled localization) zeroes the command at once. Nothing here
// allocates, locks or throws.
#include <cstdint>

#include "core/control/command.hpp"
#include "core/control/control_params.hpp"
#include "core/control/recovery.hpp"
#include "core/control/safety.hpp"
#include "core/control/tracking.hpp"

namespace splam::core {

class Controller {
 public:
  explicit Controller(const ControlParams& params);

  /// Track from -> to (tree nodes, map frame), then turn to the final heading if it has one.
  /// A recovery in progress keeps going (the goal resumes once localized); one that gave up is
  /// reset: the new goal is the planner's answer to it.
  void set_goal(const SegmentGoal& goal);
  /// Turn in place to a heading (map frame), the shorter way.
  void turn_in_place(double target_heading_rad);
  /// Turn in place by delta_rad (any size: 2 pi is a look-around), from the next step's heading.
  void turn_by(double delta_rad);
  /// No goal: brake to rest (at a_max); the recovery is reset.
  void cancel();
  /// The last well-localized pose (a tree node) the recovery may drive back to, and whether the
  /// straight way there is in the known free space.
  void set_recovery_target(const Vec2& p_map_last_good, bool segment_safe);
  void clear_recovery_target() { recovery_.clear_target(); }
  /// Lost (the loss detector): stop, then turn slowly in place, whatever the goal, until
  /// set_lost(false) (relocalized); the goal is kept and resumed then.
  void set_lost(bool lost, std::int64_t now_ns) { recovery_.set_lost(lost, now_ns); }
  bool lost() const { return recovery_.state() == RecoveryState::kLost; }

  /// [rt] One control cycle.
  VelocityCommand step(const ControlInput& in);

  const ControlParams& params() const { return params_; }
  ControllerState state() const { return state_; }
  RecoveryState recovery_state() const { return recovery_.state(); }
  const PathClearance& last_clearance() const { return clearance_; }
  const TrackingOutput& last_tracking() const { return tracking_; }

 private:
  enum class Phase : std::uint8_t { kIdle, kTrack, kFinalTurn, kArrived };
  struct Desired {
    double v_mps = 0.0;
    double w_radps = 0.0;
    CommandReason reason = CommandReason::kIdle;
    ControllerState state = ControllerState::kIdle;
  };

  double cycle_dt(std::int64_t now_ns);
  void follow_heading(const Pose2& T_map_base);
  Desired goal_motion(const ControlInput& in);
  Desired recovery_motion(const ControlInput& in, RecoveryState rs);
  bool pose_stale(const ControlInput& in) const;
  bool localization_late(const ControlInput& in) const;

  ControlParams params_;
  Recovery recovery_;
  Phase phase_ = Phase::kIdle;
  SegmentGoal goal_{};
  bool turning_ = false;            // tracking's turn-in-place hysteresis
  // Final heading / turn goals: absolute (wrapped error) or relative (unwrapped heading).
  double turn_target_rad_ = 0.0;
  bool turn_relative_ = false;
  bool turn_pending_ = false;       // turn_by(): the target is set from the next step's heading
  double turn_delta_rad_ = 0.0;
  double th_unwrapped_rad_ = 0.0;
  double th_last_rad_ = 0.0;
  bool have_heading_ = false;

  SegmentGoal drive_goal_{};        // the recovery's drive to the last good pose
  bool drive_turning_ = false;
  RecoveryState last_recovery_ = RecoveryState::kNominal;

  std::int64_t last_now_ns_ = 0;
  bool have_now_ = false;
  double v_prev_mps_ = 0.0;
  double w_prev_radps_ = 0.0;
  ControllerState state_ = ControllerState::kIdle;
  PathClearance clearance_{};
  TrackingOutput tracking_{};
};

}  // namespace splam::core
