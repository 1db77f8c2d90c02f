// The exploration planner's costs on a large building: one planning step (draws, validity against
// the other LSRs, localization-aware scoring cast against the feature map) with 2000 nodes in the
// tree, and the Safe Region lookup (SrtTree::covering_node) with 100 .. 4000 nodes. The building
// is a grid of 6 m x 5 m rooms joined by 1.2 m doors; the tree is grown by the explorer itself,
// driven by ray-cast URG-04LX scans (tests/core/planner/scan_maker.hpp) from a kinematic robot
// that executes every goal exactly. PlannerParams defaults throughout. Reports median and p99
// per call (custom counters, microseconds; wall clock and this thread's CPU time).
#include <benchmark/benchmark.h>
#include <time.h>

#include <algorithm>
#include <chrono>
#include <cmath>
#include <cstdio>
#include <memory>
#include <random>
#include <vector>

#include "core/map/feature_map.hpp"
#include "core/planner/srt_explorer.hpp"
#include "core/planner/srt_tree.hpp"
#include "tests/bench/bench_timing.hpp"
#include "tests/core/planner/scan_maker.hpp"

using namespace splam::core;
using splam::test::Wall;

namespace {

using splam::bench::report;
using splam::bench::thread_cpu_us;

constexpr double kRoomW_m = 6.0, kRoomH_m = 5.0, kDoor_m = 1.2;

/// A wall with a door in its middle: the two pieces either side.
void wall_with_door(std::vector<Wall>& w, const Vec2& a, const Vec2& b) {
  const Vec2 m = 0.5 * (a + b), d = (b - a).normalized();
  w.push_back({a, m - 0.5 * kDoor_m * d});
  w.push_back({m + 0.5 * kDoor_m * d, b});
}

/// nx x ny rooms; every wall between two rooms has a door, the outer walls none.
std::vector<Wall> building(int nx, int ny) {
  std::vector<Wall> w;
  const double W = nx * kRoomW_m, H = ny * kRoomH_m;
  for (int i = 0; i < nx; ++i) {
    w.push_back({{i * kRoomW_m, 0.0}, {(i + 1) * kRoomW_m, 0.0}});
    w.push_back({{i * kRoomW_m, H}, {(i + 1) * kRoomW_m, H}});
  }
  for (int j = 0; j < ny; ++j) {
    w.push_back({{0.0, j * kRoomH_m}, {0.0, (j + 1) * kRoomH_m}});
    w.push_back({{W, j * kRoomH_m}, {W, (j + 1) * kRoomH_m}});
  }
  for (int j = 1; j < ny; ++j)
    for (int i = 0; i < nx; ++i) wall_with_door(w, {i * kRoomW_m, j * kRoomH_m}, {(i + 1) * kRoomW_m, j * kRoomH_m});
  for (int i = 1; i < nx; ++i)
    for (int j = 0; j < ny; ++j) wall_with_door(w, {i * kRoomW_m, j * kRoomH_m}, {i * kRoomW_m, (j + 1) * kRoomH_m});
  return w;
}

double point_segment_m(const Vec2& p, const Vec2& a, const Vec2& b) {
  const Vec2 ab = b - a;
  const double t = std::clamp((p - a).dot(ab) / std::max(ab.squaredNorm(), 1e-18), 0.0, 1.0);
  return (a + t * ab - p).norm();
}

/// A scan of the building at T: cast against the walls within the laser's range only (casting
/// against all of a 600-room building would make the set-up, not the planner, the cost).
void scan_at(const std::vector<Wall>& all, const Pose2& T, std::vector<Wall>& local, LaserScan& s) {
  local.clear();
  for (const Wall& w : all)
    if (point_segment_m(T.translation(), w.a, w.b) < 5.7) local.push_back(w);
  splam::test::make_scan(local, T, s);
}

void add_walls(FeatureMap& map, const std::vector<Wall>& walls) {
  std::vector<Vec2> pts;
  for (const Wall& w : walls) {
    pts.clear();
    const int n = std::max(2, static_cast<int>(std::ceil((w.b - w.a).norm() / 0.05)) + 1);
    for (int i = 0; i < n; ++i) pts.push_back(w.a + (w.b - w.a) * (static_cast<double>(i) / (n - 1)));
    map.add_line(pts, 0);
  }
}

/// The explorer after growing its tree to `nodes` in a building large enough not to be explored
/// by then, with the building's map.
struct GrownTree {
  std::vector<Wall> walls;
  std::unique_ptr<FeatureMap> map = std::make_unique<FeatureMap>();
  std::unique_ptr<SrtExplorer> ex;
  Pose2 pose{};
  double setup_s = 0.0;

