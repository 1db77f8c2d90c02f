#include "rt/cyclic_thread.hpp"

#include <pthread.h>
#include <time.h>

#include <cerrno>

namespace splam::rt {
namespace {

// Longest single sleep, so that stop() is seen within this even with a long period.
constexpr TimeNs kMaxSleepSliceNs = 50 * kNsPerMs;

timespec to_timespec(TimeNs t_ns) {
  timespec ts{};
  ts.tv_sec = static_cast<time_t>(t_ns / kNsPerS);
  ts.tv_nsec = static_cast<long>(t_ns % kNsPerS);
  return ts;
}

// Sleeps until the absolute CLOCK_MONOTONIC time t_ns, unless stop becomes true. [rt]
void sleep_until(TimeNs t_ns, const std::atomic<bool>& stop) {
  for (;;) {
    const TimeNs now = monotonic_now_ns();
    if (now >= t_ns || stop.load(std::memory_order_acquire)) return;
    const TimeNs target = (t_ns - now > kMaxSleepSliceNs) ? now + kMaxSleepSliceNs : t_ns;
    const timespec ts = to_timespec(target);
    int r;
    do {
      r = ::clock_nanosleep(CLOCK_MONOTONIC, TIMER_ABSTIME, &ts, nullptr);
    } while (r == EINTR);
    if (target == t_ns) return;
  }
}

}  // namespace

CyclicThread::~CyclicThread() {
  stop();
  join();
}

bool CyclicThread::start(const CyclicConfig& config, Callback callback, std::string* error) {
  if (thread_.joinable()) {
    if (error) *error = "cyclic thread '" + config.name + "': already started";
    return false;
  }
  if (config.period_ns <= 0) {
    if (error)
      *error = "cyclic thread '" + config.name + "': period_ns must be > 0, got " +
               std::to_string(config.period_ns);
    return false;
  }
  if (!callback) {
    if (error) *error = "cyclic thread '" + config.name + "': no callback";
    return false;
  }
  config_ = config;
  callback_ = std::move(callback);
  stop_.store(false);
  go_.store(false);
  cycles_.store(0);
  overruns_.store(0);
  skipped_.store(0);
  latency_.reset();
  jitter_.reset();
  rt_warning_.clear();
  running_.store(true, std::memory_order_release);
  thread_ = std::thread([this] { run(); });

  // Scheduling is applied from here, before the thread's first cycle (it waits for go_).
  const std::string short_name = config_.name.substr(0, 15);
  ::pthread_setname_np(thread_.native_handle(), short_name.c_str());
  if (config_.rt.priority > 0 || config_.rt.cpu >= 0) {
    if (config_.rt_setup) {
      realtime_applied_ = config_.rt_setup->apply(thread_.native_handle(), config_.rt, config_.name.c_str());
    } else {
      RtSetup local;
      realtime_applied_ = local.apply(thread_.native_handle(), config_.rt, config_.name.c_str());
      rt_warning_ = local.warning();
    }
  } else {
    realtime_applied_ = true;
  }
  go_.store(true, std::memory_order_release);
  go_.notify_one();
  return true;
}

void CyclicThread::join() {
  if (thread_.joinable()) thread_.join();
}

void CyclicThread::run() {
  go_.wait(false, std::memory_order_acquire);
  prefault_stack(config_.prefault_stack_bytes);
  const TimeNs period = config_.period_ns;
  TimeNs deadline = monotonic_now_ns() + period;
  TimeNs prev_wake = 0;
  bool have_prev = false;  // a nominal previous wake to measure the period from
  CycleInfo info;
  while (!stop_.load(std::memory_order_acquire)) {
    sleep_until(deadline, stop_);
    if (stop_.load(std::memory_order_acquire)) break;
    const TimeNs wake = monotonic_now_ns();
    latency_.record(wake - deadline);
    if (have_prev) {
      const TimeNs err = (wake - prev_wake) - period;
      jitter_.record(err < 0 ? -err : err);
    }
    prev_wake = wake;
    have_prev = true;
    info.deadline_ns = deadline;
    info.wake_ns = wake;
    const CycleAction action = callback_(info);
    cycles_.fetch_add(1, std::memory_order_relaxed);
    ++info.cycle;
    if (action == CycleAction::kStop) break;

    deadline += period;
    const TimeNs done = monotonic_now_ns();
    if (done > deadline) {
      // Overrun: skip the deadlines already past rather than firing them back to back.
      overruns_.fetch_add(1, std::memory_order_relaxed);
      const TimeNs missed = (done - deadline) / period + 1;
      skipped_.fetch_add(static_cast<std::uint64_t>(missed), std::memory_order_relaxed);
      deadline += missed * period;
      have_prev = false;  // the next period is not a nominal one: no jitter sample for it
    }
  }
  running_.store(false, std::memory_order_release);
}

CyclicStats CyclicThread::stats() const {
  CyclicStats s;
  s.cycles = cycles_.load(std::memory_order_relaxed);
  s.overruns = overruns_.load(std::memory_order_relaxed);
  s.skipped_cycles = skipped_.load(std::memory_order_relaxed);
  s.latency_p50_ns = latency_.quantile_ns(0.50);
  s.latency_p99_ns = latency_.quantile_ns(0.99);
  s.latency_max_ns = latency_.max_ns();
  s.jitter_p50_ns = jitter_.quantile_ns(0.50);
  s.jitter_p99_ns = jitter_.quantile_ns(0.99);
  s.jitter_max_ns = jitter_.max_ns();
  return s;
}

}  // namespace splam::rt
