#pragma once
// The localization-loss recovery, one state machine (the controller produces the motions):
//   kNominal --quality < min_quality--> kStopping --at rest--> kTurning --one full turn-->
//   kDriveToLastGood (when the caller gave a last good pose and says the way there is safe;
//   kGaveUp otherwise) --recovery_timeout_s or arrived--> kGaveUp.
// From any state but kNominal, quality >= min_quality + quality_margin on recover_poses
// consecutive poses returns to kNominal. Poses are counted by their stamps: a cycle that brings
// no new pose changes no quality count.
// kLost is set from outside (set_lost: the loss detector said the pose is not to be trusted, and
// the global matcher is looking): stop, then turn slowly in place, never along the tree, never in
// reverse, whatever the quality says, until set_lost(false) (relocalized: back to kNominal).
#include <cstdint>

#include "core/control/command.hpp"
#include "core/control/control_params.hpp"

namespace splam::core {

struct RecoveryInput {
  std::int64_t now_ns = 0;
  std::int64_t pose_stamp_ns = 0;
  double quality = 0.0;
  double dt_s = 0.0;
  double v_meas_mps = 0.0;
  double w_meas_radps = 0.0;
  bool commanded_rest = false;  // the last command was zero
};

class Recovery {
 public:
  explicit Recovery(const ControlParams& params) : params_(params) {}

  void reset();
  /// The last well-localized pose to drive back to (a tree node, map frame); segment_safe: the
  /// straight way there lies in the known free space (the safety filter still applies).
  void set_target(const Vec2& p_map_last_good, bool segment_safe);
  void clear_target() { has_target_ = false; }
  /// Lost (kLost, from any state) or found again (kNominal).
  void set_lost(bool lost, std::int64_t now_ns);

  /// [rt] One cycle: the state to act on.
  RecoveryState update(const RecoveryInput& in);
  /// [rt] The drive reached the last good pose without the quality coming back.
  void drive_arrived();

  RecoveryState state() const { return state_; }
  bool active() const { return state_ != RecoveryState::kNominal; }
  const Vec2& target() const { return p_map_target_; }
  double turned_rad() const { return turned_rad_; }

 private:
  void enter(RecoveryState s, std::int64_t now_ns);

  ControlParams params_;
  RecoveryState state_ = RecoveryState::kNominal;
  std::int64_t entered_ns_ = 0;      // of the current state
  std::int64_t last_stamp_ns_ = 0;
  bool seen_pose_ = false;
  int good_poses_ = 0;
  double turned_rad_ = 0.0;
  Vec2 p_map_target_{0.0, 0.0};
  bool has_target_ = false;
  bool target_safe_ = false;
};

}  // namespace splam::core
