#pragma once
// What the per-call benchmarks share: this thread's CPU clock, and the median and p99 of the
// per-call times reported as counters (wall clock and CPU time both: on a shared, loaded machine
// the wall-clock p99 measures the other processes).
#include <benchmark/benchmark.h>
#include <time.h>

#include <algorithm>
#include <cstddef>
#include <vector>

namespace splam::bench {

inline double thread_cpu_us() {
  timespec ts{};
  clock_gettime(CLOCK_THREAD_CPUTIME_ID, &ts);
  return ts.tv_sec * 1e6 + ts.tv_nsec * 1e-3;
}

/// Sorts the samples (microseconds) and sets median_us, p99_us, cpu_median_us and cpu_p99_us.
inline void report(benchmark::State& state, std::vector<double>& wall, std::vector<double>& cpu) {
  std::sort(wall.begin(), wall.end());
  std::sort(cpu.begin(), cpu.end());
  const auto p = [](const std::vector<double>& v, double q) {
    return v[std::min(v.size() - 1, static_cast<std::size_t>(q * static_cast<double>(v.size())))];
  };
  state.counters["median_us"] = p(wall, 0.5);
  state.counters["p99_us"] = p(wall, 0.99);
  state.counters["cpu_median_us"] = p(cpu, 0.5);
  state.counters["cpu_p99_us"] = p(cpu, 0.99);
}

}  // namespace splam::bench
