#include <catch2/catch.hpp>

#include <cmath>
#include <numbers>
#include <vector>

#include "control_sim.hpp"

using namespace splam::core;
using splam::core::test::Rig;

namespace {

constexpr double kPi = std::numbers::pi;

// Drives along +x at good quality for a while, then the localization degrades.
void drive_then_lose(Rig& rig, int cycles) {
  rig.ctl.set_goal({{0.0, 0.0}, {10.0, 0.0}});
  for (int i = 0; i < cycles; ++i) rig.cycle();
  REQUIRE(rig.last.recovery == RecoveryState::kNominal);
  REQUIRE(rig.last.v_mps > 0.4);
  rig.quality = 0.1;
}

}  // namespace

TEST_CASE("recovery: stop, turn once round, drive to the last good pose, give up at the timeout", "[core][control]") {
  Rig rig;
  const ControlParams& p = rig.ctl.params();
  rig.ctl.set_recovery_target({0.0, 0.0}, true);
  drive_then_lose(rig, 40);
  // Someone stands between the robot and the last good pose: the drive cannot get there.
  const double block_x = rig.T_map_base.x_m - 0.9;
  rig.add_wall({block_x, -1.0}, {block_x, 1.0});

  std::vector<RecoveryState> seq{RecoveryState::kNominal};
  std::vector<std::int64_t> entered_ns{0};
  double prev_v = rig.last.v_mps, prev_w = rig.last.w_radps, turned_rad = 0.0;
  for (int i = 0; i < 800; ++i) {
    const std::int64_t t = rig.now_ns;
    const VelocityCommand c = rig.cycle();
    if (c.recovery != seq.back()) {
      seq.push_back(c.recovery);
      entered_ns.push_back(t);
    }
    CHECK(c.v_mps >= 0.0);  // never in reverse
    CHECK(c.v_mps - prev_v <= p.a_max_mps2 * 0.1 + 1e-12);
    CHECK(std::abs(c.w_radps - prev_w) <= p.alpha_max_radps2 * 0.1 + 1e-12);
    switch (c.recovery) {
      case RecoveryState::kStopping:
        CHECK(c.state == ControllerState::kRecovering);
        CHECK(c.reason == CommandReason::kRecovery);
        CHECK(prev_v - c.v_mps <= p.a_max_mps2 * 0.1 + 1e-12);  // a gentle stop, not an emergency
        break;
      case RecoveryState::kTurning:
        CHECK(c.v_mps == 0.0);
        CHECK(c.w_radps <= p.recovery_turn_radps);
        turned_rad += c.w_radps * 0.1;
        break;
      case RecoveryState::kGaveUp:
        CHECK(c.state == ControllerState::kGaveUp);
        break;
      default:
        break;
    }
    prev_v = c.v_mps;
    prev_w = c.w_radps;
  }
  const std::vector<RecoveryState> expected{RecoveryState::kNominal, RecoveryState::kStopping, RecoveryState::kTurning,
                                            RecoveryState::kDriveToLastGood, RecoveryState::kGaveUp};
  REQUIRE(seq == expected);
  // One full turn, at the slow rate.
  CHECK(turned_rad == Approx(2.0 * kPi).margin(0.05));
  const double turn_s = static_cast<double>(entered_ns[3] - entered_ns[2]) * 1e-9;
  CHECK(turn_s == Approx(2.0 * kPi / p.recovery_turn_radps).margin(0.6));
  // The drive lasted the timeout: blocked by the safety filter, not by the recovery.
  const double drive_s = static_cast<double>(entered_ns[4] - entered_ns[3]) * 1e-9;
  CHECK(drive_s == Approx(p.recovery_timeout_s).margin(0.11));
  CHECK(rig.last.v_mps == 0.0);
  CHECK(rig.last.w_radps == 0.0);
  CHECK(rig.T_map_base.x_m > block_x + p.robot_radius_m);  // it never touched the person
  CHECK(std::abs(wrap_angle(rig.T_map_base.th_rad - kPi)) < 0.2);  // it had turned to drive forward, home

  // The planner's answer, another target: a new recovery starts from the top while still lost.
  rig.ctl.set_goal({rig.T_map_base.translation(), {rig.T_map_base.x_m, 3.0}});
  const VelocityCommand c = rig.cycle();
  CHECK(c.recovery == RecoveryState::kStopping);
  CHECK(c.state == ControllerState::kRecovering);
}

TEST_CASE("recovery: quality back (with hysteresis) resumes the goal", "[core][control]") {
  Rig rig;
  const ControlParams& p = rig.ctl.params();
  drive_then_lose(rig, 30);
  for (int i = 0; i < 60 && rig.last.recovery != RecoveryState::kTurning; ++i) rig.cycle();
  REQUIRE(rig.last.recovery == RecoveryState::kTurning);

  // Just above min_quality is not recovered.
  rig.quality = p.min_quality + 0.5 * p.quality_margin;
  for (int i = 0; i < 20; ++i) CHECK(rig.cycle().recovery == RecoveryState::kTurning);
  // Good quality, but no new pose: nothing counted.
  rig.quality = 0.6;
  rig.freeze_pose_stamp = true;
  rig.frozen_stamp_ns = rig.now_ns - rig.dt_ns - rig.pose_latency_ns;  // the last cycle's pose
  for (int i = 0; i < 5; ++i) CHECK(rig.cycle().recovery == RecoveryState::kTurning);
  rig.freeze_pose_stamp = false;
  for (int i = 0; i + 1 < p.recover_poses; ++i) CHECK(rig.cycle().recovery == RecoveryState::kTurning);
  // The third good pose in a row: back to nominal, and the goal resumes.
  CHECK(rig.cycle().recovery == RecoveryState::kNominal);
  CHECK(rig.last.state != ControllerState::kRecovering);
  REQUIRE(rig.run_until_rest(ControllerState::kArrived, 600) > 0);
  CHECK((rig.T_map_base.translation() - Vec2(10.0, 0.0)).norm() < p.reach_m);
}

TEST_CASE("recovery without a safe way back gives up after the turn, a reached last good pose too",
          "[core][control]") {
  Rig rig;
  const bool safe = GENERATE(false, true);
  rig.ctl.set_recovery_target({0.5, 0.0}, safe);
  drive_then_lose(rig, 40);
  RecoveryState before_gave_up = RecoveryState::kNominal;
  for (int i = 0; i < 600 && rig.last.recovery != RecoveryState::kGaveUp; ++i) {
    before_gave_up = rig.last.recovery;
    rig.cycle();
  }
  REQUIRE(rig.last.recovery == RecoveryState::kGaveUp);
  if (!safe) {
    CHECK(before_gave_up == RecoveryState::kTurning);
  } else {
    CHECK(before_gave_up == RecoveryState::kDriveToLastGood);
    CHECK((rig.T_map_base.translation() - Vec2(0.5, 0.0)).norm() < rig.ctl.params().reach_m);
  }
}

TEST_CASE("an idle or arrived robot does not start a recovery on its own", "[core][control]") {
  Rig rig;
  rig.quality = 0.0;
  for (int i = 0; i < 20; ++i) {
    const VelocityCommand c = rig.cycle();
    CHECK(c.recovery == RecoveryState::kNominal);
    CHECK(c.state == ControllerState::kIdle);
    CHECK(c.w_radps == 0.0);
  }
}
