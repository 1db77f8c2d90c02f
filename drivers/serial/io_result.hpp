#pragma once
// Result of one I/O call on a serial port or a pty end. A vanished device is kDisconnected, never
// garbage bytes and never an ordinary error, so callers can close and reopen.
#include <cstddef>

namespace splam::drivers {

enum class IoStatus {
  kOk,            // bytes > 0 moved
  kTimeout,       // nothing (read) or not everything (write) moved before the timeout
  kDisconnected,  // the peer or device is gone (EIO, ENODEV, ENXIO, hang-up, read() == 0)
  kError,         // anything else; error_number says what
};

struct IoResult {
  IoStatus status = IoStatus::kOk;
  std::size_t bytes = 0;  // moved by this call (also on timeout/disconnect for writes)
  int error_number = 0;   // errno when status is kDisconnected or kError, else 0
};

constexpr const char* to_string(IoStatus s) {
  switch (s) {
    case IoStatus::kOk: return "ok";
    case IoStatus::kTimeout: return "timeout";
    case IoStatus::kDisconnected: return "disconnected";
    case IoStatus::kError: return "error";
  }
  return "?";
}

}  // namespace splam::drivers
