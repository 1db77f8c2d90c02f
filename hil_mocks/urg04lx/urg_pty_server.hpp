#pragma once
// Puts a UrgEmulator on a pseudo-terminal: clients open slave_path() (or a stable symlink made with
// link_to()) like /dev/ttyACM0. pump() moves bytes both ways and steps the emulator: a test calls
// it in lockstep on a SimClock, UrgRealtimeRunner on a thread in real time. The emulator is only
// touched under the server's mutex, so tests may inject faults or read the truth from any thread.
#include <atomic>
#include <cstdint>
#include <mutex>
#include <string>
#include <thread>
#include <vector>

#include "drivers/serial/pty.hpp"
#include "hil_mocks/urg04lx/urg_emulator.hpp"
#include "rt/clock.hpp"

namespace splam::hil {

class UrgPtyServer {
 public:
  explicit UrgPtyServer(UrgEmulator& emu) : emu_(emu) {}

  /// A fresh pty ("plugging in"); closes any previous one. If a link path was set, relinks it.
  bool open(std::string* error);
  /// Keeps link_path pointing at the current pty (now and after every replug).
  bool set_link(const std::string& link_path, std::string* error);
  std::string slave_path() const;
  bool is_open() const;

  /// Reads what the client sent (waiting up to wait_ms, less if a frame falls due sooner), hands it
  /// to the emulator, steps it to the time after the wait and writes its output. Output the client
  /// does not take is kept up to 64 kB, then dropped, as a USB device's host buffer would.
  void pump(const rt::Clock& clock, int wait_ms);

  /// Unplug / replug, applied by the next pump() (safe from any thread). A replug is a power
  /// cycle: the sensor is back in SCIP 1.1 with its timer restarted, on a new pty.
  void request_unplug() { unplug_.store(true); }
  void request_replug() { replug_.store(true); }

  /// Runs fn(emulator) under the server's lock.
  template <class Fn>
  auto with_emulator(Fn&& fn) {
    std::lock_guard<std::mutex> lock(mu_);
    return fn(emu_);
  }

  std::uint64_t bytes_dropped() const { return dropped_.load(); }

 private:
  bool open_locked(std::string* error);
  void flush_output();

  UrgEmulator& emu_;
  mutable std::mutex mu_;
  drivers::PtyPair pty_;
  std::string link_path_;
  std::string pending_out_;
  std::atomic<bool> unplug_{false}, replug_{false};
  std::atomic<std::uint64_t> dropped_{0};
};

/// Runs a UrgPtyServer's pump() on its own thread against a clock (MonotonicClock for urg-sim).
class UrgRealtimeRunner {
 public:
  UrgRealtimeRunner(UrgPtyServer& server, const rt::Clock& clock) : server_(server), clock_(clock) {}
  ~UrgRealtimeRunner() { stop(); }
  void start();
  void stop();

 private:
  UrgPtyServer& server_;
  const rt::Clock& clock_;
  std::atomic<bool> run_{false};
  std::thread thread_;
};

}  // namespace splam::hil
