#include "core/control/command.hpp"

namespace splam::core {

const char* command_reason_name(CommandReason r) {
  switch (r) {
    case CommandReason::kIdle: return "idle";
    case CommandReason::kTurning: return "turning";
    case CommandReason::kTracking: return "tracking";
    case CommandReason::kArrived: return "arrived";
    case CommandReason::kSafetySlow: return "safety_slow";
    case CommandReason::kSafetyStop: return "safety_stop";
    case CommandReason::kBumper: return "bumper";
    case CommandReason::kStall: return "stall";
    case CommandReason::kRecovery: return "recovery";
    case CommandReason::kStalePose: return "stale_pose";
    case CommandReason::kLocalizationLate: return "localization_late";
  }
  return "?";
}

const char* controller_state_name(ControllerState s) {
  switch (s) {
    case ControllerState::kIdle: return "idle";
    case ControllerState::kTurning: return "turning";
    case ControllerState::kTracking: return "tracking";
    case ControllerState::kArrived: return "arrived";
    case ControllerState::kRecovering: return "recovering";
    case ControllerState::kGaveUp: return "gave_up";
  }
  return "?";
}

const char* recovery_state_name(RecoveryState s) {
  switch (s) {
    case RecoveryState::kNominal: return "nominal";
    case RecoveryState::kStopping: return "stopping";
    case RecoveryState::kTurning: return "turning";
    case RecoveryState::kDriveToLastGood: return "drive_to_last_good";
    case RecoveryState::kGaveUp: return "gave_up";
    case RecoveryState::kLost: return "lost";
  }
  return "?";
}

}  // namespace splam::core
