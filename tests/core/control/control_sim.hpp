#pragma once
// A unicycle driven by the controller at 10 Hz: the command is applied exactly for one cycle; the
// laser sees the world's points within 240 deg and 5.6 m of the base (no occlusion: more returns
// than a real scan, never fewer); odometry reports the last command.
#include <cmath>
#include <cstdint>
#include <numbers>
#include <vector>

#include "core/control/controller.hpp"

namespace splam::core::test {

struct Rig {
  explicit Rig(const ControlParams& p = ControlParams{}) : ctl(p) {
    scan.reserve(8192);
  }

  Controller ctl;
  Pose2 T_map_base{};
  double v_mps = 0.0, w_radps = 0.0;  // applied
  std::vector<Vec2> world;            // obstacle points, map frame
  std::vector<Vec2> scan;             // this cycle's, base frame
  std::vector<SonarReading> sonars;
  std::int64_t now_ns = 1'000'000'000;
  std::int64_t dt_ns = 100'000'000;
  std::int64_t pose_latency_ns = 20'000'000;  // the pose is the scan's, a little older than now
  bool freeze_pose_stamp = false;
  std::int64_t frozen_stamp_ns = 0;
  double quality = 1.0;
  bool bumper = false, stall = false;
  std::int64_t unlocalized_since_ns = -1, localizer_waiting_until_ns = 0;
  VelocityCommand last{};

  void make_scan() {
    scan.clear();
    for (const Vec2& p : world) {
      const Vec2 q = T_map_base.inverse_transform(p);
      if (q.norm() <= 5.6 && std::abs(std::atan2(q.y(), q.x())) <= 2.0944) scan.push_back(q);
    }
  }

  ControlInput input() {
    make_scan();
    ControlInput in;
    in.T_map_base = T_map_base;
    in.pose_stamp_ns = freeze_pose_stamp ? frozen_stamp_ns : now_ns - pose_latency_ns;
    in.quality = quality;
    in.now_ns = now_ns;
    in.v_meas_mps = v_mps;
    in.w_meas_radps = w_radps;
    in.laser_base = scan;
    in.sonars = sonars;
    in.bumper = bumper;
    in.stall = stall;
    in.unlocalized_since_ns = unlocalized_since_ns;
    in.localizer_waiting_until_ns = localizer_waiting_until_ns;
    return in;
  }

  VelocityCommand cycle() {
    last = ctl.step(input());
    v_mps = last.v_mps;
    w_radps = last.w_radps;
    const double dt = static_cast<double>(dt_ns) * 1e-9;
    const double th_mid = T_map_base.th_rad + 0.5 * w_radps * dt;
    T_map_base.x_m += v_mps * dt * std::cos(th_mid);
    T_map_base.y_m += v_mps * dt * std::sin(th_mid);
    T_map_base.th_rad = wrap_angle(T_map_base.th_rad + w_radps * dt);
    now_ns += dt_ns;
    return last;
  }

  /// Cycles until the controller reports `state` with the robot at rest, at most max_cycles.
  int run_until_rest(ControllerState state, int max_cycles) {
    for (int i = 0; i < max_cycles; ++i) {
      cycle();
      if (last.state == state && last.v_mps == 0.0 && last.w_radps == 0.0) return i + 1;
    }
    return -1;
  }

  /// A straight wall of points (2 cm apart), map frame.
  void add_wall(const Vec2& a, const Vec2& b) {
    const int n = static_cast<int>(std::ceil((b - a).norm() / 0.02));
    for (int i = 0; i <= n; ++i) world.push_back(a + (b - a) * (static_cast<double>(i) / n));
  }
};

/// A P3DX-like ring of 16 sonars (8 front from +90 to -90 deg, 8 rear), all without echo.
inline std::vector<SonarReading> sonar_ring() {
  const double deg = std::numbers::pi / 180.0;
  const double front[8] = {90, 50, 30, 10, -10, -30, -50, -90};
  std::vector<SonarReading> s;
  for (int i = 0; i < 8; ++i) {
    const double a = front[i] * deg;
    s.push_back({0.05 + 0.12 * std::cos(a), 0.14 * std::sin(a), a, 5.0});
  }
  for (int i = 0; i < 8; ++i) {
    const double a = std::numbers::pi - front[i] * deg;
    s.push_back({-0.05 + 0.12 * std::cos(a), 0.14 * std::sin(a), a, 5.0});
  }
  return s;
}

}  // namespace splam::core::test
