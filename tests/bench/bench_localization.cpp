// The whole per-scan pipeline (features, association, pose, map update) on a 682-beam URG-04LX
// scan, against maps of 100 .. 10 000 features. The map is a large synthetic floor of rooms (walls
// as line features) the robot sees only a small part of, as a real building's map; the scan is
// ray cast in a room of it. Reports median and p99 per scan (custom counters, microseconds). The
// pipeline runs with the P3DX's settings (config/splamd.toml: features, localization, map), as
// the daemon does; localize-only with the built-in ones.
#include <benchmark/benchmark.h>
#include <time.h>

#include <algorithm>
#include <chrono>
#include <cmath>
#include <memory>
#include <random>
#include <string>
#include <vector>

#include "core/localization/localizer.hpp"
#include "firmware_host/config/config.hpp"
#include "hil_mocks/world/world.hpp"
#include "tests/bench/bench_timing.hpp"

using namespace splam::core;

namespace {

using splam::bench::report;
using splam::bench::thread_cpu_us;

// The robot's configuration, read once (the laser at the base centre: the scans here are ray cast
// from the pose itself; the mount does not change the cost).
const splam::host::SplamConfig& robot_config() {
  static const splam::host::SplamConfig c = [] {
    splam::host::SplamConfig cfg = splam::host::load_config(std::string(SPLAM_SOURCE_DIR) + "/config/splamd.toml");
    cfg.localization.T_base_laser = Pose2{};
    return cfg;
  }();
  return c;
}

// One room with furniture, in the world frame, where the scans are taken.
const char* kRoomWorld = R"({"format": "splam-world/1", "name": "bench-room", "start": {"x": 3, "y": 2.5, "theta": 0},
  "walls": [
    {"type": "polyline", "points": [[0, 0], [7, 0], [7, 5], [4.2, 5], [4.2, 6.5], [3.2, 6.5], [3.2, 5], [0, 5]], "closed": true},
    {"type": "segment", "from": [1.0, 1.0], "to": [2.2, 1.4]},
    {"type": "polyline", "points": [[5.0, 3.2], [6.0, 3.2], [6.0, 4.2]]},
    {"type": "circle", "center": [5.2, 1.2], "radius": 0.3},
    {"type": "arc", "center": [0.0, 5.0], "radius": 1.2, "start_deg": 270, "end_deg": 360}
  ]})";

LaserScan make_scan(const splam::hil::World& world, const Pose2& T, std::mt19937& rng) {
  LaserScan scan;
  scan.geometry.angle_min_rad = -2.0944;
  scan.geometry.angle_step_rad = 2.0 * 3.14159265358979 / 1024.0;
  scan.geometry.range_min_m = 0.02;
  scan.geometry.range_max_m = 5.6;
  scan.beam_count = 682;
  std::normal_distribution<double> noise(0.0, 0.01);
  for (std::size_t i = 0; i < scan.beam_count; ++i) {
    const auto hit = world.ray_cast(T.translation(), T.th_rad + scan.geometry.angle(i), 5.6);
    if (!hit) {
      scan.code[i] = kBeamNoReturn;
      continue;
    }
    scan.range_m[i] = static_cast<float>(hit->range_m + noise(rng));
    scan.code[i] = kBeamValid;
  }
  return scan;
}

// Fills the map with `count` features: rooms of four walls on a grid far from the bench room.
void fill_map(FeatureMap& map, int count, std::mt19937& rng) {
  std::uniform_real_distribution<double> jitter(-0.2, 0.2);
  std::vector<Vec2> pts(20);
  int made = 0;
  for (int k = 0; made < count; ++k) {
    const int gx = k % 60, gy = k / 60;
    const Vec2 o(20.0 + 6.0 * gx, -200.0 + 6.0 * gy);
    const Vec2 c[4] = {o, o + Vec2(5.0 + jitter(rng), 0), o + Vec2(5.0, 5.0 + jitter(rng)), o + Vec2(0, 5.0)};
    for (int w = 0; w < 4 && made < count; ++w) {
      const Vec2 a = c[w], b = c[(w + 1) % 4];
      for (int i = 0; i < 20; ++i) pts[static_cast<std::size_t>(i)] = a + (b - a) * (0.05 + 0.9 * i / 19.0);
      if (map.add_line(pts, 0) >= 0) ++made;
    }
  }
}

