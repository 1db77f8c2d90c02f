#include <catch2/catch.hpp>

#include <cmath>
#include <cstring>
#include <numbers>
#include <vector>

#include "control_sim.hpp"
#include "rt/alloc_counter.hpp"

using namespace splam::core;
using splam::core::test::Rig;
using splam::core::test::sonar_ring;

namespace {

// An office-like scene: a corridor with a door, a box and a pillar, a goal through it and a final
// heading; sonars with some echoes.
void scene(Rig& rig) {
  rig.add_wall({-1.0, -1.0}, {6.0, -1.0});
  rig.add_wall({-1.0, 1.2}, {2.5, 1.2});
  rig.add_wall({3.7, 1.2}, {6.0, 1.2});
  rig.add_wall({4.0, -0.7}, {4.4, -0.6});
  for (int i = 0; i < 60; ++i) {
    const double a = 2.0 * std::numbers::pi * i / 60.0;
    rig.world.push_back(Vec2(2.0, -0.55) + 0.12 * Vec2(std::cos(a), std::sin(a)));
  }
  rig.sonars = sonar_ring();
  rig.sonars[2].range_m = 1.1;
  rig.sonars[13].range_m = 0.6;
}

}  // namespace

TEST_CASE("each command carries its pose's stamp, is_stale", "[core][control]") {
  Rig rig;
  rig.ctl.set_goal({{0.0, 0.0}, {2.0, 0.0}});
  for (int i = 0; i < 5; ++i) {
    const std::int64_t expected = rig.now_ns - rig.pose_latency_ns;
    CHECK(rig.cycle().stamp_ns == expected);
  }
  VelocityCommand c;
  c.stamp_ns = 1'000'000'000;
  CHECK_FALSE(is_stale(c, 1'100'000'000, 200'000'000));
  CHECK_FALSE(is_stale(c, 1'200'000'000, 200'000'000));
  CHECK(is_stale(c, 1'200'000'001, 200'000'000));
  CHECK(is_stale(VelocityCommand{}, 1'000'000'000, 200'000'000));  // never computed
}

TEST_CASE("a stale pose brakes the robot to rest at a_max", "[core][control]") {
  Rig rig;
  const ControlParams& p = rig.ctl.params();
  rig.ctl.set_goal({{0.0, 0.0}, {10.0, 0.0}});
  for (int i = 0; i < 25; ++i) rig.cycle();
  REQUIRE(rig.last.v_mps == Approx(0.5));
  rig.freeze_pose_stamp = true;  // the localizer stops delivering
  rig.frozen_stamp_ns = rig.now_ns - rig.dt_ns - rig.pose_latency_ns;
  int moving_on_old_pose = 0;
  for (int i = 0; i < 40; ++i) {
    const VelocityCommand c = rig.cycle();
    if (c.reason != CommandReason::kStalePose) {
      ++moving_on_old_pose;
    } else {
      CHECK(c.stamp_ns == rig.frozen_stamp_ns);  // downstream can see it too
    }
  }
  // Tracking on the last pose while its age (0.12, 0.22, ... s) is within pose_timeout_s (0.5 s).
  REQUIRE(p.pose_timeout_s == 0.5);
  CHECK(moving_on_old_pose == 4);
  CHECK(rig.last.v_mps == 0.0);
  CHECK(rig.last.reason == CommandReason::kStalePose);
}

TEST_CASE("a scan left unlocalized past localization_timeout_s zeroes the command at once", "[core][control]") {
  Rig rig;
  const ControlParams& p = rig.ctl.params();
  REQUIRE(p.localization_timeout_s == 0.15);
  rig.dt_ns = 50'000'000;  // the daemon's control period
  rig.ctl.set_goal({{0.0, 0.0}, {10.0, 0.0}});
  for (int i = 0; i < 50; ++i) rig.cycle();
  REQUIRE(rig.last.v_mps == Approx(0.5));
  const std::int64_t came = rig.now_ns;  // a scan comes; its pose does not
  rig.unlocalized_since_ns = came;
  SECTION("within the timeout: driving on the last pose") {
    for (int i = 0; i < 3; ++i) CHECK(rig.cycle().v_mps > 0.4);  // 0, 50, 100 ms
    rig.now_ns = came + 150'000'000;
    CHECK(rig.cycle().v_mps > 0.4);  // exactly the timeout: not yet
  }
  SECTION("past it: zero at once, not braking at a_max as on a stale pose") {
    rig.now_ns = came + 150'000'001;
    const VelocityCommand c = rig.cycle();
    CHECK(c.v_mps == 0.0);
    CHECK(c.w_radps == 0.0);
    CHECK(c.reason == CommandReason::kLocalizationLate);
  }
  SECTION("the localizer waiting for the scan's SIP is not a stall, until its wait ends") {
    rig.localizer_waiting_until_ns = came + 250'000'000;
    rig.now_ns = came + 200'000'000;
    CHECK(rig.cycle().v_mps > 0.4);
    rig.now_ns = came + 250'000'001;
    CHECK(rig.cycle().reason == CommandReason::kLocalizationLate);
  }
  SECTION("localized: driving again") {
    rig.now_ns = came + 200'000'000;
    REQUIRE(rig.cycle().v_mps == 0.0);
    rig.unlocalized_since_ns = -1;
    for (int i = 0; i < 5; ++i) rig.cycle();
    CHECK(rig.last.v_mps > 0.0);
    CHECK(rig.last.reason != CommandReason::kLocalizationLate);
  }
}

TEST_CASE("dt comes from consecutive now_ns, clamped", "[core][control]") {
  Rig rig;
  rig.ctl.set_goal({{0.0, 0.0}, {10.0, 0.0}});
  // (The rig advances now_ns by dt_ns after each step: a new dt_ns shows in the step after next.)
  rig.pose_latency_ns = 0;
  rig.cycle();  // first cycle: nominal dt
  CHECK(rig.last.v_mps == Approx(0.3 * 0.1));
  rig.dt_ns = 5'000'000'000;  // a 5 s hiccup counts as dt_max
  rig.cycle();
  rig.cycle();
  CHECK(rig.last.v_mps == Approx(0.03 + 0.3 * 0.1 + 0.3 * 0.2));
  rig.dt_ns = -100'000'000;  // time going backwards: the smallest step
  rig.cycle();
  rig.cycle();
  CHECK(rig.last.v_mps == Approx(0.12 + 0.3 * 0.2 + 0.3 * 0.001));
}

TEST_CASE("the controller is deterministic: two runs, the same commands bit for bit", "[core][control]") {
  const auto run = [] {
    Rig rig;
    scene(rig);
    rig.ctl.set_recovery_target({0.0, 0.0}, true);
    rig.ctl.set_goal({{0.0, 0.0}, {3.1, 0.1}});
    std::vector<VelocityCommand> out;
    for (int i = 0; i < 400; ++i) {
      if (i == 150) rig.ctl.set_goal({{3.1, 0.1}, {3.1, 2.5}, true, 1.0});
      rig.quality = (i > 250 && i < 300) ? 0.05 : 0.9;
      out.push_back(rig.cycle());
    }
    return out;
  };
  const std::vector<VelocityCommand> a = run(), b = run();
  REQUIRE(a.size() == b.size());
  int moving = 0;
  for (std::size_t i = 0; i < a.size(); ++i) {
    CHECK(std::memcmp(&a[i].v_mps, &b[i].v_mps, sizeof(double)) == 0);
    CHECK(std::memcmp(&a[i].w_radps, &b[i].w_radps, sizeof(double)) == 0);
    CHECK(a[i].reason == b[i].reason);
    CHECK(a[i].state == b[i].state);
    CHECK(a[i].recovery == b[i].recovery);
    if (a[i].v_mps > 0.0) ++moving;
  }
  CHECK(moving > 50);  // the scene is driven through, not stood in
}

TEST_CASE("step() does not allocate", "[core][control]") {
  REQUIRE(splam::rt::alloc_hook_installed());
  Rig rig;
  scene(rig);
  rig.ctl.set_recovery_target({0.0, 0.0}, true);
  rig.ctl.set_goal({{0.0, 0.0}, {3.1, 0.1}, true, 1.5});
  std::vector<ControlInput> inputs;
  for (int i = 0; i < 300; ++i) {
    // Inputs made outside the scope: the rig's scan vector may grow.
    rig.quality = (i > 100 && i < 200) ? 0.05 : 0.9;
    const ControlInput in = rig.input();
    splam::rt::AllocationScope scope;
    const VelocityCommand c = rig.ctl.step(in);
    CHECK(scope.count() == 0);
    rig.v_mps = c.v_mps;
    rig.w_radps = c.w_radps;
    rig.T_map_base.x_m += c.v_mps * 0.1 * std::cos(rig.T_map_base.th_rad);
    rig.T_map_base.y_m += c.v_mps * 0.1 * std::sin(rig.T_map_base.th_rad);
    rig.T_map_base.th_rad = wrap_angle(rig.T_map_base.th_rad + c.w_radps * 0.1);
    rig.now_ns += rig.dt_ns;
  }
}
