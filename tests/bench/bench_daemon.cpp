// The daemon's latency and replay speed, measured inside the process (summary.json):
//  - a --speed 1 run of 60 s on the simulated robot: the end-to-end latency from the last byte of
//    a scan read to the velocity command computed from it written to the P3DX's port (p50, p99),
//    and the per-scan pipeline (p99);
//  - --replay of that run's recording as fast as it goes: scans per second of wall time.
// Each runs build/bin/splamd once (Iterations(1)): the figures are the counters.
#include <benchmark/benchmark.h>
#include <unistd.h>

#include <chrono>
#include <cstdlib>
#include <filesystem>
#include <fstream>
#include <nlohmann/json.hpp>
#include <string>

namespace fs = std::filesystem;

namespace {

fs::path splamd() { return fs::read_symlink("/proc/self/exe").parent_path().parent_path() / "bin" / "splamd"; }
fs::path work_dir() { return fs::temp_directory_path() / ("splamd-bench-" + std::to_string(::getpid())); }

nlohmann::json run(const std::string& args, const fs::path& out) {
  const std::string cmd = splamd().string() + " " + args + " --quiet --out " + out.string() + " > " +
                          (out.string() + ".log") + " 2>&1";
  if (std::system(cmd.c_str()) != 0) return {};
  std::ifstream in(out / "summary.json");
  return nlohmann::json::parse(in);
}

void BM_SimSpeed1_60s(benchmark::State& state) {
  const fs::path d = work_dir();
  fs::create_directories(d);
  nlohmann::json s;
  for (auto _ : state) s = run("--sim --speed 1 --duration 60 --record " + (d / "run.splamrec").string(), d / "live");
  if (s.empty()) {
    state.SkipWithError("splamd --sim failed");
    return;
  }
  state.counters["e2e_p50_us"] = s["latency_e2e_us"]["p50"].get<double>();
  state.counters["e2e_p99_us"] = s["latency_e2e_us"]["p99"].get<double>();
  state.counters["e2e_max_us"] = s["latency_e2e_us"]["max"].get<double>();
  state.counters["scan_p99_us"] = s["latency_us"]["p99"].get<double>();
  state.counters["scans"] = s["scans"].get<double>();
}
BENCHMARK(BM_SimSpeed1_60s)->Iterations(1)->Unit(benchmark::kSecond)->UseRealTime();

void BM_Replay(benchmark::State& state) {
  const fs::path d = work_dir();
  const fs::path rec = d / "run.splamrec";
  if (!fs::exists(rec)) {
    state.SkipWithError("no recording (BM_SimSpeed1_60s makes it)");
    return;
  }
  nlohmann::json s;
  double wall_s = 0.0;
  for (auto _ : state) {
    fs::remove_all(d / "replay");
    const auto t0 = std::chrono::steady_clock::now();
    s = run("--replay " + rec.string(), d / "replay");
    wall_s = std::chrono::duration<double>(std::chrono::steady_clock::now() - t0).count();
  }
  if (s.empty()) {
    state.SkipWithError("splamd --replay failed");
    return;
  }
  state.counters["scans"] = s["scans"].get<double>();
  state.counters["scans_per_s"] = s["scans"].get<double>() / wall_s;
  fs::remove_all(d);
}
BENCHMARK(BM_Replay)->Iterations(1)->Unit(benchmark::kSecond)->UseRealTime();

}  // namespace

BENCHMARK_MAIN();
