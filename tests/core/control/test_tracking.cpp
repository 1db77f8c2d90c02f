#include <catch2/catch.hpp>

#include <algorithm>
#include <cmath>
#include <numbers>

#include "control_sim.hpp"

using namespace splam::core;
using splam::core::test::Rig;

namespace {

constexpr double kPi = std::numbers::pi;

// Drives from -> to to rest, checking the motion bounds on every cycle against the last command.
struct BoundsCheck {
  double v_peak = 0.0, w_peak = 0.0, dv_peak = 0.0, dw_peak = 0.0, v_min = 0.0;
  void take(const VelocityCommand& prev, const VelocityCommand& c) {
    v_peak = std::max(v_peak, c.v_mps);
    v_min = std::min(v_min, c.v_mps);
    w_peak = std::max(w_peak, std::abs(c.w_radps));
    dv_peak = std::max(dv_peak, std::abs(c.v_mps - prev.v_mps));
    dw_peak = std::max(dw_peak, std::abs(c.w_radps - prev.w_radps));
  }
};

}  // namespace

TEST_CASE("tracking reaches each segment's end within reach_m inside the motion bounds", "[core][control]") {
  Rig rig;
  const ControlParams& p = rig.ctl.params();
  const Vec2 nodes[] = {{0.0, 0.0}, {3.0, 1.0}, {1.0, 3.0}, {-1.0, 0.5}, {2.0, -1.5}};
  BoundsCheck b;
  double worst_cross_m = 0.0;
  VelocityCommand prev{};
  for (int k = 0; k + 1 < 5; ++k) {
    rig.ctl.set_goal({nodes[k], nodes[k + 1]});
    int cycles = 0;
    for (; cycles < 400; ++cycles) {
      const VelocityCommand c = rig.cycle();
      b.take(prev, c);
      prev = c;
      if (c.state == ControllerState::kTracking)
        worst_cross_m = std::max(worst_cross_m, std::abs(rig.ctl.last_tracking().cross_track_m));
      if (c.state == ControllerState::kArrived && c.v_mps == 0.0 && c.w_radps == 0.0) break;
    }
    REQUIRE(cycles < 400);
    CHECK((rig.T_map_base.translation() - nodes[k + 1]).norm() < p.reach_m);
  }
  const double dt = 0.1, eps = 1e-12;
  CHECK(b.v_peak <= p.v_max_mps + eps);
  CHECK(b.v_peak > 0.9 * p.v_max_mps);  // it does reach cruise speed on the 3 m legs
  CHECK(b.v_min >= 0.0);
  CHECK(b.w_peak <= p.w_max_radps + eps);
  CHECK(b.dv_peak <= p.a_max_mps2 * dt + eps);
  CHECK(b.dw_peak <= p.alpha_max_radps2 * dt + eps);
  // Turning in place at the sharp corners keeps the path on the segments.
  CHECK(worst_cross_m < 0.15);
}

TEST_CASE("a target behind is turned to in place before driving", "[core][control]") {
  Rig rig;
  rig.ctl.set_goal({{0.0, 0.0}, {-2.0, 0.0}});
  int turning = 0;
  double heading_at_start_rad = 0.0;
  Vec2 p_before_drive{1.0, 1.0};
  for (int i = 0; i < 300; ++i) {
    p_before_drive = rig.T_map_base.translation();
    const VelocityCommand c = rig.cycle();
    if (c.v_mps > 0.0) {
      heading_at_start_rad = rig.T_map_base.th_rad;
      break;
    }
    REQUIRE(c.state == ControllerState::kTurning);
    CHECK(c.reason == CommandReason::kTurning);
    ++turning;
  }
  CHECK(turning > 20);  // pi at <= 1 rad/s with the ramps
  CHECK(p_before_drive.norm() == 0.0);  // in place: no travel at all
  CHECK(std::abs(wrap_angle(heading_at_start_rad - kPi)) < rig.ctl.params().turn_done_rad + 0.05);
  REQUIRE(rig.run_until_rest(ControllerState::kArrived, 300) > 0);
  CHECK((rig.T_map_base.translation() - Vec2(-2.0, 0.0)).norm() < rig.ctl.params().reach_m);
}

