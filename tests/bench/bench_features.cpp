// Feature extraction of a full 682-beam URG-04LX scan, the whole path from ranges to points to
// features (FeatureExtractor::extract; targets: median <= 150 us, p99 <= 400 us). Scans are ray
// cast in the project's worlds (config/worlds) from free poses, with 1% range noise; each
// iteration extracts the next of 64. Counters: median_us, p99_us, max_us in wall time; cpu_* in
// thread CPU time (without the time other processes took the core); dearest_scan_us, the fastest
// run of the costliest scan.
#include <benchmark/benchmark.h>

#include <algorithm>
#include <chrono>
#include <cstdlib>
#include <filesystem>
#include <memory>
#include <random>
#include <ctime>
#include <vector>

#include "core/features/feature_extractor.hpp"
#include "hil_mocks/world/world.hpp"

namespace {

using namespace splam::core;

std::vector<std::unique_ptr<LaserScan>> make_scans(int count) {
  std::vector<std::unique_ptr<LaserScan>> out;
  std::mt19937 rng(42);
  std::normal_distribution<double> N(0.0, 1.0);
  const std::filesystem::path dir = std::filesystem::path(SPLAM_SOURCE_DIR) / "config" / "worlds";
  std::vector<splam::hil::World> worlds;
  for (const auto& e : std::filesystem::directory_iterator(dir))
    if (e.path().extension() == ".json") worlds.push_back(splam::hil::World::load_file(e.path()));
  std::sort(worlds.begin(), worlds.end(), [](const auto& a, const auto& b) { return a.name() < b.name(); });
  for (int i = 0; out.size() < static_cast<std::size_t>(count) && i < 100 * count; ++i) {
    const auto& w = worlds[static_cast<std::size_t>(i) % worlds.size()];
    std::uniform_real_distribution<double> X(w.bounds().min.x(), w.bounds().max.x());
    std::uniform_real_distribution<double> Y(w.bounds().min.y(), w.bounds().max.y());
    const Vec2 p(X(rng), Y(rng));
    if (w.clearance_m(p) < 0.4) continue;
    auto scan = std::make_unique<LaserScan>();
    scan->geometry.angle_step_rad = 2 * 3.14159265358979323846 / 1024;
    scan->geometry.angle_min_rad = (44 - 384) * scan->geometry.angle_step_rad;
    scan->geometry.range_min_m = 0.02;
    scan->geometry.range_max_m = 5.6;
    scan->beam_count = 682;
    const double th = std::uniform_real_distribution<double>(-3.14, 3.14)(rng);
    int hits = 0;
    for (int b = 0; b < 682; ++b) {
      const auto h = w.ray_cast(p, th + scan->geometry.angle(b), 5.6);
      if (h) {
        scan->range_m[b] = static_cast<float>(h->range_m * (1.0 + 0.01 * N(rng)));
        scan->code[b] = kBeamValid;
        ++hits;
      } else {
        scan->range_m[b] = 0.0f;
        scan->code[b] = kBeamNoReturn;
      }
    }
    if (hits < 400) continue;  // a full scan: most beams see a wall
    scan->sequence = out.size();
    out.push_back(std::move(scan));
  }
  return out;
}

void BM_ExtractFullScan(benchmark::State& state) {
  static const auto scans = make_scans(64);
  FeatureExtractor fx;
  auto fs = std::make_unique<FeatureSet>();
  std::vector<double> us, cpu_us;
  auto cpu_now = [] {
    timespec ts;
    clock_gettime(CLOCK_THREAD_CPUTIME_ID, &ts);
    return ts.tv_sec * 1e6 + ts.tv_nsec * 1e-3;
  };
  std::size_t i = 0;
  long features = 0;
  // SPLAM_BENCH_SCAN=k extracts scan k only (for a profiler).
  const int only = std::getenv("SPLAM_BENCH_SCAN") ? std::atoi(std::getenv("SPLAM_BENCH_SCAN")) : -1;
  std::vector<double> scan_min_us(scans.size(), 1e300);  // each scan's fastest run: its own cost
  for (auto _ : state) {
    const double c0 = cpu_now();
    const auto t0 = std::chrono::steady_clock::now();
    fx.extract(*scans[only >= 0 ? static_cast<std::size_t>(only) : i % scans.size()], *fs);
    const auto t1 = std::chrono::steady_clock::now();
    cpu_us.push_back(cpu_now() - c0);
    benchmark::DoNotOptimize(fs->count);
    features += fs->count;
    us.push_back(std::chrono::duration<double, std::micro>(t1 - t0).count());
    scan_min_us[i % scans.size()] = std::min(scan_min_us[i % scans.size()], us.back());
    ++i;
  }
  std::sort(us.begin(), us.end());
  if (!us.empty()) {
    state.counters["median_us"] = us[us.size() / 2];
    state.counters["p99_us"] = us[std::min(us.size() - 1, us.size() * 99 / 100)];
    state.counters["max_us"] = us.back();
    // Thread CPU time: the same figures without the time other processes took the core.
    std::sort(cpu_us.begin(), cpu_us.end());
    state.counters["cpu_median_us"] = cpu_us[cpu_us.size() / 2];
    state.counters["cpu_p99_us"] = cpu_us[std::min(cpu_us.size() - 1, cpu_us.size() * 99 / 100)];
    // The dearest scan's own cost: a p99 near it comes from the scans, not from interruptions.
    if (i >= scans.size()) {
      const auto dear = std::max_element(scan_min_us.begin(), scan_min_us.end());
      state.counters["dearest_scan_us"] = *dear;
      state.counters["dearest_scan"] = static_cast<double>(dear - scan_min_us.begin());
    }
    state.counters["features_per_scan"] = static_cast<double>(features) / static_cast<double>(us.size());
  }
}
BENCHMARK(BM_ExtractFullScan)->Unit(benchmark::kMicrosecond);

}  // namespace

BENCHMARK_MAIN();
