#pragma once
// Non-blocking fd I/O with poll() timeouts, shared by SerialPort and PtyPair.
// The fd must be O_NONBLOCK; for a tty it must be non-canonical with VMIN >= 1 so that
// "no data" is EAGAIN and read() == 0 really means a hang-up.
#include <cstdint>
#include <span>

#include "drivers/serial/io_result.hpp"

namespace splam::rt { class TimeDomain; }

namespace splam::drivers::detail {

/// Waits up to timeout_ms (< 0: forever, 0: just look) for input, then reads what is there. [rt]
IoResult fd_read_some(int fd, std::span<std::uint8_t> out, int timeout_ms);
/// Writes all of data, waiting for room (partial writes, EAGAIN) up to timeout_ms in total. [rt]
IoResult fd_write_all(int fd, std::span<const std::uint8_t> data, int timeout_ms);
/// fd_read_some on a simulated time domain: the timeout is simulated time; while bytes written
/// into `channel` are not yet read, it waits (in real time) for the kernel to deliver them and
/// returns everything written so far, so what a read returns never depends on the kernel's timing. [rt]
IoResult sim_read_some(rt::TimeDomain& domain, int channel, int fd, std::span<std::uint8_t> out, int timeout_ms);
/// fd_write_all, then the bytes are counted into `channel`. [rt]
IoResult sim_write_all(rt::TimeDomain& domain, int channel, int fd, std::span<const std::uint8_t> data, int timeout_ms);
/// True for the errno values that mean the device or the peer went away.
bool is_disconnect_errno(int e);

}  // namespace splam::drivers::detail