  explicit GrownTree(int nodes) {
    const auto t0 = std::chrono::steady_clock::now();
    walls = building(22, 22);
    add_walls(*map, walls);
    ex = std::make_unique<SrtExplorer>(PlannerParams{});
    pose = Pose2{0.5 * kRoomW_m, 0.5 * kRoomH_m, 0.0};
    ex->reset(1);
    auto scan = std::make_unique<LaserScan>();
    std::vector<Wall> local;
    // Until the tree holds `nodes` and a plan has just sent the robot from a finished node: the
    // state the benchmark repeats the step in.
    for (std::uint64_t k = 0; !(ex->tree().size() >= nodes && ex->state() == ExplorerState::kMoving) &&
                              ex->state() != ExplorerState::kFinished && k < 200000;
         ++k) {
      const MotionGoal& g = ex->goal();
      if (g.kind == MotionGoal::Kind::kSegment) {
        const Vec2 d = g.to - g.from;
        pose = Pose2{g.to.x(), g.to.y(), d.norm() > 1e-9 ? std::atan2(d.y(), d.x()) : pose.th_rad};
        ex->on_goal_result(true, pose);
      } else if (g.kind == MotionGoal::Kind::kTurn) {
        pose.th_rad = g.heading_rad;
        ex->on_goal_result(true, pose);
      }
      scan_at(walls, pose, local, *scan);
      ex->on_scan(*scan, pose, Pose2{}, k, 0.1 * static_cast<double>(k), *map);
    }
    setup_s = std::chrono::duration<double>(std::chrono::steady_clock::now() - t0).count();
  }
};

GrownTree& tree_2000() {
  static GrownTree g(2000);
  return g;
}

/// One planning step at the node the explorer is at (the real next step of a 2000-node
/// exploration), or round-robin over every node of the tree (most are interior: all draws fail).
void BM_PlanStep(benchmark::State& state) {
  const bool all_nodes = state.range(0) != 0;
  GrownTree& g = tree_2000();
  SrtExplorer& ex = *g.ex;
  const int n = ex.tree().size();
  std::vector<double> us, cpu;
  us.reserve(1 << 16);
  cpu.reserve(1 << 16);
  double draws = 0.0, valid = 0.0;
  int i = 0;
  for (auto _ : state) {
    const int from = all_nodes ? i % n : ex.current_node();
    ++i;
    const double c0 = thread_cpu_us();
    const auto t0 = std::chrono::steady_clock::now();
    benchmark::DoNotOptimize(ex.plan_candidates(from, *g.map));
    const auto t1 = std::chrono::steady_clock::now();
    cpu.push_back(thread_cpu_us() - c0);
    us.push_back(std::chrono::duration<double, std::micro>(t1 - t0).count());
    draws += ex.last_plan().draws;
    valid += ex.last_plan().valid;
  }
  report(state, us, cpu);
  state.counters["nodes"] = n;
  state.counters["map_features"] = g.map->size();
  state.counters["draws"] = draws / std::max(1, i);
  state.counters["valid"] = valid / std::max(1, i);
  state.counters["setup_s"] = g.setup_s;
}

/// A tree of `n` nodes at a fixed density (four per room, each perceived all round), in a
/// building just large enough: the tree grows by covering more of the building, as exploring does.
struct DenseTree {
  std::unique_ptr<SrtTree> tree;
  std::vector<Vec2> queries;

