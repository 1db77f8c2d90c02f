// SystemdNotifier against a fake service manager: an AF_UNIX datagram socket bound in a fresh
// directory and named in NOTIFY_SOCKET, as systemd does for Type=notify units.
#include <catch2/catch.hpp>

#include <sys/socket.h>
#include <sys/time.h>
#include <sys/un.h>
#include <unistd.h>

#include <cerrno>
#include <cstdlib>
#include <cstring>
#include <filesystem>
#include <optional>
#include <string>

#include "firmware_host/daemon/sd_notify.hpp"

using splam::host::daemon::SystemdNotifier;

namespace {

// The notify environment of the test process, cleared on entry and on exit so that no case sees
// what another left (or what a ctest run under systemd would give).
struct CleanNotifyEnv {
  CleanNotifyEnv() { clear(); }
  ~CleanNotifyEnv() { clear(); }
  static void clear() {
    ::unsetenv("NOTIFY_SOCKET");
    ::unsetenv("WATCHDOG_USEC");
    ::unsetenv("WATCHDOG_PID");
  }
};

// The fake manager's end: a bound datagram socket in a mkdtemp directory, NOTIFY_SOCKET set to it.
class FakeNotifySocket {
 public:
  FakeNotifySocket() {
    char tmpl[] = "/tmp/splamd-notify-XXXXXX";
    REQUIRE(::mkdtemp(tmpl) != nullptr);
    dir_ = tmpl;
    path_ = (dir_ / "notify").string();
    fd_ = ::socket(AF_UNIX, SOCK_DGRAM | SOCK_CLOEXEC, 0);
    REQUIRE(fd_ >= 0);
    sockaddr_un addr{};
    addr.sun_family = AF_UNIX;
    REQUIRE(path_.size() < sizeof(addr.sun_path));
    std::memcpy(addr.sun_path, path_.c_str(), path_.size() + 1);
    REQUIRE(::bind(fd_, reinterpret_cast<const sockaddr*>(&addr), sizeof(addr)) == 0);
    timeval tv{};
    tv.tv_sec = 2;  // a missing datagram fails the test instead of hanging it
    REQUIRE(::setsockopt(fd_, SOL_SOCKET, SO_RCVTIMEO, &tv, sizeof(tv)) == 0);
    REQUIRE(::setenv("NOTIFY_SOCKET", path_.c_str(), 1) == 0);
  }
  ~FakeNotifySocket() {
    if (fd_ >= 0) ::close(fd_);
    std::error_code ec;
    std::filesystem::remove_all(dir_, ec);
  }
  FakeNotifySocket(const FakeNotifySocket&) = delete;
  FakeNotifySocket& operator=(const FakeNotifySocket&) = delete;

  // The next datagram, or nullopt after the 2 s timeout.
  std::optional<std::string> receive() const {
    char buf[4096];
    const ssize_t n = ::recv(fd_, buf, sizeof(buf), 0);
    if (n < 0) return std::nullopt;
    return std::string(buf, static_cast<std::size_t>(n));
  }
  // True when nothing is waiting (a non-blocking peek).
  bool empty() const {
    char c;
    return ::recv(fd_, &c, 1, MSG_DONTWAIT | MSG_PEEK) < 0 && (errno == EAGAIN || errno == EWOULDBLOCK);
  }
  const std::string& path() const { return path_; }
  const std::filesystem::path& dir() const { return dir_; }

 private:
  std::filesystem::path dir_;
  std::string path_;
  int fd_ = -1;
};

}  // namespace

TEST_CASE("sd_notify: each call sends its exact datagram to NOTIFY_SOCKET", "[host][daemon]") {
  CleanNotifyEnv env;
  FakeNotifySocket manager;
  const SystemdNotifier notifier;
  CHECK(notifier.enabled());

  notifier.ready();
  CHECK(manager.receive() == std::optional<std::string>("READY=1"));
  notifier.status("localizing, 1234 scans, quality 0.93");
  CHECK(manager.receive() == std::optional<std::string>("STATUS=localizing, 1234 scans, quality 0.93"));
  notifier.watchdog();
  CHECK(manager.receive() == std::optional<std::string>("WATCHDOG=1"));
  notifier.stopping();
  CHECK(manager.receive() == std::optional<std::string>("STOPPING=1"));
  CHECK(manager.empty());
}

