#pragma once
// Runs a callback at a fixed period on its own thread, with absolute deadlines
// (clock_nanosleep(CLOCK_MONOTONIC, TIMER_ABSTIME)), so a slow cycle never shifts the schedule.
// Counts overruns (a callback still running at the next deadline; the missed deadlines are
// skipped, not caught up in a burst) and records, without allocating, the wake-up latency
// (wake - deadline) and the period jitter (|wake - previous wake - period|).
#include <atomic>
#include <cstdint>
#include <functional>
#include <string>
#include <thread>

#include "rt/clock.hpp"
#include "rt/jitter_histogram.hpp"
#include "rt/rt_setup.hpp"

namespace splam::rt {

struct CycleInfo {
  std::uint64_t cycle = 0;  // 0, 1, 2, ...
  TimeNs deadline_ns = 0;   // scheduled start of this cycle (CLOCK_MONOTONIC)
  TimeNs wake_ns = 0;       // when it actually started
};

enum class CycleAction { kContinue, kStop };

struct CyclicConfig {
  std::string name = "cyclic";      // thread name (15 chars max shown by the kernel)
  TimeNs period_ns = kNsPerMs;
  ThreadRtParams rt;                // priority 0 = normal scheduling
  RtSetup* rt_setup = nullptr;      // where a privilege failure goes; nullptr: kept in rt_warning()
  std::size_t prefault_stack_bytes = 64 * 1024;
};

struct CyclicStats {
  std::uint64_t cycles = 0;
  std::uint64_t overruns = 0;        // cycles whose callback ran past the next deadline
  std::uint64_t skipped_cycles = 0;  // deadlines dropped because of overruns
  TimeNs latency_p50_ns = 0, latency_p99_ns = 0, latency_max_ns = 0;  // wake - deadline
  TimeNs jitter_p50_ns = 0, jitter_p99_ns = 0, jitter_max_ns = 0;     // |period error|
};

class CyclicThread {
 public:
  /// Called once per period on the cyclic thread; must itself be real-time safe. [rt]
  using Callback = std::function<CycleAction(const CycleInfo&)>;

  CyclicThread() = default;
  ~CyclicThread();  // stop() + join()
  CyclicThread(const CyclicThread&) = delete;
  CyclicThread& operator=(const CyclicThread&) = delete;

  /// Starts the thread; the first cycle is one period from now. False + message if the config is
  /// invalid or it is already running. A refused priority/affinity is not an error: the thread
  /// runs with normal scheduling and the warning goes to config.rt_setup or rt_warning().
  bool start(const CyclicConfig& config, Callback callback, std::string* error);
  /// Asks the thread to stop after the current cycle (returns at once; callable from anywhere).
  void stop() noexcept { stop_.store(true, std::memory_order_release); }
  /// Waits for the thread to end (after stop() or a kStop from the callback).
  void join();
  bool running() const noexcept { return running_.load(std::memory_order_acquire); }

  CyclicStats stats() const;
  const std::string& rt_warning() const { return rt_warning_; }
  /// Set when priority/affinity were applied as asked.
  bool realtime_applied() const { return realtime_applied_; }

 private:
  void run();

  CyclicConfig config_;
  Callback callback_;
  std::thread thread_;
  std::atomic<bool> stop_{false};
  std::atomic<bool> running_{false};
  std::atomic<bool> go_{false};
  std::atomic<std::uint64_t> cycles_{0}, overruns_{0}, skipped_{0};
  JitterHistogram latency_;
  JitterHistogram jitter_;
  std::string rt_warning_;
  bool realtime_applied_ = false;
};

}  // namespace splam::rt
