#include "drivers/serial/serial_port.hpp"

#include "rt/time_domain.hpp"

#include <fcntl.h>
#include <netdb.h>
#include <netinet/in.h>
#include <netinet/tcp.h>
#include <poll.h>
#include <sys/socket.h>
#include <sys/file.h>
#include <sys/stat.h>
#include <termios.h>
#include <unistd.h>

#include <cerrno>
#include <cstring>
#include <utility>

#include "drivers/serial/fd_io.hpp"

namespace splam::drivers {
namespace {

struct BaudEntry {
  int baud;
  speed_t speed;
};

constexpr BaudEntry kBauds[] = {
    {50, B50},           {75, B75},           {110, B110},         {134, B134},
    {150, B150},         {200, B200},         {300, B300},         {600, B600},
    {1200, B1200},       {1800, B1800},       {2400, B2400},       {4800, B4800},
    {9600, B9600},       {19200, B19200},     {38400, B38400},     {57600, B57600},
    {115200, B115200},   {230400, B230400},   {460800, B460800},   {500000, B500000},
    {576000, B576000},   {921600, B921600},   {1000000, B1000000}, {1152000, B1152000},
    {1500000, B1500000}, {2000000, B2000000}, {2500000, B2500000}, {3000000, B3000000},
    {3500000, B3500000}, {4000000, B4000000},
};

void set_error(std::string* error, const std::string& path, const std::string& why) {
  if (error) *error = "serial port '" + path + "': " + why;
}

// Raw 8N1, no flow control, no modem control lines, VMIN=1/VTIME=0 so that with O_NONBLOCK an
// empty read is EAGAIN and read() == 0 is a hang-up.
bool configure_raw(int fd, speed_t speed, int* err) {
  termios tio{};
  if (::tcgetattr(fd, &tio) != 0) {
    *err = errno;
    return false;
  }
  ::cfmakeraw(&tio);
  tio.c_cflag &= ~static_cast<tcflag_t>(CSTOPB | PARENB | CRTSCTS | CSIZE);
  tio.c_cflag |= CS8 | CLOCAL | CREAD;
  tio.c_iflag &= ~static_cast<tcflag_t>(IXON | IXOFF | IXANY);
  tio.c_cc[VMIN] = 1;
  tio.c_cc[VTIME] = 0;
  if (::cfsetispeed(&tio, speed) != 0 || ::cfsetospeed(&tio, speed) != 0) {
    *err = EINVAL;
    return false;
  }
  if (::tcsetattr(fd, TCSANOW, &tio) != 0) {
    *err = errno;
    return false;
  }
  return true;
}

std::string open_reason(int e) {
  switch (e) {
    case ENOENT: return "no such device (ENOENT)";
    case EACCES: return "permission denied (EACCES; is the user in group 'dialout'?)";
    case EBUSY: return "device busy (EBUSY)";
    case ENXIO: return "no device behind the path (ENXIO)";
    case ENODEV: return "no such device (ENODEV)";
    case EISDIR: return "is a directory";
    default: return std::string(std::strerror(e)) + " (errno " + std::to_string(e) + ")";
  }
}

}  // namespace

std::optional<unsigned> baud_to_speed(int baud) {
  for (const auto& b : kBauds)
    if (b.baud == baud) return static_cast<unsigned>(b.speed);
  return std::nullopt;
}

int speed_to_baud(unsigned speed) {
  for (const auto& b : kBauds)
    if (static_cast<unsigned>(b.speed) == speed) return b.baud;
  return 0;
}

SerialPort::~SerialPort() { close(); }

SerialPort::SerialPort(SerialPort&& other) noexcept
    : fd_(std::exchange(other.fd_, -1)),
      baud_(other.baud_),
      path_(std::move(other.path_)),
      domain_(other.domain_),
      tap_(other.tap_),
      rx_channel_(other.rx_channel_),
      tx_channel_(other.tx_channel_),
      network_(other.network_) {}

SerialPort& SerialPort::operator=(SerialPort&& other) noexcept {
  if (this != &other) {
    close();
    fd_ = std::exchange(other.fd_, -1);
    baud_ = other.baud_;
    path_ = std::move(other.path_);
    domain_ = other.domain_;
    tap_ = other.tap_;
    rx_channel_ = other.rx_channel_;
    tx_channel_ = other.tx_channel_;
    network_ = other.network_;
  }
  return *this;
}

namespace {

/// "tcp:HOST:PORT" (a simulator's ARCOS port: MobileSim and AMRISim serve 8101): a connected,
/// non-blocking socket, or -1 with the reason.
int open_tcp(const std::string& spec, std::string& why) {
  const std::string rest = spec.substr(4);
  const auto colon = rest.rfind(':');
  if (colon == std::string::npos || colon == 0 || colon + 1 == rest.size()) {
    why = "expected tcp:HOST:PORT";
    return -1;
  }
  const std::string host = rest.substr(0, colon), port = rest.substr(colon + 1);
  addrinfo hints{};
  hints.ai_family = AF_UNSPEC;
  hints.ai_socktype = SOCK_STREAM;
  addrinfo* res = nullptr;
  if (const int e = ::getaddrinfo(host.c_str(), port.c_str(), &hints, &res); e != 0) {
    why = std::string("cannot resolve: ") + ::gai_strerror(e);
    return -1;
  }
  int fd = -1;
  for (addrinfo* a = res; a != nullptr && fd < 0; a = a->ai_next) {
    fd = ::socket(a->ai_family, a->ai_socktype | SOCK_NONBLOCK | SOCK_CLOEXEC, a->ai_protocol);
    if (fd < 0) continue;
    if (::connect(fd, a->ai_addr, a->ai_addrlen) == 0) break;  // at once (loopback)
    if (errno == EINPROGRESS) {
      pollfd p{fd, POLLOUT, 0};
      int soerr = 0;
      socklen_t len = sizeof soerr;
      if (::poll(&p, 1, 2000) == 1 && ::getsockopt(fd, SOL_SOCKET, SO_ERROR, &soerr, &len) == 0 && soerr == 0) break;
      why = std::string("cannot connect: ") + (soerr != 0 ? std::strerror(soerr) : "timed out");
    } else {
      why = std::string("cannot connect: ") + std::strerror(errno);
    }
    ::close(fd);
    fd = -1;
  }
  ::freeaddrinfo(res);
  if (fd >= 0) {
    const int one = 1;
    ::setsockopt(fd, IPPROTO_TCP, TCP_NODELAY, &one, sizeof one);  // small packets, sent at once
  }
  return fd;
}

}  // namespace

bool SerialPort::open(const std::string& path, int baud, std::string* error) {
  close();
  path_ = path;
  if (path.rfind("tcp:", 0) == 0) {
    std::string why;
    const int fd = open_tcp(path, why);
    if (fd < 0) {
      set_error(error, path, why);
      return false;
    }
    fd_ = fd;
    baud_ = baud;
    network_ = true;
    rx_channel_ = tx_channel_ = -1;
    return true;
  }
  network_ = false;
  const auto speed = baud_to_speed(baud);
  if (!speed) {
    set_error(error, path, "baud " + std::to_string(baud) + " is not a rate termios supports");
    return false;
  }
  const int fd = ::open(path.c_str(), O_RDWR | O_NOCTTY | O_NONBLOCK | O_CLOEXEC);
  if (fd < 0) {
    set_error(error, path, "cannot open: " + open_reason(errno));
    return false;
  }
  if (!::isatty(fd)) {
    ::close(fd);
    set_error(error, path, "not a tty (not a serial device)");
    return false;
  }
  // flock, not TIOCEXCL: root ignores TIOCEXCL. The lock belongs to this open file description, so
  // a second open (even in this process) is refused until close().
  if (::flock(fd, LOCK_EX | LOCK_NB) != 0) {
    const int e = errno;
    ::close(fd);
    if (e == EWOULDBLOCK)
      set_error(error, path, "busy: locked by another process or handle (flock)");
    else
      set_error(error, path, std::string("cannot lock: ") + std::strerror(e));
    return false;
  }
  int err = 0;
  if (!configure_raw(fd, static_cast<speed_t>(*speed), &err)) {
    ::close(fd);
    set_error(error, path,
              "cannot set raw 8N1 at " + std::to_string(baud) + " baud: " + std::strerror(err));
    return false;
  }
  ::tcflush(fd, TCIOFLUSH);  // nothing stale from before we owned it
  fd_ = fd;
  rx_channel_ = rt::pty_channel(path, true);
  tx_channel_ = rt::pty_channel(path, false);
  // What tcflush threw away is not coming.
  if (domain_ != nullptr) domain_->consumed(rx_channel_, domain_->pending(rx_channel_));
  baud_ = baud;
  return true;
}

bool SerialPort::reopen(std::string* error) {
  const std::string path = path_;
  const int baud = baud_;
  close();
  if (path.empty() || baud == 0) {
    if (error) *error = "serial port: reopen() before any successful open()";
    return false;
  }
  return open(path, baud, error);
}

IoResult SerialPort::read_some(std::span<std::uint8_t> out, int timeout_ms) {
  const IoResult r = domain_ != nullptr && domain_->simulated()
                         ? detail::sim_read_some(*domain_, rx_channel_, fd_, out, timeout_ms)
                         : detail::fd_read_some(fd_, out, timeout_ms);
  if (tap_ != nullptr && r.bytes > 0) tap_->on_read(out.first(r.bytes));
  return r;
}

IoResult SerialPort::write_all(std::span<const std::uint8_t> data, int timeout_ms) {
  const IoResult r = domain_ != nullptr && domain_->simulated()
                         ? detail::sim_write_all(*domain_, tx_channel_, fd_, data, timeout_ms)
                         : detail::fd_write_all(fd_, data, timeout_ms);
  if (tap_ != nullptr && r.bytes > 0) tap_->on_written(data.first(r.bytes));
  return r;
}

bool SerialPort::set_baud(int baud) {
  if (fd_ < 0) return false;
  if (network_) {  // no line speed on a socket (a simulator's HOSTBAUD is accepted and ignored)
    baud_ = baud;
    return true;
  }
  const auto speed = baud_to_speed(baud);
  if (!speed) return false;
  termios tio{};
  if (::tcgetattr(fd_, &tio) != 0) return false;
  if (::cfsetispeed(&tio, static_cast<speed_t>(*speed)) != 0 ||
      ::cfsetospeed(&tio, static_cast<speed_t>(*speed)) != 0)
    return false;
  if (::tcsetattr(fd_, TCSANOW, &tio) != 0) return false;
  baud_ = baud;
  return true;
}

void SerialPort::flush_input() {
  if (fd_ < 0) return;
  if (domain_ != nullptr && domain_->simulated()) {
    // Discard exactly what was written so far, whatever the kernel has delivered yet: the same
    // bytes are discarded on every run (and in a replay of it).
    std::uint8_t junk[256];
    while (domain_->pending(rx_channel_) > 0) {
      if (read_some(junk, 0).status != IoStatus::kOk) break;
    }
    return;
  }
  if (network_) {
    std::uint8_t junk[256];
    while (detail::fd_read_some(fd_, junk, 0).status == IoStatus::kOk) {
    }
    return;
  }
  ::tcflush(fd_, TCIFLUSH);
}

bool SerialPort::drain() { return fd_ >= 0 && (network_ || ::tcdrain(fd_) == 0); }

void SerialPort::close() {
  if (fd_ >= 0) {
    ::close(fd_);  // releases the flock too
    fd_ = -1;
  }
}

}  // namespace splam::drivers
