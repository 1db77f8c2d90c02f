#include <atomic>
#include <catch2/catch.hpp>
#include <chrono>
#include <thread>
#include <vector>

#include "rt/alloc_counter.hpp"
#include "rt/cyclic_thread.hpp"

using namespace splam::rt;

TEST_CASE("jitter histogram: quantiles and max", "[rt]") {
  JitterHistogram h;
  CHECK(h.quantile_ns(0.99) == 0);
  for (int i = 0; i < 98; ++i) h.record(10'500);  // 10.5 us -> bin [10, 11) us
  h.record(500'000);                              // 500 us
  h.record(20'000'000);                           // 20 ms, coarse bins
  CHECK(h.count() == 100);
  CHECK(h.quantile_ns(0.5) == 11'000);
  CHECK(h.quantile_ns(0.98) == 11'000);
  CHECK(h.quantile_ns(0.99) == 501'000);
  CHECK(h.quantile_ns(1.0) == 20'000'000);  // capped at the exact max
  CHECK(h.max_ns() == 20'000'000);
  h.record(-5);  // clock oddities count as 0, never index out of range
  h.record(INT64_MAX / 2);
  CHECK(h.count() == 102);
  h.reset();
  CHECK(h.count() == 0);
}

TEST_CASE("cyclic thread: absolute deadlines exactly one period apart", "[rt]") {
  constexpr TimeNs kPeriod = 2 * kNsPerMs;
  constexpr int kCycles = 50;
  std::vector<TimeNs> deadlines;
  deadlines.reserve(kCycles);
  CyclicThread t;
  CyclicConfig cfg;
  cfg.name = "test-cyclic";
  cfg.period_ns = kPeriod;
  std::string err;
  const TimeNs t0 = monotonic_now_ns();
  REQUIRE(t.start(cfg, [&](const CycleInfo& c) {
    deadlines.push_back(c.deadline_ns);
    return c.cycle + 1 >= kCycles ? CycleAction::kStop : CycleAction::kContinue;
  }, &err));
  t.join();
  const TimeNs elapsed = monotonic_now_ns() - t0;
  CHECK_FALSE(t.running());
  const CyclicStats s = t.stats();
  REQUIRE(deadlines.size() == kCycles);
  CHECK(s.cycles == kCycles);
  CHECK(elapsed >= kCycles * kPeriod);  // never early: absolute deadlines
  for (std::size_t i = 1; i < deadlines.size(); ++i) {
    const TimeNs d = deadlines[i] - deadlines[i - 1];
    // On the grid: one period, or a whole number of periods after a (CI-load) overrun.
    CHECK(d % kPeriod == 0);
    CHECK(d >= kPeriod);
  }
  CHECK(s.latency_max_ns >= s.latency_p99_ns);
  CHECK(s.latency_p99_ns >= s.latency_p50_ns);
}

TEST_CASE("cyclic thread: an overrun is counted and missed deadlines skipped", "[rt]") {
  constexpr TimeNs kPeriod = 2 * kNsPerMs;
  std::vector<TimeNs> deadlines;
  deadlines.reserve(64);
  CyclicThread t;
  CyclicConfig cfg;
  cfg.period_ns = kPeriod;
  std::string err;
  REQUIRE(t.start(cfg, [&](const CycleInfo& c) {
    deadlines.push_back(c.deadline_ns);
    if (c.cycle == 3) std::this_thread::sleep_for(std::chrono::milliseconds(9));
    return c.cycle + 1 >= 10 ? CycleAction::kStop : CycleAction::kContinue;
  }, &err));
  t.join();
  const CyclicStats s = t.stats();
  CHECK(s.overruns >= 1);
  CHECK(s.skipped_cycles >= 4);  // 9 ms in a 2 ms period
  REQUIRE(deadlines.size() == 10);
  // After the overrun the schedule stays on the original grid, one cycle at a time (no burst).
  const TimeNs gap = deadlines[4] - deadlines[3];
  CHECK(gap >= 5 * kPeriod);
  for (std::size_t i = 1; i < deadlines.size(); ++i) CHECK((deadlines[i] - deadlines[0]) % kPeriod == 0);
}

TEST_CASE("cyclic thread: stop() ends a long-period thread promptly", "[rt]") {
  CyclicThread t;
  CyclicConfig cfg;
  cfg.period_ns = 10 * kNsPerS;
  std::atomic<int> calls{0};
  std::string err;
  REQUIRE(t.start(cfg, [&](const CycleInfo&) {
    ++calls;
    return CycleAction::kContinue;
  }, &err));
  std::this_thread::sleep_for(std::chrono::milliseconds(20));
  const TimeNs t0 = monotonic_now_ns();
  t.stop();
  t.join();
  CHECK(monotonic_now_ns() - t0 < 2 * kNsPerS);
  CHECK(calls.load() == 0);
  CHECK_FALSE(t.running());
}

TEST_CASE("cyclic thread: invalid configs are refused with a message", "[rt]") {
  CyclicThread t;
  CyclicConfig cfg;
  cfg.name = "bad";
  cfg.period_ns = 0;
  std::string err;
  CHECK_FALSE(t.start(cfg, [](const CycleInfo&) { return CycleAction::kStop; }, &err));
  CHECK(err.find("bad") != std::string::npos);
  CHECK(err.find("period_ns") != std::string::npos);
  cfg.period_ns = kNsPerMs;
  CHECK_FALSE(t.start(cfg, CyclicThread::Callback{}, &err));
}

TEST_CASE("cyclic thread: refused SCHED_FIFO still runs, with one warning", "[rt]") {
  RtSetup setup(failing_rt_ops());
  CyclicThread t;
  CyclicConfig cfg;
  cfg.name = "control";
  cfg.period_ns = kNsPerMs;
  cfg.rt = {80, 0};
  cfg.rt_setup = &setup;
  std::string err;
  REQUIRE(t.start(cfg, [](const CycleInfo& c) {
    return c.cycle >= 4 ? CycleAction::kStop : CycleAction::kContinue;
  }, &err));
  t.join();
  CHECK(t.stats().cycles == 5);
  CHECK_FALSE(t.realtime_applied());
  CHECK(setup.warning().find("control") != std::string::npos);
  CHECK(setup.warning().find("unprivileged") != std::string::npos);
}

TEST_CASE("cyclic thread: the loop itself does not allocate between cycles", "[rt]") {
  REQUIRE(alloc_hook_installed());
  std::uint64_t at_cycle_2 = 0, at_last = 0;
  CyclicThread t;
  CyclicConfig cfg;
  cfg.period_ns = kNsPerMs;
  std::string err;
  REQUIRE(t.start(cfg, [&](const CycleInfo& c) {
    if (c.cycle == 2) at_cycle_2 = thread_allocations();
    if (c.cycle == 40) {
      at_last = thread_allocations();
      return CycleAction::kStop;
    }
    return CycleAction::kContinue;
  }, &err));
  t.join();
  CHECK(at_last == at_cycle_2);
}
