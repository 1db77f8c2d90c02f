#include "hil_mocks/p3dx/p3dx_pty_server.hpp"

#include <array>
#include <chrono>

namespace splam::hil::p3dx {

bool P3dxPtyServer::open(std::string* error) {
  in_.clear();
  out_.clear();
  return pty_.open(error);
}

void P3dxPtyServer::drain_input(int wait_ms) {
  in_.clear();
  if (!pty_.is_open()) return;
  std::array<std::uint8_t, 512> buf{};
  int wait = wait_ms;
  for (;;) {
    const drivers::IoResult r = pty_.read_master(buf, wait);
    if (r.status != drivers::IoStatus::kOk || r.bytes == 0) break;
    in_.insert(in_.end(), buf.begin(), buf.begin() + static_cast<long>(r.bytes));
    wait = 0;
  }
}

std::size_t P3dxPtyServer::flush_output() {
  out_.clear();
  emu_.take_output(out_);
  if (out_.empty()) return 0;
  if (!pty_.is_open()) {
    dropped_ += out_.size();
    return 0;
  }
  const drivers::IoResult r = pty_.write_master(out_, 0);
  if (r.bytes < out_.size()) dropped_ += out_.size() - r.bytes;
  return r.bytes;
}

std::size_t P3dxPtyServer::pump(TimeNs now_ns, int wait_ms) {
  drain_input(wait_ms);
  if (!in_.empty()) emu_.receive(in_, now_ns);
  emu_.step(now_ns);
  return flush_output();
}

std::size_t P3dxPtyServer::pump(const rt::Clock& clock, int wait_ms) {
  drain_input(wait_ms);
  const TimeNs now = clock.now_ns();
  if (!in_.empty()) emu_.receive(in_, now);
  emu_.step(now);
  return flush_output();
}

void P3dxRealtimeRunner::start() {
  if (run_.exchange(true)) return;
  thread_ = std::thread([this] {
    while (run_.load(std::memory_order_acquire)) {
      if (!server_.is_open()) {
        std::this_thread::sleep_for(std::chrono::milliseconds(2));
        continue;
      }
      server_.pump(clock_, 2);
    }
  });
}

void P3dxRealtimeRunner::stop() {
  run_.store(false, std::memory_order_release);
  if (thread_.joinable()) thread_.join();
}

}  // namespace splam::hil::p3dx