TEST_CASE("sd_notify: STATUS= stays one assignment on one line", "[host][daemon]") {
  CleanNotifyEnv env;
  FakeNotifySocket manager;
  const SystemdNotifier notifier;

  // A newline would let the text start a second assignment (here a forged READY=1).
  notifier.status("device lost\nREADY=1");
  CHECK(manager.receive() == std::optional<std::string>("STATUS=device lost READY=1"));

  notifier.status("");
  CHECK(manager.receive() == std::optional<std::string>("STATUS="));

  const std::string longer(SystemdNotifier::kMaxStatusBytes + 100, 'x');
  notifier.status(longer);
  CHECK(manager.receive() == std::optional<std::string>("STATUS=" + std::string(SystemdNotifier::kMaxStatusBytes, 'x')));
  CHECK(manager.empty());
}

TEST_CASE("sd_notify: the watchdog period comes from WATCHDOG_USEC for this process", "[host][daemon]") {
  CleanNotifyEnv env;
  const SystemdNotifier notifier;
  CHECK(notifier.watchdog_period_us() == 0);  // no watchdog asked for

  REQUIRE(::setenv("WATCHDOG_USEC", "5000000", 1) == 0);  // WatchdogSec=5s
  CHECK(notifier.watchdog_period_us() == 5'000'000);

  const std::string self = std::to_string(::getpid());
  REQUIRE(::setenv("WATCHDOG_PID", self.c_str(), 1) == 0);
  CHECK(notifier.watchdog_period_us() == 5'000'000);

  // Meant for another process (a parent that did not unset it): not ours to pet.
  const std::string other = std::to_string(::getpid() + 1);
  REQUIRE(::setenv("WATCHDOG_PID", other.c_str(), 1) == 0);
  CHECK(notifier.watchdog_period_us() == 0);

  REQUIRE(::setenv("WATCHDOG_PID", self.c_str(), 1) == 0);
  REQUIRE(::setenv("WATCHDOG_USEC", "0", 1) == 0);
  CHECK(notifier.watchdog_period_us() == 0);
  REQUIRE(::setenv("WATCHDOG_USEC", "not a number", 1) == 0);
  CHECK(notifier.watchdog_period_us() == 0);

  // The watchdog period does not depend on NOTIFY_SOCKET (the supervisor asks before it pets).
  REQUIRE(::setenv("WATCHDOG_USEC", "2500000", 1) == 0);
  CHECK_FALSE(notifier.enabled());
  CHECK(notifier.watchdog_period_us() == 2'500'000);
}

TEST_CASE("sd_notify: outside systemd every call is a harmless no-op", "[host][daemon]") {
  CleanNotifyEnv env;
  const SystemdNotifier notifier;
  CHECK_FALSE(notifier.enabled());
  CHECK_NOTHROW(notifier.ready());
  CHECK_NOTHROW(notifier.status("idle"));
  CHECK_NOTHROW(notifier.watchdog());
  CHECK_NOTHROW(notifier.stopping());
  CHECK(notifier.watchdog_period_us() == 0);

  // Set but empty counts as unset.
  REQUIRE(::setenv("NOTIFY_SOCKET", "", 1) == 0);
  CHECK_FALSE(notifier.enabled());
  CHECK_NOTHROW(notifier.ready());
}

TEST_CASE("sd_notify: a manager that went away is ignored", "[host][daemon]") {
  CleanNotifyEnv env;
  std::string gone;
  {
    FakeNotifySocket manager;
    gone = manager.path();
  }
  REQUIRE(::setenv("NOTIFY_SOCKET", gone.c_str(), 1) == 0);  // the socket and its directory are gone
  const SystemdNotifier notifier;
  CHECK(notifier.enabled());
  CHECK_NOTHROW(notifier.ready());
  CHECK_NOTHROW(notifier.status("still here"));
  CHECK_NOTHROW(notifier.watchdog());
  CHECK_NOTHROW(notifier.stopping());
}
