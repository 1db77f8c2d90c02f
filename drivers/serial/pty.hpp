#pragma once
// A pseudo-terminal pair for emulators and tests: the emulated device holds the master; clients
// (SerialPort) open slave_path() like a real /dev/ttyUSB*. The slave is put in raw mode.
//
// The pair keeps its own slave fd open for its whole life, so the master never sees a spurious
// hang-up (EIO) while no client has the slave open, e.g. between a client's close and reopen.
// close() closes the master: clients then read IoStatus::kDisconnected, as with an unplugged USB.
#include <cstdint>
#include <span>
#include <string>

#include "drivers/serial/io_result.hpp"

namespace splam::rt { class TimeDomain; }

namespace splam::drivers {

class PtyPair {
 public:
  PtyPair() = default;
  ~PtyPair();
  PtyPair(const PtyPair&) = delete;
  PtyPair& operator=(const PtyPair&) = delete;
  PtyPair(PtyPair&& other) noexcept;
  PtyPair& operator=(PtyPair&& other) noexcept;

  /// openpty(); raw mode on the slave, master non-blocking. False + message on failure.
  bool open(std::string* error);
  int master_fd() const { return master_fd_; }
  const std::string& slave_path() const { return slave_path_; }
  bool is_open() const { return master_fd_ >= 0; }

  /// Device side: what the client wrote. Same semantics as SerialPort::read_some. [rt]
  IoResult read_master(std::span<std::uint8_t> out, int timeout_ms);
  /// Device side: send to the client. [rt]
  IoResult write_master(std::span<const std::uint8_t> data, int timeout_ms);

  /// The baud rate the client last set on the slave (what an emulator compares with its own
  /// rate to decide whether the client "hears" it), or 0 if unknown.
  int slave_baud() const;

  /// Points link_path at slave_path(), atomically replacing an existing link (symlink + rename),
  /// so a client configured with a stable path finds a new pty after the "device" came back.
  /// Creates the link's folder if missing.
  bool link_to(const std::string& link_path, std::string* error) const;

  /// Waits go through `domain` (nullptr: real time); kept over close() and open().
  void attach(rt::TimeDomain* domain) { domain_ = domain; }

  /// Closes both ends (clients see kDisconnected).
  void close();

 private:
  int master_fd_ = -1;
  int slave_keep_fd_ = -1;  // held open so the master does not read EIO between clients
  std::string slave_path_;
  rt::TimeDomain* domain_ = nullptr;
  int to_host_channel_ = -1, from_host_channel_ = -1;
};

}  // namespace splam::drivers
