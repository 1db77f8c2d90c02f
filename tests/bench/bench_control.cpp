// One control cycle (Controller::step: tracking, motion bounds, the safety filter over the laser
// and the sonars, the recovery machine) with a 682-beam URG-04LX scan of a room (240 deg) and the
// P3DX's 16 sonars. The bound: 50 us per cycle. Reports median and p99 per cycle (custom
// counters, microseconds), wall-clock and thread CPU time.
#include <benchmark/benchmark.h>
#include <time.h>

#include <algorithm>
#include <chrono>
#include <cmath>
#include <numbers>
#include <random>
#include <vector>

#include "core/control/controller.hpp"
#include "tests/bench/bench_timing.hpp"

using namespace splam::core;

namespace {

using splam::bench::report;
using splam::bench::thread_cpu_us;

// The returns of a 6 x 4 m room seen from (2, 1.5) facing +x, in the base frame, plus noise.
std::vector<Vec2> room_scan(std::mt19937& rng) {
  std::normal_distribution<double> noise(0.0, 0.01);
  std::vector<Vec2> pts;
  const double x0 = -2.0, x1 = 4.0, y0 = -1.5, y1 = 2.5;
  for (int i = 0; i < 682; ++i) {
    const double a = -2.0944 + i * (2.0 * std::numbers::pi / 1024.0);
    const double c = std::cos(a), s = std::sin(a);
    double r = 5.6;
    if (c > 1e-9) r = std::min(r, x1 / c);
    if (c < -1e-9) r = std::min(r, x0 / c);
    if (s > 1e-9) r = std::min(r, y1 / s);
    if (s < -1e-9) r = std::min(r, y0 / s);
    r += noise(rng);
    if (r < 5.6) pts.emplace_back(r * c, r * s);
  }
  return pts;
}

std::vector<SonarReading> sonars() {
  const double deg = std::numbers::pi / 180.0;
  const double front[8] = {90, 50, 30, 10, -10, -30, -50, -90};
  std::vector<SonarReading> s;
  for (int i = 0; i < 8; ++i) {
    const double a = front[i] * deg;
    s.push_back({0.05 + 0.12 * std::cos(a), 0.14 * std::sin(a), a, 1.0 + 0.1 * i});
  }
  for (int i = 0; i < 8; ++i) {
    const double a = std::numbers::pi - front[i] * deg;
    s.push_back({-0.05 + 0.12 * std::cos(a), 0.14 * std::sin(a), a, 1.5 + 0.1 * i});
  }
  return s;
}

void BM_ControlCycle(benchmark::State& state) {
  std::mt19937 rng(1);
  std::vector<std::vector<Vec2>> scans;
  for (int i = 0; i < 16; ++i) scans.push_back(room_scan(rng));
  const std::vector<SonarReading> sonar = sonars();
  Controller ctl{ControlParams{}};
  ctl.set_recovery_target({0.0, 0.0}, true);
  ctl.set_goal({{0.0, 0.0}, {3.0, 0.5}, true, 1.0});

  std::vector<double> us, cpu;
  us.reserve(1 << 20);
  cpu.reserve(1 << 20);
  Pose2 T{0.0, 0.0, 0.0};
  std::int64_t now_ns = 1'000'000'000;
  std::size_t i = 0;
  double v = 0.0, w = 0.0;
  for (auto _ : state) {
    // The robot drives to the goal and back to the start again and again (the pose integrates the
    // commands), the quality dropping now and then so that the recovery runs too.
    if (ctl.state() == ControllerState::kArrived || ctl.state() == ControllerState::kGaveUp) {
      T = Pose2{};
      ctl.cancel();
      ctl.set_goal({{0.0, 0.0}, {3.0, 0.5}, true, 1.0});
    }
    ControlInput in;
    in.T_map_base = T;
    in.pose_stamp_ns = now_ns - 20'000'000;
    in.quality = (i % 400) < 40 ? 0.05 : 0.8;
    in.now_ns = now_ns;
    in.v_meas_mps = v;
    in.w_meas_radps = w;
    in.laser_base = scans[i % scans.size()];
    in.sonars = sonar;
    const double c0 = thread_cpu_us();
    const auto t0 = std::chrono::steady_clock::now();
    const VelocityCommand cmd = ctl.step(in);
    const auto t1 = std::chrono::steady_clock::now();
    cpu.push_back(thread_cpu_us() - c0);
    benchmark::DoNotOptimize(cmd);
    us.push_back(std::chrono::duration<double, std::micro>(t1 - t0).count());
    v = cmd.v_mps;
    w = cmd.w_radps;
    T.x_m += v * 0.1 * std::cos(T.th_rad);
    T.y_m += v * 0.1 * std::sin(T.th_rad);
    T.th_rad = wrap_angle(T.th_rad + w * 0.1);
    now_ns += 100'000'000;
    ++i;
  }
  report(state, us, cpu);
  state.counters["laser_points"] = static_cast<double>(scans[0].size());
  state.counters["sonars"] = static_cast<double>(sonar.size());
}

}  // namespace

BENCHMARK(BM_ControlCycle)->Unit(benchmark::kMicrosecond);
BENCHMARK_MAIN();