void BM_PerScanPipeline(benchmark::State& state) {
  const int features = static_cast<int>(state.range(0));
  static const splam::hil::World world = splam::hil::World::load_string(kRoomWorld, "bench-room");
  std::mt19937 rng(1);
  // A short drive in the room (poses and scans made beforehand).
  std::vector<Pose2> poses;
  std::vector<std::unique_ptr<LaserScan>> scans;
  for (int i = 0; i < 60; ++i) {
    const double s = i / 60.0;
    const Pose2 T{1.8 + 3.0 * s, 2.3 + 0.6 * std::sin(6.28 * s), 0.4 * std::sin(6.28 * s)};
    poses.push_back(T);
    scans.push_back(std::make_unique<LaserScan>(make_scan(world, T, rng)));
  }
  const splam::host::SplamConfig& cfg = robot_config();
  MapParams mp = cfg.map;
  mp.capacity = std::max(mp.capacity, features + 1000);
  Localizer loc(cfg.features, cfg.localization, mp);
  loc.reset(poses[0]);
  fill_map(loc.mutable_map(), features, rng);
  std::normal_distribution<double> odo_noise(0.0, 0.01);
  // Warm up: map the room once.
  for (std::size_t i = 0; i < scans.size(); ++i) loc.process(*scans[i], poses[i]);
  std::vector<double> us, cpu;
  us.reserve(1 << 16);
  cpu.reserve(1 << 16);
  std::size_t i = 0;
  for (auto _ : state) {
    // Drive the loop again and again (odometry = truth + noise: the map is already consistent).
    const std::size_t k = i % scans.size();
    Pose2 odo = poses[k];
    odo.x_m += odo_noise(rng);
    odo.y_m += odo_noise(rng);
    const double c0 = thread_cpu_us();
    const auto t0 = std::chrono::steady_clock::now();
    const LocalizationResult r = loc.process(*scans[k], odo);
    const auto t1 = std::chrono::steady_clock::now();
    cpu.push_back(thread_cpu_us() - c0);
    benchmark::DoNotOptimize(r);
    us.push_back(std::chrono::duration<double, std::micro>(t1 - t0).count());
    ++i;
  }
  report(state, us, cpu);
  state.counters["map_features"] = loc.map().size();
  state.counters["observed"] = loc.last_result().observed;
}

// Localization and map update alone, on features extracted once (isolates this layer's cost).
void BM_LocalizeOnly(benchmark::State& state) {
  const int features = static_cast<int>(state.range(0));
  static const splam::hil::World world = splam::hil::World::load_string(kRoomWorld, "bench-room");
  std::mt19937 rng(2);
  FeatureExtractor fx{FeatureParams{}};
  std::vector<Pose2> poses;
  std::vector<std::unique_ptr<FeatureSet>> sets;
  for (int i = 0; i < 60; ++i) {
    const double s = i / 60.0;
    const Pose2 T{1.8 + 3.0 * s, 2.3 + 0.6 * std::sin(6.28 * s), 0.4 * std::sin(6.28 * s)};
    poses.push_back(T);
    sets.push_back(std::make_unique<FeatureSet>());
    fx.extract(make_scan(world, T, rng), *sets.back());
  }
  MapParams mp;
  mp.capacity = std::max(20000, features + 1000);
  Localizer loc(FeatureParams{}, LocalizerParams{}, mp);
  loc.reset(poses[0]);
  fill_map(loc.mutable_map(), features, rng);
  for (std::size_t i = 0; i < sets.size(); ++i) loc.process_features(*sets[i], poses[i]);
  std::vector<double> us, cpu;
  us.reserve(1 << 16);
  cpu.reserve(1 << 16);
  std::size_t i = 0;
  for (auto _ : state) {
    const std::size_t k = i % sets.size();
    const double c0 = thread_cpu_us();
    const auto t0 = std::chrono::steady_clock::now();
    const LocalizationResult r = loc.process_features(*sets[k], poses[k]);
    const auto t1 = std::chrono::steady_clock::now();
    cpu.push_back(thread_cpu_us() - c0);
    benchmark::DoNotOptimize(r);
    us.push_back(std::chrono::duration<double, std::micro>(t1 - t0).count());
    ++i;
  }
  report(state, us, cpu);
  state.counters["map_features"] = loc.map().size();
}

}  // namespace

BENCHMARK(BM_PerScanPipeline)->Arg(100)->Arg(5000)->Arg(10000)->Unit(benchmark::kMicrosecond);
BENCHMARK(BM_LocalizeOnly)->Arg(100)->Arg(5000)->Arg(10000)->Unit(benchmark::kMicrosecond);

BENCHMARK_MAIN();