TEST_CASE("a final heading is turned to at arrival, turn_in_place and turn_by", "[core][control]") {
  Rig rig;
  SegmentGoal g{{0.0, 0.0}, {1.5, 0.0}, true, -kPi / 2};
  rig.ctl.set_goal(g);
  REQUIRE(rig.run_until_rest(ControllerState::kArrived, 400) > 0);
  CHECK(std::abs(wrap_angle(rig.T_map_base.th_rad + kPi / 2)) < 0.05);
  CHECK((rig.T_map_base.translation() - g.p_map_to).norm() < rig.ctl.params().reach_m);

  const Vec2 here = rig.T_map_base.translation();
  rig.ctl.turn_in_place(3.0);  // the shorter way: through -pi
  double w_sum = rig.cycle().w_radps;
  for (int i = 0; i < 200 && rig.last.state != ControllerState::kArrived; ++i) w_sum += rig.cycle().w_radps;
  rig.run_until_rest(ControllerState::kArrived, 50);
  CHECK(w_sum < 0.0);
  CHECK(std::abs(wrap_angle(rig.T_map_base.th_rad - 3.0)) < 0.05);

  // A full look-around: the heading comes back to where it was, after 2 pi of turning.
  const double th0 = rig.T_map_base.th_rad;
  rig.ctl.turn_by(2.0 * kPi);
  double turned = 0.0;
  for (int i = 0; i < 400; ++i) {
    const VelocityCommand c = rig.cycle();
    turned += c.w_radps * 0.1;
    if (c.state == ControllerState::kArrived && c.w_radps == 0.0) break;
  }
  CHECK(turned == Approx(2.0 * kPi).margin(0.06));
  CHECK(std::abs(wrap_angle(rig.T_map_base.th_rad - th0)) < 0.06);
  CHECK((rig.T_map_base.translation() - here).norm() < 1e-12);
}

TEST_CASE("the P3DX's top speeds cap any configured bound", "[core][control]") {
  ControlParams p;
  p.v_max_mps = 3.0;
  p.w_max_radps = 20.0;
  p.a_max_mps2 = 50.0;
  p.alpha_max_radps2 = 100.0;
  Rig rig(p);
  CHECK(rig.ctl.params().v_max_mps == kP3dxVCapMps);
  CHECK(rig.ctl.params().w_max_radps == kP3dxWCapRadps);
  rig.ctl.set_goal({{0.0, 0.0}, {8.0, 0.0}});
  double v_peak = 0.0;
  for (int i = 0; i < 50; ++i) v_peak = std::max(v_peak, rig.cycle().v_mps);
  CHECK(v_peak == kP3dxVCapMps);
  rig.ctl.turn_by(4.0 * kPi);
  double w_peak = 0.0;
  for (int i = 0; i < 50; ++i) w_peak = std::max(w_peak, std::abs(rig.cycle().w_radps));
  CHECK(w_peak <= kP3dxWCapRadps);
  CHECK(w_peak > 5.0);
}

TEST_CASE("cancel brakes to rest at a_max", "[core][control]") {
  Rig rig;
  rig.ctl.set_goal({{0.0, 0.0}, {8.0, 0.0}});
  for (int i = 0; i < 30; ++i) rig.cycle();
  REQUIRE(rig.last.v_mps == Approx(0.5));
  rig.ctl.cancel();
  double prev = rig.last.v_mps;
  for (int i = 0; i < 30; ++i) {
    const VelocityCommand c = rig.cycle();
    CHECK(c.state == ControllerState::kIdle);
    CHECK(c.reason == CommandReason::kIdle);
    CHECK(prev - c.v_mps <= 0.03 + 1e-12);
    prev = c.v_mps;
  }
  CHECK(rig.last.v_mps == 0.0);
}
