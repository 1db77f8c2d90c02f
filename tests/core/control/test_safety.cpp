#include <catch2/catch.hpp>

#include <algorithm>
#include <cmath>
#include <numbers>

#include "control_sim.hpp"
#include "core/control/safety.hpp"

using namespace splam::core;
using splam::core::test::Rig;
using splam::core::test::sonar_ring;

namespace {

bool is_safety(CommandReason r) { return r == CommandReason::kSafetySlow || r == CommandReason::kSafetyStop; }

// Cruising at v_max along +x in free space.
void cruise(Rig& rig) {
  rig.ctl.set_goal({{0.0, 0.0}, {30.0, 0.0}});
  for (int i = 0; i < 25; ++i) rig.cycle();
  REQUIRE(rig.last.v_mps == Approx(rig.ctl.params().v_max_mps));
  REQUIRE(rig.last.reason == CommandReason::kTracking);
}

}  // namespace

TEST_CASE("path clearance: the inflated disk's forward sweep", "[core][control]") {
  ControlParams p;
  const double hw = p.robot_radius_m + p.side_margin_m;
  const Vec2 ahead[] = {{2.0, 0.0}};
  CHECK(path_clearance(ahead, {}, p).free_m == Approx(2.0 - hw));
  const Vec2 off_axis[] = {{2.0, 0.2}};
  CHECK(path_clearance(off_axis, {}, p).free_m == Approx(2.0 - std::sqrt(hw * hw - 0.04)));
  const Vec2 beside_out[] = {{0.5, hw + 0.01}, {-0.2, 0.3}};  // outside the band; behind and receding
  CHECK(std::isinf(path_clearance(beside_out, {}, p).free_m));
  const Vec2 touching[] = {{-0.2, -0.15}};  // behind, but within contact_margin of the disk
  const PathClearance c = path_clearance(touching, {}, p);
  CHECK(c.contact);
  CHECK(c.free_m == 0.0);
  const Vec2 invalid[] = {{std::nan(""), 0.0}};
  CHECK(std::isinf(path_clearance(invalid, {}, p).free_m));
  // The stopping speed: reaction + braking distance + margin = free.
  const double v = stopping_speed_mps(1.0, 0.8, 0.1, 0.1);
  CHECK(v * 0.1 + v * v / (2 * 0.8) + 0.1 == Approx(1.0));
  CHECK(stopping_speed_mps(0.1, 0.8, 0.1, 0.1) == 0.0);
}

TEST_CASE("an obstacle appearing ahead: braking at brake_decel, stopped before touching", "[core][control]") {
  Rig rig;
  const ControlParams& p = rig.ctl.params();
  cruise(rig);
  // A person steps in 0.55 m ahead of the centre: inside the stop zone at 0.5 m/s.
  const double wall_x = rig.T_map_base.x_m + 0.55;
  rig.add_wall({wall_x, -1.0}, {wall_x, 1.0});
  double prev = rig.last.v_mps, hardest = 0.0, min_gap_m = 1e9;
  bool first = true;
  for (int i = 0; i < 60; ++i) {
    const VelocityCommand c = rig.cycle();
    if (first) CHECK(c.reason == CommandReason::kSafetyStop);
    first = false;
    hardest = std::max(hardest, prev - c.v_mps);
    prev = c.v_mps;
    min_gap_m = std::min(min_gap_m, wall_x - rig.T_map_base.x_m - p.robot_radius_m);
  }
  CHECK(hardest == Approx(p.brake_decel_mps2 * 0.1));  // harder than a_max, no harder than brake_decel
  CHECK(hardest > p.a_max_mps2 * 0.1);
  CHECK(rig.last.v_mps == 0.0);
  CHECK(rig.last.reason == CommandReason::kSafetyStop);
  CHECK(min_gap_m > 0.05);
  // Turning in place stays allowed while blocked: the tracking still steers.
  CHECK(rig.last.state == ControllerState::kTracking);
}

TEST_CASE("a wall seen from afar: a smooth slow-down to the stop margin, no oscillation", "[core][control]") {
  Rig rig;
  const ControlParams& p = rig.ctl.params();
  rig.add_wall({3.0, -1.5}, {3.0, 1.5});
  rig.ctl.set_goal({{0.0, 0.0}, {10.0, 0.0}});
  double prev = 0.0;
  bool slowing = false;
  int increases_after_slowing = 0;
  for (int i = 0; i < 300; ++i) {
    const VelocityCommand c = rig.cycle();
    CHECK(prev - c.v_mps <= p.a_max_mps2 * 0.1 + 1e-12);  // gentle: never the emergency braking
    if (c.v_mps < prev) slowing = true;
    if (slowing && c.v_mps > prev) ++increases_after_slowing;
    prev = c.v_mps;
  }
  CHECK(increases_after_slowing == 0);
  CHECK(rig.last.v_mps == 0.0);
  CHECK(rig.last.reason == CommandReason::kSafetyStop);
  const double free_m = 3.0 - rig.T_map_base.x_m - (p.robot_radius_m + p.side_margin_m);
  CHECK(free_m == Approx(p.stop_margin_m).margin(0.02));
  // And it stays there: no creeping.
  const double x = rig.T_map_base.x_m;
  for (int i = 0; i < 50; ++i) rig.cycle();
  CHECK(rig.T_map_base.x_m == x);
}

