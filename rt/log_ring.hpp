#pragma once
// Logging from real-time threads: push() copies a small fixed-size event into a lock-free MPSC
// ring (no allocation, no lock, no formatting, never blocks; a full ring drops and counts). One
// LogPump thread drains the ring into a sink, normally spdlog, and reports drops as a warning.
#include <atomic>
#include <cstdint>
#include <functional>
#include <initializer_list>
#include <memory>
#include <string>
#include <string_view>
#include <thread>

#include "rt/clock.hpp"
#include "rt/mpsc_ring.hpp"

namespace spdlog {
class logger;
}

namespace splam::rt {

enum class LogLevel : std::uint8_t { kTrace, kDebug, kInfo, kWarn, kError, kCritical };

struct LogEvent {
  static constexpr std::size_t kSourceChars = 15;
  static constexpr std::size_t kTextChars = 47;
  static constexpr std::size_t kMaxValues = 4;

  TimeNs stamp_ns = 0;
  LogLevel level = LogLevel::kInfo;
  std::uint8_t n_values = 0;
  std::uint16_t code = 0;                 // a module's own error/event code
  char source[kSourceChars + 1] = {};     // who: "arcos", "scip", "loc"... (truncated, NUL-ended)
  char text[kTextChars + 1] = {};         // a short constant message (truncated, NUL-ended)
  double values[kMaxValues] = {};         // a few numbers to go with it
};

class LogRing {
 public:
  /// capacity: power of two. clock stamps the events (the robot's or the simulator's time).
  explicit LogRing(const Clock& clock, std::size_t capacity = 4096) : clock_(clock), ring_(capacity) {}

  /// Copies one event into the ring. False when full (the event is dropped and counted). [rt]
  bool push(LogLevel level, std::uint16_t code, std::string_view source, std::string_view text,
            std::initializer_list<double> values = {}) noexcept;
  /// The consumer side (LogPump, or a test).
  bool try_pop(LogEvent& out) noexcept { return ring_.try_pop(out); }
  std::uint64_t dropped() const noexcept { return ring_.dropped(); }
  std::size_t capacity() const noexcept { return ring_.capacity(); }
  TimeNs now_ns() const noexcept { return clock_.now_ns(); }

 private:
  const Clock& clock_;
  MpscRing<LogEvent> ring_;
};

/// "t=12.345678 arcos: text (code 7) [1.5, 2]"
std::string format_log_event(const LogEvent& e);

using LogSink = std::function<void(const LogEvent&)>;
/// A sink writing to an spdlog logger at the event's level (nullptr: the default logger).
LogSink make_spdlog_sink(std::shared_ptr<spdlog::logger> logger = nullptr);

/// The logger thread: drains a LogRing into a sink every poll period. Drops are reported to the
/// sink as one kWarn event (source "log", code kDroppedCode) per round in which some occurred.
class LogPump {
 public:
  static constexpr std::uint16_t kDroppedCode = 0xFFFF;

  LogPump(LogRing& ring, LogSink sink) : ring_(ring), sink_(std::move(sink)) {}
  ~LogPump() { stop(); }
  LogPump(const LogPump&) = delete;
  LogPump& operator=(const LogPump&) = delete;

  void start(TimeNs poll_period_ns = 5 * kNsPerMs);
  /// Stops the thread after a last drain, so nothing pushed before stop() is lost.
  void stop();
  /// Drains everything now (on the caller's thread; not while the pump thread runs).
  std::size_t drain_once();
  std::uint64_t delivered() const noexcept { return delivered_.load(std::memory_order_relaxed); }

 private:
  LogRing& ring_;
  LogSink sink_;
  std::thread thread_;
  std::atomic<bool> stop_{false};
  std::atomic<std::uint64_t> delivered_{0};
  std::uint64_t dropped_reported_ = 0;
};

}  // namespace splam::rt
