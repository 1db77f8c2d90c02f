#include "hil_mocks/urg04lx/urg_pty_server.hpp"

#include <algorithm>
#include <array>
#include <chrono>
#include <limits>

namespace splam::hil {

namespace {
constexpr std::size_t kMaxPendingOut = 64 * 1024;
}

bool UrgPtyServer::open(std::string* error) {
  std::lock_guard<std::mutex> lock(mu_);
  return open_locked(error);
}

bool UrgPtyServer::open_locked(std::string* error) {
  if (!pty_.open(error)) return false;
  if (!link_path_.empty() && !pty_.link_to(link_path_, error)) return false;
  return true;
}

bool UrgPtyServer::set_link(const std::string& link_path, std::string* error) {
  std::lock_guard<std::mutex> lock(mu_);
  link_path_ = link_path;
  return !pty_.is_open() || pty_.link_to(link_path_, error);
}

std::string UrgPtyServer::slave_path() const {
  std::lock_guard<std::mutex> lock(mu_);
  return pty_.slave_path();
}

bool UrgPtyServer::is_open() const {
  std::lock_guard<std::mutex> lock(mu_);
  return pty_.is_open();
}

void UrgPtyServer::flush_output() {
  if (pending_out_.empty() || !pty_.is_open()) return;
  const auto* p = reinterpret_cast<const std::uint8_t*>(pending_out_.data());
  const drivers::IoResult r = pty_.write_master({p, pending_out_.size()}, 0);
  pending_out_.erase(0, r.bytes);
  if (pending_out_.size() > kMaxPendingOut) {
    dropped_.fetch_add(pending_out_.size());
    pending_out_.clear();
  }
}

void UrgPtyServer::pump(const rt::Clock& clock, int wait_ms) {
  if (unplug_.exchange(false)) {
    std::lock_guard<std::mutex> lock(mu_);
    pty_.close();
    pending_out_.clear();
  }
  if (replug_.exchange(false)) {
    std::lock_guard<std::mutex> lock(mu_);
    std::string err;
    emu_.power_cycle(clock.now_ns());
    open_locked(&err);
  }
  int fd_open = 0;
  {
    std::lock_guard<std::mutex> lock(mu_);
    fd_open = pty_.is_open();
    const rt::TimeNs due = emu_.next_due_ns();
    if (due != std::numeric_limits<rt::TimeNs>::max()) {
      const rt::TimeNs until_ms = (due - clock.now_ns()) / rt::kNsPerMs;
      wait_ms = static_cast<int>(std::clamp<rt::TimeNs>(until_ms, 0, wait_ms));
    }
    if (!pending_out_.empty()) wait_ms = std::min(wait_ms, 2);
  }
  std::array<std::uint8_t, 512> buf{};
  drivers::IoResult r{};
  if (fd_open) {
    // Only this thread reads the master, so the blocking read runs without the lock.
    r = pty_.read_master(buf, wait_ms);
  } else {
    std::this_thread::sleep_for(std::chrono::milliseconds(wait_ms));
  }
  std::lock_guard<std::mutex> lock(mu_);
  const rt::TimeNs now = clock.now_ns();
  if (r.status == drivers::IoStatus::kOk && r.bytes > 0)
    emu_.receive(std::string_view(reinterpret_cast<const char*>(buf.data()), r.bytes), now);
  emu_.step(now);
  pending_out_ += emu_.take_output();
  if (!pty_.is_open()) pending_out_.clear();
  flush_output();
}

void UrgRealtimeRunner::start() {
  if (run_.exchange(true)) return;
  thread_ = std::thread([this] {
    while (run_.load()) server_.pump(clock_, 5);
  });
}

void UrgRealtimeRunner::stop() {
  if (!run_.exchange(false)) return;
  if (thread_.joinable()) thread_.join();
}

}  // namespace splam::hil
