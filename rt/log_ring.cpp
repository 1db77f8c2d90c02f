#include "rt/log_ring.hpp"

#include <spdlog/spdlog.h>

#include <algorithm>
#include <chrono>
#include <cstring>

namespace splam::rt {
namespace {

template <std::size_t M>
void copy_truncated(char (&dst)[M], std::string_view src) {
  const std::size_t n = std::min(src.size(), M - 1);
  std::memcpy(dst, src.data(), n);
  dst[n] = '\0';
}

spdlog::level::level_enum to_spdlog(LogLevel l) {
  switch (l) {
    case LogLevel::kTrace: return spdlog::level::trace;
    case LogLevel::kDebug: return spdlog::level::debug;
    case LogLevel::kInfo: return spdlog::level::info;
    case LogLevel::kWarn: return spdlog::level::warn;
    case LogLevel::kError: return spdlog::level::err;
    case LogLevel::kCritical: return spdlog::level::critical;
  }
  return spdlog::level::info;
}

}  // namespace

bool LogRing::push(LogLevel level, std::uint16_t code, std::string_view source,
                   std::string_view text, std::initializer_list<double> values) noexcept {
  LogEvent e;
  e.stamp_ns = clock_.now_ns();
  e.level = level;
  e.code = code;
  copy_truncated(e.source, source);
  copy_truncated(e.text, text);
  for (double v : values) {
    if (e.n_values == LogEvent::kMaxValues) break;
    e.values[e.n_values++] = v;
  }
  return ring_.try_push(e);
}

std::string format_log_event(const LogEvent& e) {
  std::string s = fmt::format("t={:.6f} {}: {}", static_cast<double>(e.stamp_ns) * 1e-9, e.source, e.text);
  if (e.code != 0) s += fmt::format(" (code {})", e.code);
  if (e.n_values > 0) {
    s += " [";
    for (std::uint8_t i = 0; i < e.n_values && i < LogEvent::kMaxValues; ++i)
      s += fmt::format("{}{}", i ? ", " : "", e.values[i]);
    s += "]";
  }
  return s;
}

LogSink make_spdlog_sink(std::shared_ptr<spdlog::logger> logger) {
  return [logger](const LogEvent& e) {
    spdlog::logger* l = logger ? logger.get() : spdlog::default_logger_raw();
    l->log(to_spdlog(e.level), "{}", format_log_event(e));
  };
}

void LogPump::start(TimeNs poll_period_ns) {
  if (thread_.joinable()) return;
  stop_.store(false);
  thread_ = std::thread([this, poll_period_ns] {
    while (!stop_.load(std::memory_order_acquire)) {
      drain_once();
      std::this_thread::sleep_for(std::chrono::nanoseconds(poll_period_ns));
    }
    drain_once();
  });
}

void LogPump::stop() {
  stop_.store(true, std::memory_order_release);
  if (thread_.joinable()) thread_.join();
}

std::size_t LogPump::drain_once() {
  std::size_t n = 0;
  LogEvent e;
  while (ring_.try_pop(e)) {
    if (sink_) sink_(e);
    ++n;
  }
  const std::uint64_t dropped = ring_.dropped();
  if (dropped > dropped_reported_) {
    LogEvent w;
    w.level = LogLevel::kWarn;
    w.code = kDroppedCode;
    w.stamp_ns = ring_.now_ns();
    copy_truncated(w.source, "log");
    copy_truncated(w.text, "log ring full: events dropped");
    w.n_values = 2;
    w.values[0] = static_cast<double>(dropped - dropped_reported_);
    w.values[1] = static_cast<double>(dropped);
    dropped_reported_ = dropped;
    if (sink_) sink_(w);
  }
  delivered_.fetch_add(n, std::memory_order_relaxed);
  return n;
}

}  // namespace splam::rt
