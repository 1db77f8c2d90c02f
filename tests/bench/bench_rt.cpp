// Real-time primitives: ring throughput between two threads, mailbox read/write cost, and the
// CyclicThread's wake-up latency and period jitter at 1 kHz.
#include <benchmark/benchmark.h>

#include <atomic>
#include <cstdint>
#include <thread>

#include "rt/cyclic_thread.hpp"
#include "rt/log_ring.hpp"
#include "rt/mailbox.hpp"
#include "rt/mpsc_ring.hpp"
#include "rt/spsc_ring.hpp"

using namespace splam::rt;

namespace {

// items/s moved from a producer thread to this (consumer) thread through an SpscRing.
void BM_SpscRingTwoThreads(benchmark::State& state) {
  static SpscRing<std::uint64_t, 4096> ring;
  constexpr std::uint64_t kBatch = 1'000'000;
  std::uint64_t total = 0;
  for (auto _ : state) {
    std::thread producer([] {
      for (std::uint64_t i = 0; i < kBatch;)
        if (ring.try_push(i)) ++i; else std::this_thread::yield();
    });
    std::uint64_t got = 0, v = 0, sum = 0;
    while (got < kBatch) {
      if (ring.try_pop(v)) { ++got; sum += v; } else std::this_thread::yield();
    }
    producer.join();
    benchmark::DoNotOptimize(sum);
    total += got;
  }
  state.SetItemsProcessed(static_cast<std::int64_t>(total));
}
BENCHMARK(BM_SpscRingTwoThreads)->Unit(benchmark::kMillisecond)->UseRealTime();

void BM_MpscRingTwoThreads(benchmark::State& state) {
  static MpscRing<std::uint64_t> ring(4096);
  constexpr std::uint64_t kBatch = 1'000'000;
  std::uint64_t total = 0;
  for (auto _ : state) {
    std::thread producer([] {
      for (std::uint64_t i = 0; i < kBatch;)
        if (ring.try_push(i)) ++i; else std::this_thread::yield();
    });
    std::uint64_t got = 0, v = 0;
    while (got < kBatch) {
      if (ring.try_pop(v)) ++got; else std::this_thread::yield();
    }
    producer.join();
    total += got;
  }
  state.SetItemsProcessed(static_cast<std::int64_t>(total));
}
BENCHMARK(BM_MpscRingTwoThreads)->Unit(benchmark::kMillisecond)->UseRealTime();

struct Pose { double x, y, th; std::int64_t stamp_ns; };

void BM_MailboxWriteRead(benchmark::State& state) {
  Mailbox<Pose> box;
  Pose p{1, 2, 3, 0}, out{};
  for (auto _ : state) {
    ++p.stamp_ns;
    box.write(p);
    box.read_latest(out);
    benchmark::DoNotOptimize(out);
  }
  state.SetItemsProcessed(state.iterations());
}
BENCHMARK(BM_MailboxWriteRead);

void BM_LogRingPush(benchmark::State& state) {
  MonotonicClock clock;
  LogRing ring(clock, 1 << 16);
  LogEvent e;
  for (auto _ : state) {
    ring.push(LogLevel::kInfo, 1, "bench", "tick", {1.0, 2.0});
    ring.try_pop(e);
  }
  state.SetItemsProcessed(state.iterations());
}
BENCHMARK(BM_LogRingPush);

// One iteration = 2 s of a 1 kHz CyclicThread; the counters are the figures to note.
void BM_CyclicThread1kHzJitter(benchmark::State& state) {
  CyclicStats s;
  for (auto _ : state) {
    CyclicThread t;
    CyclicConfig cfg;
    cfg.name = "bench-1khz";
    cfg.period_ns = kNsPerMs;
    cfg.rt.priority = static_cast<int>(state.range(0));
    std::string err;
    if (!t.start(cfg, [](const CycleInfo& c) {
          return c.cycle + 1 >= 2000 ? CycleAction::kStop : CycleAction::kContinue;
        }, &err)) {
      state.SkipWithError(err.c_str());
      return;
    }
    t.join();
    s = t.stats();
  }
  state.counters["cycles"] = static_cast<double>(s.cycles);
  state.counters["overruns"] = static_cast<double>(s.overruns);
  state.counters["lat_p50_us"] = static_cast<double>(s.latency_p50_ns) / 1e3;
  state.counters["lat_p99_us"] = static_cast<double>(s.latency_p99_ns) / 1e3;
  state.counters["lat_max_us"] = static_cast<double>(s.latency_max_ns) / 1e3;
  state.counters["jit_p50_us"] = static_cast<double>(s.jitter_p50_ns) / 1e3;
  state.counters["jit_p99_us"] = static_cast<double>(s.jitter_p99_ns) / 1e3;
  state.counters["jit_max_us"] = static_cast<double>(s.jitter_max_ns) / 1e3;
}
// Arg: SCHED_FIFO priority (0 = normal scheduling; 80 needs root, else runs unprivileged).
BENCHMARK(BM_CyclicThread1kHzJitter)->Arg(0)->Arg(80)->Iterations(1)->Unit(benchmark::kMillisecond)->UseRealTime();

}  // namespace

BENCHMARK_MAIN();
