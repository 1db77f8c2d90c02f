#include "firmware_host/daemon/sd_notify.hpp"

#include <systemd/sd-daemon.h>

#include <cstdlib>
#include <cstring>
#include <limits>

namespace splam::host::daemon {

bool SystemdNotifier::enabled() const {
  const char* socket = std::getenv("NOTIFY_SOCKET");
  return socket != nullptr && socket[0] != '\0';
}

void SystemdNotifier::send(const char* state) const {
  if (!enabled()) return;
  // A negative return (no such socket, queue full) is deliberately ignored: see the header.
  (void)sd_notify(0, state);
}

void SystemdNotifier::ready() const { send("READY=1"); }

void SystemdNotifier::watchdog() const { send("WATCHDOG=1"); }

void SystemdNotifier::stopping() const { send("STOPPING=1"); }

void SystemdNotifier::status(std::string_view text) const {
  if (!enabled()) return;
  static constexpr char kKey[] = "STATUS=";
  char buf[sizeof(kKey) + kMaxStatusBytes];  // key, text, NUL (sizeof(kKey) counts the key's NUL)
  std::memcpy(buf, kKey, sizeof(kKey) - 1);
  std::size_t n = sizeof(kKey) - 1;
  for (const char c : text.substr(0, kMaxStatusBytes)) {
    // A newline would end STATUS= and let the text inject another assignment (READY=1, ...);
    // NUL would end the message early.
    buf[n++] = (c == '\n' || c == '\r' || c == '\0') ? ' ' : c;
  }
  buf[n] = '\0';
  send(buf);
}

std::int64_t SystemdNotifier::watchdog_period_us() const {
  std::uint64_t usec = 0;
  // > 0: WATCHDOG_USEC is set and valid, and WATCHDOG_PID (when set) is this process.
  if (sd_watchdog_enabled(0, &usec) <= 0) return 0;
  if (usec > static_cast<std::uint64_t>(std::numeric_limits<std::int64_t>::max())) {
    return std::numeric_limits<std::int64_t>::max();
  }
  return static_cast<std::int64_t>(usec);
}

}  // namespace splam::host::daemon
