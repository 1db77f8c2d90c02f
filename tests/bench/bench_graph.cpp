// The pose graph's solve (PoseGraph::optimize, GraphMapperParams::iterations = 10), which the
// daemon runs on its graph thread while scans go on: whether it finishes within a scan period
// (100 ms) decides at which scan the robot applies a correction ([graph] apply_after_scans models
// that under --sim). The graph: a robot driving laps of a 20 m x 10 m block, a node every 0.5 m
// (GraphMapperParams defaults), odometry-like noise on the chain, and on every lap after the
// first an edge from each node to the node of the first lap at the same place, as submap matches
// make. 250 to 4000 nodes (corridors: about 700 at the end of its exploration).
#include <benchmark/benchmark.h>

#include <chrono>
#include <cmath>
#include <random>
#include <vector>

#include "core/map/pose_graph.hpp"
#include "tests/bench/bench_timing.hpp"

using namespace splam::core;

namespace {

PoseGraph laps_graph(int nodes) {
  PoseGraph g(nodes, 4 * nodes);
  std::mt19937 rng(7);
  std::normal_distribution<double> n(0.0, 1.0);
  const double perimeter_m = 60.0, step_m = 0.5;
  const int per_lap = static_cast<int>(perimeter_m / step_m);
  const auto truth = [&](int i) {
    double s = std::fmod(i * step_m, perimeter_m);
    if (s < 20) return Pose2{s, 0, 0};
    if (s < 30) return Pose2{20, s - 20, M_PI / 2};
    if (s < 50) return Pose2{20 - (s - 30), 10, M_PI};
    return Pose2{0, 10 - (s - 50), -M_PI / 2};
  };
  Pose2 est = truth(0);
  g.add_node(est);
  const Eigen::Matrix3d W_motion = Eigen::Vector3d(2500, 2500, 10000).asDiagonal();
  const Eigen::Matrix3d W_loop = Eigen::Vector3d(400, 400, 2500).asDiagonal();
  for (int i = 1; i < nodes; ++i) {
    const Pose2 d = between(truth(i - 1), truth(i));
    const Pose2 d_noisy{d.x_m * 1.01 + 0.01 * n(rng), 0.01 * n(rng), d.th_rad + 0.005 + 0.005 * n(rng)};
    est = est * d_noisy;
    g.add_node(est);
    g.add_edge(i - 1, i, d_noisy, W_motion);
    if (i >= per_lap) {
      const int j = i % per_lap;
      g.add_edge(j, i, between(truth(j), truth(i)), W_loop);
    }
  }
  return g;
}

void BM_PoseGraphSolve(benchmark::State& state) {
  const PoseGraph g0 = laps_graph(static_cast<int>(state.range(0)));
  std::vector<double> wall, cpu;
  for (auto _ : state) {
    PoseGraph g = g0;
    const auto t0 = std::chrono::steady_clock::now();
    const double c0 = splam::bench::thread_cpu_us();
    const PoseGraphStats st = g.optimize(10);
    cpu.push_back(splam::bench::thread_cpu_us() - c0);
    wall.push_back(std::chrono::duration<double, std::micro>(std::chrono::steady_clock::now() - t0).count());
    benchmark::DoNotOptimize(st);
    if (!st.solved) state.SkipWithError("not solved");
  }
  splam::bench::report(state, wall, cpu);
}
BENCHMARK(BM_PoseGraphSolve)->Arg(250)->Arg(1000)->Arg(4000)->Unit(benchmark::kMillisecond);

}  // namespace

BENCHMARK_MAIN();
