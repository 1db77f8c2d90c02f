#include "drivers/serial/fd_io.hpp"

#include <poll.h>
#include <unistd.h>

#include <cerrno>

#include "rt/clock.hpp"
#include "rt/time_domain.hpp"

namespace splam::drivers::detail {
namespace {

// Milliseconds left until deadline_ns (rounded up so we never spin on a sub-ms remainder);
// -1 for "forever".
int remaining_ms(rt::TimeNs deadline_ns, bool forever) {
  if (forever) return -1;
  const rt::TimeNs left_ns = deadline_ns - rt::monotonic_now_ns();
  if (left_ns <= 0) return 0;
  return static_cast<int>((left_ns + rt::kNsPerMs - 1) / rt::kNsPerMs);
}

// Waits for `events`; returns revents, 0 on timeout, -1 with errno on failure. Retries EINTR.
int wait_for(int fd, short events, rt::TimeNs deadline_ns, bool forever) {
  for (;;) {
    pollfd p{fd, events, 0};
    const int r = ::poll(&p, 1, remaining_ms(deadline_ns, forever));
    if (r > 0) return p.revents == 0 ? events : p.revents;
    if (r == 0) return 0;
    if (errno != EINTR) return -1;
  }
}

}  // namespace

bool is_disconnect_errno(int e) {
  return e == EIO || e == ENODEV || e == ENXIO || e == EPIPE || e == ECONNRESET || e == ESHUTDOWN;
}

IoResult fd_read_some(int fd, std::span<std::uint8_t> out, int timeout_ms) {
  if (fd < 0) return {IoStatus::kError, 0, EBADF};
  if (out.empty()) return {IoStatus::kOk, 0, 0};
  const bool forever = timeout_ms < 0;
  const rt::TimeNs deadline_ns =
      rt::monotonic_now_ns() + static_cast<rt::TimeNs>(timeout_ms) * rt::kNsPerMs;
  bool hung_up = false;
  for (;;) {
    const ssize_t n = ::read(fd, out.data(), out.size());
    if (n > 0) return {IoStatus::kOk, static_cast<std::size_t>(n), 0};
    if (n == 0) return {IoStatus::kDisconnected, 0, 0};  // hang-up (VMIN >= 1: never "no data")
    const int e = errno;
    if (e == EINTR) continue;
    if (is_disconnect_errno(e)) return {IoStatus::kDisconnected, 0, e};
    if (e != EAGAIN && e != EWOULDBLOCK) return {IoStatus::kError, 0, e};
    // Poll said hang-up/error but there is nothing to read: the peer is gone, do not spin.
    if (hung_up) return {IoStatus::kDisconnected, 0, EIO};
    const int rev = wait_for(fd, POLLIN, deadline_ns, forever);
    if (rev == 0) return {IoStatus::kTimeout, 0, 0};
    if (rev < 0) return {IoStatus::kError, 0, errno};
    if (rev & POLLNVAL) return {IoStatus::kError, 0, EBADF};
    hung_up = (rev & (POLLHUP | POLLERR)) != 0 && (rev & POLLIN) == 0;
  }
}

IoResult fd_write_all(int fd, std::span<const std::uint8_t> data, int timeout_ms) {
  if (fd < 0) return {IoStatus::kError, 0, EBADF};
  const bool forever = timeout_ms < 0;
  const rt::TimeNs deadline_ns =
      rt::monotonic_now_ns() + static_cast<rt::TimeNs>(timeout_ms) * rt::kNsPerMs;
  std::size_t done = 0;
  while (done < data.size()) {
    const ssize_t n = ::write(fd, data.data() + done, data.size() - done);
    if (n > 0) {
      done += static_cast<std::size_t>(n);
      continue;
    }
    const int e = n == 0 ? EAGAIN : errno;
    if (e == EINTR) continue;
    if (is_disconnect_errno(e)) return {IoStatus::kDisconnected, done, e};
    if (e != EAGAIN && e != EWOULDBLOCK) return {IoStatus::kError, done, e};
    const int rev = wait_for(fd, POLLOUT, deadline_ns, forever);
    if (rev == 0) return {IoStatus::kTimeout, done, 0};
    if (rev < 0) return {IoStatus::kError, done, errno};
    if (rev & POLLNVAL) return {IoStatus::kError, done, EBADF};
    if ((rev & (POLLHUP | POLLERR)) && !(rev & POLLOUT)) return {IoStatus::kDisconnected, done, EIO};
  }
  return {IoStatus::kOk, done, 0};
}

IoResult sim_read_some(rt::TimeDomain& domain, int channel, int fd, std::span<std::uint8_t> out, int timeout_ms) {
  if (fd < 0) return {IoStatus::kError, 0, EBADF};
  if (out.empty()) return {IoStatus::kOk, 0, 0};
  const rt::TimeNs deadline_ns =
      timeout_ms < 0 ? rt::kForever : domain.now_ns() + static_cast<rt::TimeNs>(timeout_ms) * rt::kNsPerMs;
  std::size_t total = 0;
  int stalls = 0;
  for (;;) {
    const IoResult r = fd_read_some(fd, out.subspan(total), 0);
    if (r.status == IoStatus::kOk) {
      total += r.bytes;
      domain.consumed(channel, r.bytes);
      stalls = 0;
    } else if (r.status != IoStatus::kTimeout) {
      if (total > 0) return {IoStatus::kOk, total, 0};  // the loss shows at the next read
      return r;
    }
    const std::size_t left = domain.pending(channel);
    if (total == out.size() || (total > 0 && left == 0)) return {IoStatus::kOk, total, 0};
    if (left > 0) {
      // Written but not delivered yet: the kernel's pty work runs within microseconds. A count
      // that stays unmatched for a second (bytes lost when a pty was closed) is forgotten.
      if (++stalls > 1000) {
        domain.consumed(channel, left);
        continue;
      }
      pollfd p{fd, POLLIN, 0};
      (void)::poll(&p, 1, 1);
      continue;
    }
    const rt::WakeReason why = domain.wait(rt::WaitSpec{deadline_ns, fd, channel, -1}, nullptr);
    if (why == rt::WakeReason::kDeadline || why == rt::WakeReason::kStopping) {
      return total > 0 ? IoResult{IoStatus::kOk, total, 0} : IoResult{IoStatus::kTimeout, 0, 0};
    }
  }
}

IoResult sim_write_all(rt::TimeDomain& domain, int channel, int fd, std::span<const std::uint8_t> data, int timeout_ms) {
  const IoResult r = fd_write_all(fd, data, timeout_ms);
  domain.wrote(channel, r.bytes);
  return r;
}

}  // namespace splam::drivers::detail
