#pragma once
// Clocks behind one small interface, so the simulator and replay can own time (lockstep) while the
// same code runs in real time on the robot. All times are nanoseconds on the clock's own axis.
#include <atomic>
#include <cstdint>

namespace splam::rt {

using TimeNs = std::int64_t;

constexpr TimeNs kNsPerUs = 1'000;
constexpr TimeNs kNsPerMs = 1'000'000;
constexpr TimeNs kNsPerS = 1'000'000'000;

class Clock {
 public:
  virtual ~Clock() = default;
  /// Current time in ns. [rt]
  virtual TimeNs now_ns() const = 0;
};

/// CLOCK_MONOTONIC: the robot's real time (never jumps with NTP or settimeofday).
class MonotonicClock final : public Clock {
 public:
  TimeNs now_ns() const override;  // [rt]
};

/// Time owned by a simulator or a test: only moves when told. Thread-safe (one atomic).
class SimClock final : public Clock {
 public:
  explicit SimClock(TimeNs start_ns = 0) : now_ns_(start_ns) {}
  void set_ns(TimeNs t_ns) { now_ns_.store(t_ns, std::memory_order_release); }
  void advance_ns(TimeNs dt_ns) { now_ns_.fetch_add(dt_ns, std::memory_order_acq_rel); }
  TimeNs now_ns() const override { return now_ns_.load(std::memory_order_acquire); }  // [rt]

 private:
  std::atomic<TimeNs> now_ns_;
};

/// Time that follows recorded stamps: the replayer calls on_stamp() with each record's stamp;
/// time never goes backwards (an out-of-order stamp is ignored and counted).
class ReplayClock final : public Clock {
 public:
  explicit ReplayClock(TimeNs start_ns = 0) : now_ns_(start_ns) {}
  /// Moves time to stamp_ns if it is not earlier than now. Returns false (and counts) otherwise. [rt]
  bool on_stamp(TimeNs stamp_ns) {
    TimeNs cur = now_ns_.load(std::memory_order_acquire);
    while (stamp_ns >= cur) {
      if (now_ns_.compare_exchange_weak(cur, stamp_ns, std::memory_order_acq_rel)) return true;
    }
    backwards_.fetch_add(1, std::memory_order_relaxed);
    return false;
  }
  TimeNs now_ns() const override { return now_ns_.load(std::memory_order_acquire); }  // [rt]
  std::uint64_t backwards_stamps() const { return backwards_.load(std::memory_order_relaxed); }

 private:
  std::atomic<TimeNs> now_ns_;
  std::atomic<std::uint64_t> backwards_{0};
};

/// Reads CLOCK_MONOTONIC directly (for code that holds no Clock, e.g. CyclicThread). [rt]
TimeNs monotonic_now_ns();

}  // namespace splam::rt
