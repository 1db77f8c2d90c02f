// The global matcher (core/relocalization) against the full map of a real building: the map is
// built from the log's corrected poses (gmapping-corrected, process_known_pose, config/carmen.toml),
// then every 10th scan of the log is matched against the whole map with no estimate. Reports the
// median and p99 per match (issue 18: at most 200 ms median, 500 ms p99) and, as counters, how
// often the answer was accepted at the log's pose (within 0.1 m and 2 deg), ambiguous, not found,
// or accepted elsewhere. Skipped (no benchmark registered) where the shared data is absent.
#include <benchmark/benchmark.h>

#include <chrono>
#include <cmath>
#include <cstdio>
#include <cstdlib>
#include <filesystem>
#include <memory>
#include <string>
#include <vector>

#include "core/features/feature_extractor.hpp"
#include "core/localization/localizer.hpp"
#include "core/relocalization/global_matcher.hpp"
#include "firmware_host/config/config.hpp"
#include "firmware_host/io/carmen_log.hpp"
#include "tests/bench/bench_timing.hpp"

using namespace splam::core;

namespace {

std::filesystem::path shared_data() {
  if (const char* p = std::getenv("SPLAM_SHARED_DATA")) return p;
  return std::filesystem::path(SPLAM_SOURCE_DIR) / "../shared/data";
}

struct LogMap {
  std::unique_ptr<Localizer> loc;
  std::vector<LaserScan> scans;  // every 10th scan
  std::vector<Pose2> poses;      // its corrected pose
  FeatureParams features;
};

// The laser pose is the base here (mount identity): the map and the matcher share the frame.
LogMap build(const std::filesystem::path& log) {
  splam::host::SplamConfig cfg = splam::host::load_config(std::string(SPLAM_SOURCE_DIR) + "/config/carmen.toml");
  cfg.localization.T_base_laser = Pose2{};
  LogMap m;
  m.features = cfg.features;
  m.loc = std::make_unique<Localizer>(cfg.features, cfg.localization, cfg.map);
  splam::host::io::CarmenReader reader(cfg.carmen);
  if (!reader.open(log)) return m;
  auto rec = std::make_unique<splam::host::io::CarmenRecord>();
  std::uint64_t n = 0;
  while (reader.next(*rec)) {
    if (rec->kind != splam::host::io::CarmenKind::kFlaser && rec->kind != splam::host::io::CarmenKind::kRobotLaser) continue;
    m.loc->process_known_pose(rec->scan, rec->pose);
    if (n++ % 10 == 0) {
      m.scans.push_back(rec->scan);
      m.poses.push_back(rec->pose);
    }
  }
  return m;
}

void bench_log(benchmark::State& state, const std::filesystem::path& log) {
  static std::unique_ptr<LogMap> cache;
  static std::filesystem::path cached;
  if (!cache || cached != log) {
    cache = std::make_unique<LogMap>(build(log));
    cached = log;
  }
  LogMap& m = *cache;
  GlobalMatcherParams gp;
  // Overrides for studies (unset: the defaults).
  auto env = [](const char* name, double& v) {
    if (const char* e = std::getenv(name)) v = std::atof(e);
  };
  env("SPLAM_RELOC_EXTENT_M", gp.extent_tolerance_m);
  env("SPLAM_RELOC_END_M", gp.end_tolerance_m);
  env("SPLAM_RELOC_ACCEPT_FIT", gp.accept_fit);
  env("SPLAM_RELOC_MIN_LINE_M", gp.index.min_line_length_m);
  env("SPLAM_RELOC_GATE_M", gp.index.gate_m);
  env("SPLAM_RELOC_END_WEIGHT", gp.end_vote_weight);
  env("SPLAM_RELOC_VOTE_M", gp.vote_cell_m);
  env("SPLAM_RELOC_VOTE_RAD", gp.vote_cell_rad);
  double cands = gp.max_candidates, refine = gp.refine_count;
  env("SPLAM_RELOC_CANDIDATES", cands);
  env("SPLAM_RELOC_REFINE", refine);
  gp.max_candidates = static_cast<int>(cands);
  gp.refine_count = static_cast<int>(refine);
  GlobalMatcher gm(gp);
  gm.sync(m.loc->map());
  FeatureExtractor fx(m.features);
  auto fs = std::make_unique<FeatureSet>();
  std::vector<double> wall, cpu;
  int accepted_right = 0, accepted_wrong = 0, ambiguous = 0, ambiguous_truth = 0, not_found = 0;
  for (auto _ : state) {
    wall.clear();
    cpu.clear();
    accepted_right = accepted_wrong = ambiguous = ambiguous_truth = not_found = 0;
    for (std::size_t i = 0; i < m.scans.size(); ++i) {
      fx.extract(m.scans[i], *fs);
      const auto t0 = std::chrono::steady_clock::now();
      const double c0 = splam::bench::thread_cpu_us();
      const GlobalMatchResult r = gm.match(*fs);
      cpu.push_back(splam::bench::thread_cpu_us() - c0);
      wall.push_back(std::chrono::duration<double, std::micro>(std::chrono::steady_clock::now() - t0).count());
      auto right = [&](const Pose2& T) {
        return std::hypot(T.x_m - m.poses[i].x_m, T.y_m - m.poses[i].y_m) <= 0.1 &&
               std::abs(wrap_angle(T.th_rad - m.poses[i].th_rad)) <= 2.0 * 3.14159265358979 / 180.0;
      };
      if (std::getenv("SPLAM_RELOC_VERBOSE")) {
        bool among = false;
        for (const auto& h : gm.hypotheses()) among = among || right(h.T_map_base);
        std::printf("%zu %s best %.3f runner %.3f truth %.3f (refined %.3f) among %d/%d lines %d ends %d pairs %d matches %d+%d\n", i,
                    reloc_status_name(r.status), r.best.fit, r.runner_up.fit, gm.score(m.poses[i]).fit,
                    gm.score(gm.refine(m.poses[i])).fit, among ? 1 : 0, r.hypotheses, r.observed_lines, r.observed_ends,
                    r.observed_pairs, r.pair_matches, r.end_matches);
      }
      if (r.status == RelocStatus::kAccepted) (right(r.best.T_map_base) ? accepted_right : accepted_wrong)++;
      else if (r.status == RelocStatus::kAmbiguous) {
        ++ambiguous;
        bool among = false;
        for (const auto& h : gm.hypotheses()) among = among || right(h.T_map_base);
        ambiguous_truth += among ? 1 : 0;
      } else {
        ++not_found;
      }
    }
  }
  splam::bench::report(state, wall, cpu);
  const double n = static_cast<double>(m.scans.size());
  state.counters["scans"] = n;
  state.counters["map_features"] = m.loc->map().size();
  state.counters["map_lines_indexed"] = gm.index().line_count();
  state.counters["pair_entries"] = static_cast<double>(gm.index().pair_entries());
  state.counters["accepted_right"] = accepted_right / n;
  state.counters["accepted_wrong"] = accepted_wrong / n;
  state.counters["ambiguous"] = ambiguous / n;
  state.counters["ambiguous_with_truth"] = ambiguous_truth / n;
  state.counters["not_found"] = not_found / n;
}

const int kRegistered = [] {
  for (const char* name : {"aces", "freiburg-079"}) {
    if (const char* only = std::getenv("SPLAM_RELOC_LOG"); only && std::string(only) != name) continue;
    const auto log = shared_data() / "carmen/gmapping-corrected" / (std::string(name) + "-corrected.log.gz");
    if (!std::filesystem::exists(log)) {
      std::fprintf(stderr, "bench-global-matcher: %s absent, skipped\n", log.c_str());
      continue;
    }
    benchmark::RegisterBenchmark((std::string("global_matcher/") + name).c_str(),
                                 [log](benchmark::State& s) { bench_log(s, log); })
        ->Iterations(1)
        ->Unit(benchmark::kMillisecond);
  }
  return 0;
}();

}  // namespace

BENCHMARK_MAIN();
