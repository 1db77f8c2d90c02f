#include "rt/time_domain.hpp"

#include <poll.h>
#include <sys/eventfd.h>
#include <unistd.h>

#include <cerrno>
#include <chrono>
#include <climits>
#include <cstdlib>
#include <filesystem>
#include <thread>

namespace splam::rt {

namespace {

thread_local const TimeDomain* tls_domain = nullptr;
thread_local int tls_slot = -1;

}  // namespace

int pty_channel(const std::string& path, bool device_to_host) {
  std::error_code ec;
  const std::filesystem::path real = std::filesystem::canonical(path, ec);
  if (ec) return -1;
  const std::string s = real.string();
  constexpr std::string_view kPrefix = "/dev/pts/";
  if (s.size() <= kPrefix.size() || s.compare(0, kPrefix.size(), kPrefix) != 0) return -1;
  char* end = nullptr;
  const long n = std::strtol(s.c_str() + kPrefix.size(), &end, 10);
  if (end == nullptr || *end != '\0' || n < 0 || n >= kMaxPtyNumber) return -1;
  return static_cast<int>(2 * n + (device_to_host ? 1 : 0));
}

// --- RealTimeDomain ----------------------------------------------------------------------------

RealTimeDomain::RealTimeDomain() {
  for (int& fd : efd_) fd = ::eventfd(0, EFD_NONBLOCK | EFD_CLOEXEC);
  stop_fd_ = ::eventfd(0, EFD_NONBLOCK | EFD_CLOEXEC);
}

RealTimeDomain::~RealTimeDomain() {
  for (const int fd : efd_)
    if (fd >= 0) ::close(fd);
  if (stop_fd_ >= 0) ::close(stop_fd_);
}

WakeReason RealTimeDomain::wait(const WaitSpec& w, std::uint64_t* event_seen) {
  const bool has_event = w.event >= 0 && w.event < kMaxDomainEvents && event_seen != nullptr;
  for (;;) {
    if (stopping()) return WakeReason::kStopping;
    if (has_event) {
      const std::uint64_t c = count_[static_cast<std::size_t>(w.event)].load(std::memory_order_acquire);
      if (c != *event_seen) {
        *event_seen = c;
        return WakeReason::kEvent;
      }
    }
    const TimeNs now = now_ns();
    if (now >= w.deadline_ns) return WakeReason::kDeadline;
    pollfd fds[4];
    int n = 0;
    fds[n++] = {stop_fd_, POLLIN, 0};
    const int fd_index = w.fd >= 0 ? n : -1;
    if (w.fd >= 0) fds[n++] = {w.fd, POLLIN, 0};
    const int fd2_index = w.fd2 >= 0 ? n : -1;
    if (w.fd2 >= 0) fds[n++] = {w.fd2, POLLIN, 0};
    if (has_event) fds[n++] = {efd_[static_cast<std::size_t>(w.event)], POLLIN, 0};
    timespec ts{};
    timespec* tsp = nullptr;
    if (w.deadline_ns != kForever) {
      const TimeNs left = w.deadline_ns - now;
      ts.tv_sec = static_cast<time_t>(left / kNsPerS);
      ts.tv_nsec = static_cast<long>(left % kNsPerS);
      tsp = &ts;
    }
    const int r = ::ppoll(fds, static_cast<nfds_t>(n), tsp, nullptr);
    if (r < 0 && errno != EINTR) return WakeReason::kDeadline;
    if (r <= 0) continue;
    if (has_event && (fds[n - 1].revents & POLLIN)) {
      std::uint64_t v = 0;
      (void)!::read(fds[n - 1].fd, &v, sizeof v);  // clears it; the count says what happened
    }
    if (fd_index >= 0 && fds[fd_index].revents != 0) return WakeReason::kReadable;
    if (fd2_index >= 0 && fds[fd2_index].revents != 0) return WakeReason::kReadable;
  }
}

void RealTimeDomain::post(int event) {
  if (event < 0 || event >= kMaxDomainEvents) return;
  count_[static_cast<std::size_t>(event)].fetch_add(1, std::memory_order_acq_rel);
  const std::uint64_t one = 1;
  (void)!::write(efd_[static_cast<std::size_t>(event)], &one, sizeof one);
}

std::uint64_t RealTimeDomain::event_count(int event) const {
  if (event < 0 || event >= kMaxDomainEvents) return 0;
  return count_[static_cast<std::size_t>(event)].load(std::memory_order_acquire);
}

void RealTimeDomain::request_stop() {
  stop_.store(true, std::memory_order_release);
  const std::uint64_t one = 1;
  (void)!::write(stop_fd_, &one, sizeof one);
}

// --- SimTimeDomain -----------------------------------------------------------------------------

SimTimeDomain::SimTimeDomain(TimeNs start_ns, double speed)
    : now_ns_(start_ns), start_ns_(start_ns), speed_(speed), wall_start_ns_(monotonic_now_ns()) {}

int SimTimeDomain::my_slot() const { return tls_domain == this ? tls_slot : -1; }

void SimTimeDomain::expect(int slot) {
  if (slot < 0 || slot >= kMaxDomainThreads) return;
  std::lock_guard<std::mutex> lk(mu_);
  slots_[static_cast<std::size_t>(slot)].expected = true;
}

void SimTimeDomain::enter(int slot, const char* name) {
  if (slot < 0 || slot >= kMaxDomainThreads) std::abort();  // a wiring bug, caught in every test
  std::unique_lock<std::mutex> lk(mu_);
  tls_domain = this;
  tls_slot = slot;
  Slot& s = slots_[static_cast<std::size_t>(slot)];
  s = Slot{};
  s.expected = s.entered = s.blocked = true;
  s.w = WaitSpec{now_ns()};  // runnable at once, in its turn
  s.name = name;
  if (current_ < 0) pick_next(lk);
  hand_over();
  turn_cv_[static_cast<std::size_t>(slot)].wait(lk, [&] { return current_ == slot || stop_.load(); });
  s.blocked = false;
}

void SimTimeDomain::leave() {
  const int me = my_slot();
  if (me < 0) return;
  std::unique_lock<std::mutex> lk(mu_);
  slots_[static_cast<std::size_t>(me)] = Slot{};
  tls_domain = nullptr;
  tls_slot = -1;
  if (current_ == me) {
    current_ = -1;
    pick_next(lk);
  }
  hand_over();
}

void SimTimeDomain::hand_over() {
  if (stop_.load()) {
    for (auto& cv : turn_cv_) cv.notify_all();
    cv_.notify_all();
    return;
  }
  if (current_ >= 0) turn_cv_[static_cast<std::size_t>(current_)].notify_one();
}

bool SimTimeDomain::satisfied(Slot& s) {
  for (const int ch : {s.w.channel, s.w.channel2}) {
    if (ch >= 0 && ch < kMaxChannels && pending_[static_cast<std::size_t>(ch)] > 0) {
      s.reason = WakeReason::kReadable;
      return true;
    }
  }
  if (s.w.event >= 0 && s.w.event < kMaxDomainEvents && events_[static_cast<std::size_t>(s.w.event)] != s.seen) {
    s.reason = WakeReason::kEvent;
    return true;
  }
  if (s.w.deadline_ns <= now_ns()) {
    s.reason = WakeReason::kDeadline;
    return true;
  }
  return false;
}

void SimTimeDomain::pick_next(std::unique_lock<std::mutex>& lk) {
  for (;;) {
    if (stop_.load()) {
      current_ = -1;
      return;
    }
    // A thread announced but not yet in: wait for it, or time would move without it.
    bool missing = false;
    for (const Slot& s : slots_) missing = missing || (s.expected && !s.entered);
    if (missing) {
      current_ = -2;  // nobody runs; enter() picks again
      return;
    }
    for (std::size_t i = 0; i < slots_.size(); ++i) {
      Slot& s = slots_[i];
      if (s.entered && s.blocked && satisfied(s)) {
        current_ = static_cast<int>(i);
        return;
      }
    }
    TimeNs next = kForever;
    bool any = false;
    for (const Slot& s : slots_) {
      if (!s.entered) continue;
      any = true;
      if (s.blocked && s.w.deadline_ns < next) next = s.w.deadline_ns;
    }
    if (!any) {
      current_ = -1;
      return;
    }
    if (next == kForever) {
      deadlock_text_ = report_locked();
      deadlocked_.store(true);
      stop_.store(true);
      current_ = -1;
      hand_over();
      return;
    }
    if (speed_ > 0.0) {
      // Paced: simulated time follows the wall clock times speed_. Posts from outside (the
      // control socket) may make a thread runnable meanwhile.
      const auto wall_target = wall_start_ns_ + static_cast<TimeNs>(static_cast<double>(next - start_ns_) / speed_);
      const auto target = std::chrono::steady_clock::time_point(std::chrono::nanoseconds(wall_target));
      const std::uint64_t advances_before = advances_.load();
      cv_.wait_until(lk, target, [&] { return stop_.load() || advances_.load() != advances_before; });
      if (advances_.load() != advances_before) continue;
    }
    now_ns_.store(next, std::memory_order_release);
    advances_.fetch_add(1);
  }
}

WakeReason SimTimeDomain::wait(const WaitSpec& w, std::uint64_t* event_seen) {
  const int me = my_slot();
  if (me < 0) std::abort();  // a thread waiting on the simulated clock without entering: a bug
  std::unique_lock<std::mutex> lk(mu_);
  if (stop_.load()) return WakeReason::kStopping;
  Slot& s = slots_[static_cast<std::size_t>(me)];
  s.w = w;
  s.seen = event_seen != nullptr ? *event_seen : 0;
  if (event_seen == nullptr) s.w.event = -1;
  s.blocked = true;
  // Met already: keep the turn (deterministic: it depends only on the state).
  if (!satisfied(s)) {
    current_ = -1;
    pick_next(lk);
    hand_over();
    turn_cv_[static_cast<std::size_t>(me)].wait(lk, [&] { return current_ == me || stop_.load(); });
    if (stop_.load()) {
      s.blocked = false;
      return WakeReason::kStopping;
    }
  } else {
    current_ = me;
  }
  s.blocked = false;
  if (s.reason == WakeReason::kEvent && event_seen != nullptr)
    *event_seen = events_[static_cast<std::size_t>(s.w.event)];
  return s.reason;
}

void SimTimeDomain::post(int event) {
  if (event < 0 || event >= kMaxDomainEvents) return;
  std::lock_guard<std::mutex> lk(mu_);
  ++events_[static_cast<std::size_t>(event)];
  if (my_slot() < 0) {
    // From outside the simulation (a signal watcher, the control socket): wake the pacer.
    advances_.fetch_add(1);
    cv_.notify_all();
  }
}

std::uint64_t SimTimeDomain::event_count(int event) const {
  if (event < 0 || event >= kMaxDomainEvents) return 0;
  std::lock_guard<std::mutex> lk(mu_);
  return events_[static_cast<std::size_t>(event)];
}

void SimTimeDomain::wrote(int channel, std::size_t n) {
  if (channel < 0 || channel >= kMaxChannels || n == 0) return;
  std::lock_guard<std::mutex> lk(mu_);
  pending_[static_cast<std::size_t>(channel)] += static_cast<std::int64_t>(n);
}

void SimTimeDomain::consumed(int channel, std::size_t n) {
  if (channel < 0 || channel >= kMaxChannels || n == 0) return;
  std::lock_guard<std::mutex> lk(mu_);
  auto& p = pending_[static_cast<std::size_t>(channel)];
  p -= static_cast<std::int64_t>(n);
  if (p < 0) p = 0;
}

std::size_t SimTimeDomain::pending(int channel) const {
  if (channel < 0 || channel >= kMaxChannels) return 0;
  std::lock_guard<std::mutex> lk(mu_);
  const auto p = pending_[static_cast<std::size_t>(channel)];
  return p > 0 ? static_cast<std::size_t>(p) : 0;
}

void SimTimeDomain::request_stop() {
  std::lock_guard<std::mutex> lk(mu_);
  stop_.store(true);
  hand_over();
}

std::string SimTimeDomain::deadlock_report() const {
  std::lock_guard<std::mutex> lk(mu_);
  return deadlock_text_;
}

std::string SimTimeDomain::report_locked() const {
  std::string r = "at t=" + std::to_string(now_ns()) + " ns:";
  for (const Slot& s : slots_)
    if (s.entered)
      r += std::string(" ") + s.name + (s.blocked ? "(waiting" : "(running") +
           (s.w.channel >= 0 ? " ch " + std::to_string(s.w.channel) : "") +
           (s.w.event >= 0 ? " ev " + std::to_string(s.w.event) : "") + ")";
  return r;
}

}  // namespace splam::rt
