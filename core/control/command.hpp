#pragma once
// What goes into and comes out of one control cycle. The command carries the stamp of the pose it
// was computed from, so that the ARCOS thread can refuse a stale one (is_stale).
#include <cstdint>
#include <span>

#include "core/geometry/pose2.hpp"

namespace splam::core {

/// Why the command is what it is.
enum class CommandReason : std::uint8_t {
  kIdle,        // no goal (or cancelled): braking to / standing at rest
  kTurning,     // turning in place (toward the segment, a final heading, a turn goal)
  kTracking,    // following the segment
  kArrived,     // at the goal: braking to / standing at rest
  kSafetySlow,  // translation limited by an obstacle in the path
  kSafetyStop,  // braking at brake_decel (obstacle in the stop zone), or blocked
  kBumper,      // a bumper is pressed: zero at once
  kStall,       // a wheel stalls: zero at once
  kRecovery,    // the localization-loss recovery is moving the robot (or gave up)
  kStalePose,   // the pose is older than pose_timeout_s: braking to rest
  kLocalizationLate,  // a scan is not localized localization_timeout_s after it came: zero at once
};
const char* command_reason_name(CommandReason r);

enum class ControllerState : std::uint8_t {
  kIdle,
  kTurning,     // in place, before tracking or at the goal
  kTracking,
  kArrived,
  kRecovering,  // see RecoveryState
  kGaveUp,      // recovery failed: the planner must pick another target
};
const char* controller_state_name(ControllerState s);

enum class RecoveryState : std::uint8_t {
  kNominal,          // localized: no recovery
  kStopping,         // braking to rest
  kTurning,          // turning slowly in place, up to one full turn
  kDriveToLastGood,  // driving forward to the last well-localized pose (a tree node)
  kGaveUp,
  kLost,             // lost (set from outside): stop, then turn slowly in place until relocalized
};
const char* recovery_state_name(RecoveryState s);

/// One sonar: its mount in the base frame (the cone's axis along th_rad) and its echo.
struct SonarReading {
  double x_m = 0.0;
  double y_m = 0.0;
  double th_rad = 0.0;
  double range_m = 0.0;  // <= 0: no echo
};

struct ControlInput {
  Pose2 T_map_base{};
  std::int64_t pose_stamp_ns = 0;     // the scan the pose was localized from
  double quality = 0.0;               // the localizer's, [0, 1]
  std::int64_t now_ns = 0;            // this cycle's time (dt, timeouts)
  double v_meas_mps = 0.0;            // odometry
  double w_meas_radps = 0.0;
  std::span<const Vec2> laser_base{};     // laser returns in the base frame (invalid ones: NaN or left out)
  std::span<const SonarReading> sonars{};
  bool bumper = false;
  bool stall = false;
  // The localization's progress: when the oldest scan not yet localized came (-1: none waits),
  // and until when the localizer said it waits for that scan's odometry (a legitimate delay).
  std::int64_t unlocalized_since_ns = -1;
  std::int64_t localizer_waiting_until_ns = 0;
};

struct VelocityCommand {
  double v_mps = 0.0;
  double w_radps = 0.0;
  std::int64_t stamp_ns = 0;  // ControlInput::pose_stamp_ns it was computed from
  CommandReason reason = CommandReason::kIdle;
  ControllerState state = ControllerState::kIdle;
  RecoveryState recovery = RecoveryState::kNominal;
};

/// [rt] The command was computed from a pose older than timeout_ns at now_ns.
inline bool is_stale(const VelocityCommand& cmd, std::int64_t now_ns, std::int64_t timeout_ns) {
  return now_ns - cmd.stamp_ns > timeout_ns;
}

}  // namespace splam::core