  explicit DenseTree(int n) {
    PlannerParams p;
    p.capacity = std::max(n, 1);
    tree = std::make_unique<SrtTree>(p);
    const int rooms = (n + 3) / 4;
    const int nx = static_cast<int>(std::ceil(std::sqrt(static_cast<double>(rooms))));
    const int ny = (rooms + nx - 1) / nx;
    const std::vector<Wall> walls = building(nx, ny);
    auto scan = std::make_unique<LaserScan>();
    std::vector<Wall> local;
    const Vec2 offsets[4] = {{1.8, 1.5}, {4.2, 1.5}, {4.2, 3.5}, {1.8, 3.5}};
    int parent = -1;
    for (int k = 0; k < n; ++k) {
      const int room = k / 4;
      const Vec2 c = Vec2((room % nx) * kRoomW_m, (room / nx) * kRoomH_m) + offsets[k % 4];
      const Pose2 T{c.x(), c.y(), 0.3 * (k % 7)};
      const int node = tree->begin_node(T, parent, static_cast<std::uint64_t>(k));
      scan_at(walls, T, local, *scan);
      tree->add_scan(node, *scan, T);
      const Pose2 turned{T.x_m, T.y_m, T.th_rad + 3.14159265358979};
      scan_at(walls, turned, local, *scan);
      tree->add_scan(node, *scan, turned);
      tree->finish_node(node);
      parent = node;
    }
    std::mt19937 rng(7);
    std::uniform_real_distribution<double> ux(0.0, nx * kRoomW_m), uy(0.0, ny * kRoomH_m);
    for (int i = 0; i < 4096; ++i) queries.emplace_back(ux(rng), uy(rng));
  }
};

DenseTree& dense_tree(int n) {
  static std::vector<std::pair<int, std::unique_ptr<DenseTree>>> cache;
  for (auto& [k, t] : cache)
    if (k == n) return *t;
  cache.emplace_back(n, std::make_unique<DenseTree>(n));
  return *cache.back().second;
}

void BM_CoveringNode(benchmark::State& state) {
  DenseTree& d = dense_tree(static_cast<int>(state.range(0)));
  const std::uint64_t probes0 = d.tree->index_probes();
  std::size_t i = 0;
  int hits = 0;
  for (auto _ : state) {
    const int c = d.tree->covering_node(d.queries[i++ & 4095]);
    hits += c >= 0 ? 1 : 0;
    benchmark::DoNotOptimize(c);
  }
  state.counters["nodes"] = d.tree->size();
  state.counters["probes_per_query"] =
      static_cast<double>(d.tree->index_probes() - probes0) / static_cast<double>(std::max<std::size_t>(1, i));
  state.counters["covered_share"] = static_cast<double>(hits) / static_cast<double>(std::max<std::size_t>(1, i));
}

/// The same question asked of every node in turn (no index): what the grid saves.
void BM_CoveringNodeLinear(benchmark::State& state) {
  DenseTree& d = dense_tree(static_cast<int>(state.range(0)));
  const int n = d.tree->size();
  std::size_t i = 0;
  for (auto _ : state) {
    const Vec2& q = d.queries[i++ & 4095];
    int c = -1;
    for (int k = 0; k < n && c < 0; ++k)
      if (d.tree->in_lsr(k, q)) c = k;
    benchmark::DoNotOptimize(c);
  }
  state.counters["nodes"] = n;
}

}  // namespace

BENCHMARK(BM_PlanStep)->ArgName("all_nodes")->Arg(0)->Arg(1)->Unit(benchmark::kMicrosecond);
BENCHMARK(BM_CoveringNode)->Arg(100)->Arg(1000)->Arg(4000)->Unit(benchmark::kNanosecond);
BENCHMARK(BM_CoveringNodeLinear)->Arg(100)->Arg(1000)->Arg(4000)->Unit(benchmark::kNanosecond);

BENCHMARK_MAIN();
