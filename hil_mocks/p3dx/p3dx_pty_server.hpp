#pragma once
// Puts a P3dxEmulator on a pseudo-terminal: the client opens slave_path() (or a stable symlink made
// with link_to()) like /dev/ttyUSB0. pump() moves bytes both ways and steps the emulator; a test
// calls it in lockstep on a SimClock, P3dxRealtimeRunner calls it on a thread in real time.
#include <atomic>
#include <cstdint>
#include <string>
#include <thread>
#include <vector>

#include "drivers/serial/pty.hpp"
#include "hil_mocks/p3dx/p3dx_emulator.hpp"
#include "rt/clock.hpp"

namespace splam::hil::p3dx {

class P3dxPtyServer {
 public:
  explicit P3dxPtyServer(P3dxEmulator& emu) : emu_(emu) {}

  /// A fresh pty ("plugging in"); closes any previous one.
  bool open(std::string* error);
  /// Points link_path at the current pty (atomic replace).
  bool link_to(const std::string& link_path, std::string* error) const { return pty_.link_to(link_path, error); }
  /// "Unplugging": closes the pty; the client reads kDisconnected.
  void close() { pty_.close(); }
  bool is_open() const { return pty_.is_open(); }
  const std::string& slave_path() const { return pty_.slave_path(); }
  int master_fd() const { return pty_.master_fd(); }

  /// Reads what the client sent (waiting up to wait_ms for the first byte), hands it to the
  /// emulator stamped now_ns, steps the emulator to now_ns and writes its output. Output that
  /// cannot be written at once (nobody reading) is dropped, as a UART would. Returns bytes written.
  std::size_t pump(TimeNs now_ns, int wait_ms = 0);
  /// The same, reading the time from `clock` after the wait (real-time use).
  std::size_t pump(const rt::Clock& clock, int wait_ms);

  std::uint64_t bytes_dropped() const { return dropped_; }

  /// Also serves ARCOS on TCP (as MobileSim does on 8101): one client at a time; its bytes go to
  /// the same controller and the controller's output goes to both wires. port 0 picks a free one.
  bool listen_tcp(int port, std::string* error);
  /// The bound TCP port, or 0.
  int tcp_port() const { return tcp_port_; }
  bool tcp_client_connected() const { return tcp_client_fd_ >= 0; }
  ~P3dxPtyServer();

 private:
  void drain_input(int wait_ms);
  std::size_t flush_output();

  P3dxEmulator& emu_;
  drivers::PtyPair pty_;
  void poll_tcp(TimeNs now_ns);
  bool line_speeds_match() const;
  void close_tcp_client();

  std::vector<std::uint8_t> in_, out_;
  std::uint64_t dropped_ = 0;
  int tcp_listen_fd_ = -1, tcp_client_fd_ = -1, tcp_port_ = 0;
};

/// Runs a P3dxPtyServer on its own thread against a clock (MonotonicClock for p3dx-sim).
/// The server's open()/close() must not be called while the runner runs.
class P3dxRealtimeRunner {
 public:
  P3dxRealtimeRunner(P3dxPtyServer& server, const rt::Clock& clock) : server_(server), clock_(clock) {}
  ~P3dxRealtimeRunner() { stop(); }
  void start();
  void stop();

 private:
  P3dxPtyServer& server_;
  const rt::Clock& clock_;
  std::atomic<bool> run_{false};
  std::thread thread_;
};

}  // namespace splam::hil::p3dx
