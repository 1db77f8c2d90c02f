#pragma once
// The daemon's side of systemd's notify protocol (Type=notify, WatchdogSec= in systemd/splamd.service):
// a thin wrapper over libsystemd's sd_notify(3) and sd_watchdog_enabled(3).
//
// Outside systemd (NOTIFY_SOCKET unset: a shell, a test, `--sim`) every call does nothing; inside it
// a failed send is ignored, as the protocol intends (the service manager then times the unit out or
// stops it for a missed watchdog, which is the right outcome). No call throws and the wrapper does
// not allocate (STATUS= is built on the stack), so the supervisor may call watchdog() and status()
// from any thread at any time.
//
// The environment is read at every call (as sd_notify itself does): nothing is cached, so the object
// may be created before or after the environment is set. It is never modified (unset_environment 0).
#include <cstddef>
#include <cstdint>
#include <string_view>

namespace splam::host::daemon {

class SystemdNotifier {
 public:
  /// Longest STATUS= text sent; longer text is cut there (systemctl status shows one line anyway).
  static constexpr std::size_t kMaxStatusBytes = 240;

  /// True when the service manager listens (NOTIFY_SOCKET is set and not empty).
  bool enabled() const;

  /// "READY=1": start-up is complete (devices open, threads running). Type=notify waits for it.
  void ready() const;
  /// "STATUS=<text>": one line for `systemctl status`. Newlines (which would start further
  /// assignments) become spaces; text beyond kMaxStatusBytes is dropped.
  void status(std::string_view text) const;
  /// "WATCHDOG=1": the daemon is alive. Send every watchdog_period_us() / 2.
  void watchdog() const;
  /// "STOPPING=1": an orderly shutdown has begun.
  void stopping() const;

  /// The watchdog period the service manager expects (WatchdogSec=, from WATCHDOG_USEC and
  /// WATCHDOG_PID) in microseconds, or 0 when the watchdog is off or meant for another process.
  std::int64_t watchdog_period_us() const;

 private:
  void send(const char* state) const;
};

}  // namespace splam::host::daemon
