#pragma once
// A termios serial port: raw 8N1, no flow control, non-blocking fd with poll() timeouts, exclusive
// via flock(LOCK_EX|LOCK_NB) (TIOCEXCL does not stop root). A vanished device (USB unplugged, pty
// master closed) reads as IoStatus::kDisconnected; close() then open() again (or reopen()).
//
// Threads: read_some() and write_all() may run concurrently from two threads (one reader, one
// writer); open/close/set_baud must not run concurrently with anything else.
#include <cstdint>
#include <optional>
#include <span>
#include <string>

#include "drivers/serial/io_result.hpp"

namespace splam::rt { class TimeDomain; }

namespace splam::drivers {

/// Sees every byte a port reads and writes (the recorder). Called on the port's thread. [rt]
class IoTap {
 public:
  virtual ~IoTap() = default;
  virtual void on_read(std::span<const std::uint8_t> bytes) = 0;
  virtual void on_written(std::span<const std::uint8_t> bytes) = 0;
};

/// termios speed constant for a baud rate in bits/s, or nullopt if termios has none.
std::optional<unsigned> baud_to_speed(int baud);
/// Baud rate in bits/s for a termios speed constant, or 0 if unknown.
int speed_to_baud(unsigned speed);

class SerialPort {
 public:
  SerialPort() = default;
  ~SerialPort();  // closes
  SerialPort(const SerialPort&) = delete;
  SerialPort& operator=(const SerialPort&) = delete;
  SerialPort(SerialPort&& other) noexcept;
  SerialPort& operator=(SerialPort&& other) noexcept;

  /// Opens path ("tcp:HOST:PORT" connects to a simulator's serial-over-TCP port instead; symlinks followed) at baud (any rate termios has a constant for: 9600..230400,
  /// 460800, 500000, ...). On failure returns false and, if error is given, a message naming the
  /// path and the reason (no such device, permission, not a tty, locked by another process, baud).
  bool open(const std::string& path, int baud, std::string* error);
  /// Closes, then opens the last path at the current baud again (after a disconnect).
  bool reopen(std::string* error);

  /// Waits up to timeout_ms (< 0: forever, 0: no wait) for input, reads what is there. [rt]
  IoResult read_some(std::span<std::uint8_t> out, int timeout_ms);
  /// Writes everything, coping with partial writes and EAGAIN, within timeout_ms in total. [rt]
  IoResult write_all(std::span<const std::uint8_t> data, int timeout_ms);

  /// Changes the line speed now (pending output is not waited for: call drain() first if needed).
  bool set_baud(int baud);
  int baud() const { return baud_; }
  /// Discards input received but not read (stale replies after a reconnect or a baud change).
  void flush_input();
  /// Waits until all written output has been transmitted.
  bool drain();
  void close();

  /// Waits go through `domain` (nullptr: real time, poll()); every byte moved is shown to `tap`.
  /// Kept over close() and reopen().
  void attach(rt::TimeDomain* domain, IoTap* tap) {
    domain_ = domain;
    tap_ = tap;
  }

  bool is_open() const { return fd_ >= 0; }
  /// Opened as tcp:HOST:PORT (no line speed, no transmission time).
  bool network() const { return network_; }
  int fd() const { return fd_; }
  const std::string& path() const { return path_; }

 private:
  int fd_ = -1;
  int baud_ = 0;
  std::string path_;
  rt::TimeDomain* domain_ = nullptr;
  IoTap* tap_ = nullptr;
  int rx_channel_ = -1, tx_channel_ = -1;  // a simulated domain's byte counts (ptys only)
  bool network_ = false;
};

}  // namespace splam::drivers
