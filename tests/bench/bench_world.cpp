// Ray casting speed on the shipped worlds: URG-04LX scans (682 beams, 5.6 m) from poses along each
// world's tour, so the rays see what the emulator's do. Also world loading and a coverage scan.
#include <benchmark/benchmark.h>

#include <cmath>
#include <numbers>
#include <string>
#include <vector>

#include "hil_mocks/world/free_space.hpp"
#include "hil_mocks/world/tour.hpp"
#include "hil_mocks/world/world.hpp"

namespace {

using splam::core::Pose2;
using splam::hil::World;
constexpr double kPi = std::numbers::pi;
constexpr int kBeams = 682;
constexpr double kAngleMin = -119.5 * kPi / 180, kStep = 239.0 * kPi / 180 / (kBeams - 1), kMaxRange = 5.6;

std::string config(const std::string& rel) { return std::string(SPLAM_SOURCE_DIR) + "/config/" + rel; }

std::vector<Pose2> poses_along(const std::string& tour_name, int count) {
  const auto tour = splam::hil::load_tour_file(config("tours/" + tour_name + ".json"));
  std::vector<Pose2> out;
  const double L = tour.length_m();
  for (int k = 0; k < count; ++k) {
    const double s = L * (k + 0.5) / count;
    const auto p = tour.point_at(s);
    out.push_back({p.x(), p.y(), tour.heading_at(s)});
  }
  return out;
}

void BM_ray_cast_scan(benchmark::State& state, const char* world_name, const char* tour_name) {
  const World w = World::load_file(config(std::string("worlds/") + world_name + ".json"));
  const auto poses = poses_along(tour_name, 997);
  std::size_t i = 0;
  double sink = 0.0;
  for (auto _ : state) {
    const Pose2& p = poses[i++ % poses.size()];
    for (int b = 0; b < kBeams; ++b)
      if (const auto h = w.ray_cast(p.translation(), p.th_rad + kAngleMin + b * kStep, kMaxRange)) sink += h->range_m;
    benchmark::DoNotOptimize(sink);
  }
  state.SetItemsProcessed(static_cast<std::int64_t>(state.iterations()) * kBeams);
  state.SetLabel("items = rays; one iteration = one 682-beam scan");
}
BENCHMARK_CAPTURE(BM_ray_cast_scan, corridors, "corridors", "corridors-tour")->Unit(benchmark::kMicrosecond);
BENCHMARK_CAPTURE(BM_ray_cast_scan, rotunda, "rotunda", "rotunda-tour")->Unit(benchmark::kMicrosecond);
BENCHMARK_CAPTURE(BM_ray_cast_scan, office, "office", "office-tour")->Unit(benchmark::kMicrosecond);

void BM_coverage_scan(benchmark::State& state) {
  const World w = World::load_file(config("worlds/corridors.json"));
  const auto fs = splam::hil::FreeSpace::compute(w);
  splam::hil::CoverageTracker cov(fs);
  const auto poses = poses_along("corridors-tour", 997);
  std::size_t i = 0;
  for (auto _ : state) {
    cov.add_scan(w, poses[i++ % poses.size()], kAngleMin, kStep, kBeams, kMaxRange);
    benchmark::DoNotOptimize(cov.covered_count());
  }
  state.SetItemsProcessed(static_cast<std::int64_t>(state.iterations()) * kBeams);
}
BENCHMARK(BM_coverage_scan)->Unit(benchmark::kMicrosecond);

void BM_load_corridors(benchmark::State& state) {
  for (auto _ : state) benchmark::DoNotOptimize(World::load_file(config("worlds/corridors.json")).segments().size());
}
BENCHMARK(BM_load_corridors)->Unit(benchmark::kMillisecond);

void BM_clearance(benchmark::State& state) {
  const World w = World::load_file(config("worlds/corridors.json"));
  const auto poses = poses_along("corridors-tour", 997);
  std::size_t i = 0;
  for (auto _ : state) benchmark::DoNotOptimize(w.clearance_m(poses[i++ % poses.size()].translation()));
}
BENCHMARK(BM_clearance);

}  // namespace

BENCHMARK_MAIN();