TEST_CASE("a 1.2 m door centred on the path is passed without a safety intervention", "[core][control]") {
  const double half_gap_m = GENERATE(0.6, 0.3);
  Rig rig;
  // A wall across the path at x = 2 (0.1 m thick) with a door in it.
  for (const double s : {1.0, -1.0}) {
    rig.add_wall({2.0, s * half_gap_m}, {2.0, s * 3.0});
    rig.add_wall({2.1, s * half_gap_m}, {2.1, s * 3.0});
    rig.add_wall({2.0, s * half_gap_m}, {2.1, s * half_gap_m});
  }
  rig.ctl.set_goal({{0.0, 0.0}, {4.0, 0.0}});
  int interventions = 0;
  for (int i = 0; i < 200; ++i)
    if (is_safety(rig.cycle().reason)) ++interventions;
  if (half_gap_m == 0.6) {
    CHECK(interventions == 0);
    CHECK(rig.last.state == ControllerState::kArrived);
    CHECK((rig.T_map_base.translation() - Vec2(4.0, 0.0)).norm() < rig.ctl.params().reach_m);
  } else {
    // A 0.6 m gap is narrower than the 0.64 m zone (the 0.52 m robot itself would fit): stopped
    // short of the jambs, clear of them.
    CHECK(interventions > 0);
    CHECK(rig.last.v_mps == 0.0);
    CHECK(rig.T_map_base.x_m < 1.9);
    double nearest_m = 1e9;
    for (const Vec2& q : rig.world) nearest_m = std::min(nearest_m, (q - rig.T_map_base.translation()).norm());
    CHECK(nearest_m > rig.ctl.params().robot_radius_m + 0.05);
  }
}

TEST_CASE("sonar echoes the laser does not see: glass ahead, an obstacle at the side, not behind", "[core][control]") {
  Rig rig;
  rig.sonars = sonar_ring();
  cruise(rig);  // every sonar without echo (5 m) meanwhile: ignored

  SECTION("glass pane ahead, seen by the front sonars only") {
    rig.sonars[3].range_m = rig.sonars[4].range_m = 0.4;
    const VelocityCommand c = rig.cycle();
    CHECK(c.reason == CommandReason::kSafetyStop);
    CHECK(rig.ctl.last_clearance().from_sonar);
    CHECK(c.v_mps < 0.5);
  }
  SECTION("a box at the front-left, below the laser") {
    rig.sonars[1].range_m = 0.2;  // the 50 deg sonar
    const VelocityCommand c = rig.cycle();
    CHECK(is_safety(c.reason));
    CHECK(c.v_mps == Approx(0.5 - rig.ctl.params().brake_decel_mps2 * 0.1));
  }
  SECTION("an echo close behind does not hold the robot back") {
    rig.sonars[11].range_m = 0.15;  // rear, 170 deg
    rig.sonars[8].range_m = 0.15;   // rear side
    const VelocityCommand c = rig.cycle();
    CHECK(c.reason == CommandReason::kTracking);
    CHECK(c.v_mps == Approx(0.5));
  }
}

TEST_CASE("turning in place is allowed next to an obstacle, never with the bumper", "[core][control]") {
  Rig rig;
  // Something touching the robot's front-left.
  rig.world.push_back({0.2, 0.17});
  rig.ctl.turn_in_place(1.5);
  REQUIRE(rig.run_until_rest(ControllerState::kArrived, 200) > 0);
  CHECK(std::abs(rig.T_map_base.th_rad - 1.5) < 0.05);
  CHECK(rig.T_map_base.translation().norm() == 0.0);

  // A goal ahead into the contact: turned to, never driven.
  rig.ctl.set_goal({{0.0, 0.0}, {1.0, 0.0}});
  for (int i = 0; i < 80; ++i) CHECK(rig.cycle().v_mps == 0.0);
  CHECK(rig.last.reason == CommandReason::kSafetyStop);
  CHECK(rig.ctl.last_clearance().contact);

  rig.ctl.turn_in_place(-1.0);
  rig.cycle();
  rig.cycle();
  REQUIRE(std::abs(rig.last.w_radps) > 0.0);
  rig.bumper = true;
  const VelocityCommand c = rig.cycle();
  CHECK(c.w_radps == 0.0);
  CHECK(c.v_mps == 0.0);
  CHECK(c.reason == CommandReason::kBumper);
}

TEST_CASE("bumper and stall stop at once", "[core][control]") {
  const bool use_bumper = GENERATE(true, false);
  Rig rig;
  rig.ctl.set_goal({{0.0, 0.0}, {30.0, 0.3}});
  for (int i = 0; i < 25; ++i) rig.cycle();
  REQUIRE(rig.last.v_mps > 0.4);
  (use_bumper ? rig.bumper : rig.stall) = true;
  for (int i = 0; i < 5; ++i) {
    const VelocityCommand c = rig.cycle();
    CHECK(c.v_mps == 0.0);
    CHECK(c.w_radps == 0.0);
    CHECK(c.reason == (use_bumper ? CommandReason::kBumper : CommandReason::kStall));
  }
  // Released: driving again, from rest, within the motion bounds.
  rig.bumper = rig.stall = false;
  const VelocityCommand c = rig.cycle();
  CHECK(c.v_mps == Approx(rig.ctl.params().a_max_mps2 * 0.1));
}
