#pragma once
// Where the daemon's threads wait and read the time. On the robot (RealTimeDomain) a wait is a
// ppoll() on the device's fd and an eventfd, time is CLOCK_MONOTONIC. Under --sim and --replay
// (SimTimeDomain) every registered thread, the emulators' included, runs one at a time in a fixed
// order, and the simulated time advances only when all of them are blocked, to the earliest
// deadline: the same inputs then give the same interleaving, bit for bit, whatever the machine's
// load or the --speed asked. Pty bytes are counted per direction (writers call wrote(), readers
// consumed()), so a thread waiting for input on a pty is woken, at the same simulated time, by the
// bytes another thread wrote, even though the kernel delivers them a few microseconds later.
//
// Threads: wait()/enter()/leave() only from the thread concerned; post() from any thread.
#include <array>
#include <atomic>
#include <condition_variable>
#include <cstddef>
#include <cstdint>
#include <limits>
#include <mutex>
#include <string>

#include "rt/clock.hpp"

namespace splam::rt {

inline constexpr TimeNs kForever = std::numeric_limits<TimeNs>::max();
inline constexpr int kMaxDomainEvents = 16;
inline constexpr int kMaxDomainThreads = 16;
/// Byte channels: two per pty (/dev/pts/N: 2N host -> device, 2N + 1 device -> host).
inline constexpr int kMaxPtyNumber = 1024;
inline constexpr int kMaxChannels = 2 * kMaxPtyNumber;

/// The channel of a pty's direction from its slave path (symlinks followed), or -1 when the path
/// is not a pty of /dev/pts (a real device: nothing to count).
int pty_channel(const std::string& path, bool device_to_host);

struct WaitSpec {
  TimeNs deadline_ns = kForever;  // absolute, on the domain's clock
  int fd = -1;                    // wake when readable
  int channel = -1;               // sim: the byte channel fd reads (pty_channel)
  int event = -1;                 // wake when posted since *event_seen
  int fd2 = -1, channel2 = -1;    // a second input (the simulated robot's two ptys)
};

enum class WakeReason : std::uint8_t { kDeadline, kReadable, kEvent, kStopping };

class TimeDomain : public Clock {
 public:
  /// The calling thread takes part, in slot `slot` (fixed per thread role: the order of the
  /// simulated interleaving). Sim: blocks until the thread's first turn.
  virtual void enter(int slot, const char* name) = 0;
  /// The calling thread leaves (before it ends).
  virtual void leave() = 0;
  /// Sim: the spawner says a thread for `slot` is coming, so time does not move before it entered.
  virtual void expect(int /*slot*/) {}
  /// Blocks until the spec is met; *event_seen is the event count the caller saw last (updated).
  virtual WakeReason wait(const WaitSpec& w, std::uint64_t* event_seen) = 0;
  WakeReason sleep_until(TimeNs t_ns) { return wait(WaitSpec{t_ns}, nullptr); }
  /// Wakes the waiter of `event` (one per event). Any thread. [rt]
  virtual void post(int event) = 0;
  virtual std::uint64_t event_count(int event) const = 0;
  /// Byte accounting for ptys (sim only; no-ops on the robot). [rt]
  virtual void wrote(int /*channel*/, std::size_t /*n*/) {}
  virtual void consumed(int /*channel*/, std::size_t /*n*/) {}
  virtual std::size_t pending(int /*channel*/) const { return 0; }
  virtual bool simulated() const = 0;
  /// Every wait returns kStopping from now on (teardown).
  virtual void request_stop() = 0;
  virtual bool stopping() const = 0;
};

class RealTimeDomain final : public TimeDomain {
 public:
  RealTimeDomain();
  ~RealTimeDomain() override;
  TimeNs now_ns() const override { return monotonic_now_ns(); }  // [rt]
  void enter(int, const char*) override {}
  void leave() override {}
  WakeReason wait(const WaitSpec& w, std::uint64_t* event_seen) override;  // [rt]
  void post(int event) override;                                          // [rt]
  std::uint64_t event_count(int event) const override;
  bool simulated() const override { return false; }
  void request_stop() override;
  bool stopping() const override { return stop_.load(std::memory_order_acquire); }

 private:
  std::array<int, kMaxDomainEvents> efd_{};
  std::array<std::atomic<std::uint64_t>, kMaxDomainEvents> count_{};
  int stop_fd_ = -1;
  std::atomic<bool> stop_{false};
};

class SimTimeDomain final : public TimeDomain {
 public:
  /// speed: simulated seconds per wall second (0: as fast as the machine allows).
  explicit SimTimeDomain(TimeNs start_ns = 0, double speed = 0.0);
  TimeNs now_ns() const override { return now_ns_.load(std::memory_order_acquire); }
  void enter(int slot, const char* name) override;
  void leave() override;
  void expect(int slot) override;
  WakeReason wait(const WaitSpec& w, std::uint64_t* event_seen) override;
  void post(int event) override;
  std::uint64_t event_count(int event) const override;
  void wrote(int channel, std::size_t n) override;
  void consumed(int channel, std::size_t n) override;
  std::size_t pending(int channel) const override;
  bool simulated() const override { return true; }
  void request_stop() override;
  bool stopping() const override { return stop_.load(std::memory_order_acquire); }

  /// Set when every thread waited with no deadline and nothing could wake any (a bug).
  bool deadlocked() const { return deadlocked_.load(); }
  /// Who waited on what when it happened.
  std::string deadlock_report() const;
  std::uint64_t time_advances() const { return advances_.load(); }

 private:
  struct Slot {
    bool expected = false, entered = false, blocked = false;
    WaitSpec w;
    std::uint64_t seen = 0;
    WakeReason reason = WakeReason::kDeadline;
    const char* name = "";
  };
  int my_slot() const;
  bool satisfied(Slot& s);
  /// Chooses the next thread to run (advancing time if none can); with mu_ held.
  void pick_next(std::unique_lock<std::mutex>& lk);
  /// Wakes the thread whose turn it is (or everyone when stopping).
  void hand_over();
  std::string report_locked() const;
  std::string deadlock_text_;

  mutable std::mutex mu_;
  std::condition_variable cv_;  // the pacer and threads waiting for the announced ones
  std::array<std::condition_variable, kMaxDomainThreads> turn_cv_;  // one per slot: wake only the chosen
  std::array<Slot, kMaxDomainThreads> slots_{};
  int current_ = -1;  // the slot holding the turn, -1: none
  std::array<std::uint64_t, kMaxDomainEvents> events_{};
  std::array<std::int64_t, kMaxChannels> pending_{};
  std::atomic<TimeNs> now_ns_;
  TimeNs start_ns_;
  double speed_;
  std::int64_t wall_start_ns_;
  std::atomic<bool> stop_{false};
  std::atomic<bool> deadlocked_{false};
  std::atomic<std::uint64_t> advances_{0};
};

}  // namespace splam::rt
