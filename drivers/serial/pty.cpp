#include "drivers/serial/pty.hpp"

#include <fcntl.h>
#include <pty.h>
#include <termios.h>
#include <unistd.h>

#include <cerrno>
#include <cstdio>
#include <cstring>
#include <filesystem>
#include <system_error>
#include <utility>

#include "drivers/serial/fd_io.hpp"
#include "drivers/serial/serial_port.hpp"
#include "rt/time_domain.hpp"

namespace splam::drivers {

PtyPair::~PtyPair() { close(); }

PtyPair::PtyPair(PtyPair&& other) noexcept
    : master_fd_(std::exchange(other.master_fd_, -1)),
      slave_keep_fd_(std::exchange(other.slave_keep_fd_, -1)),
      slave_path_(std::move(other.slave_path_)),
      domain_(other.domain_),
      to_host_channel_(other.to_host_channel_),
      from_host_channel_(other.from_host_channel_) {}

PtyPair& PtyPair::operator=(PtyPair&& other) noexcept {
  if (this != &other) {
    close();
    master_fd_ = std::exchange(other.master_fd_, -1);
    slave_keep_fd_ = std::exchange(other.slave_keep_fd_, -1);
    slave_path_ = std::move(other.slave_path_);
    domain_ = other.domain_;
    to_host_channel_ = other.to_host_channel_;
    from_host_channel_ = other.from_host_channel_;
  }
  return *this;
}

bool PtyPair::open(std::string* error) {
  close();
  int master = -1;
  int slave = -1;
  char name[256] = {};
  if (::openpty(&master, &slave, name, nullptr, nullptr) != 0) {
    if (error) *error = std::string("pty: openpty failed: ") + std::strerror(errno);
    return false;
  }
  auto fail = [&](const char* what) {
    const int e = errno;
    ::close(master);
    ::close(slave);
    if (error) *error = std::string("pty ") + name + ": " + what + ": " + std::strerror(e);
    return false;
  };
  termios tio{};
  if (::tcgetattr(slave, &tio) != 0) return fail("tcgetattr");
  ::cfmakeraw(&tio);  // no echo, no line editing, no CR/LF translation: bytes pass untouched
  tio.c_cflag |= CLOCAL | CREAD;
  tio.c_cc[VMIN] = 1;
  tio.c_cc[VTIME] = 0;
  if (::tcsetattr(slave, TCSANOW, &tio) != 0) return fail("tcsetattr");
  for (int fd : {master, slave}) {
    const int fl = ::fcntl(fd, F_GETFL);
    if (fl < 0 || ::fcntl(fd, F_SETFL, fl | O_NONBLOCK) != 0) return fail("fcntl O_NONBLOCK");
    ::fcntl(fd, F_SETFD, FD_CLOEXEC);
  }
  master_fd_ = master;
  slave_keep_fd_ = slave;
  slave_path_ = name;
  to_host_channel_ = rt::pty_channel(slave_path_, true);
  from_host_channel_ = rt::pty_channel(slave_path_, false);
  return true;
}

IoResult PtyPair::read_master(std::span<std::uint8_t> out, int timeout_ms) {
  if (domain_ != nullptr && domain_->simulated())
    return detail::sim_read_some(*domain_, from_host_channel_, master_fd_, out, timeout_ms);
  return detail::fd_read_some(master_fd_, out, timeout_ms);
}

IoResult PtyPair::write_master(std::span<const std::uint8_t> data, int timeout_ms) {
  if (domain_ != nullptr && domain_->simulated())
    return detail::sim_write_all(*domain_, to_host_channel_, master_fd_, data, timeout_ms);
  return detail::fd_write_all(master_fd_, data, timeout_ms);
}

int PtyPair::slave_baud() const {
  if (slave_keep_fd_ < 0) return 0;
  termios tio{};
  if (::tcgetattr(slave_keep_fd_, &tio) != 0) return 0;
  return speed_to_baud(static_cast<unsigned>(::cfgetospeed(&tio)));
}

bool PtyPair::link_to(const std::string& link_path, std::string* error) const {
  if (slave_path_.empty()) {
    if (error) *error = "pty: link_to('" + link_path + "') before open()";
    return false;
  }
  // The link's folder (e.g. /tmp/splamd-sim) may not exist yet on a fresh machine.
  const std::filesystem::path parent = std::filesystem::path(link_path).parent_path();
  std::error_code ec;
  if (!parent.empty()) std::filesystem::create_directories(parent, ec);
  if (ec) {
    if (error) *error = "pty: cannot create the folder of '" + link_path + "': " + ec.message();
    return false;
  }
  const std::string tmp = link_path + ".tmp." + std::to_string(::getpid());
  ::unlink(tmp.c_str());
  if (::symlink(slave_path_.c_str(), tmp.c_str()) != 0 ||
      std::rename(tmp.c_str(), link_path.c_str()) != 0) {
    const int e = errno;
    ::unlink(tmp.c_str());
    if (error)
      *error = "pty: cannot link '" + link_path + "' -> '" + slave_path_ + "': " + std::strerror(e);
    return false;
  }
  return true;
}

void PtyPair::close() {
  if (domain_ != nullptr && master_fd_ >= 0) {
    // Bytes in flight on a closed pty are never read.
    domain_->consumed(to_host_channel_, domain_->pending(to_host_channel_));
    domain_->consumed(from_host_channel_, domain_->pending(from_host_channel_));
  }
  if (master_fd_ >= 0) ::close(master_fd_);
  if (slave_keep_fd_ >= 0) ::close(slave_keep_fd_);
  master_fd_ = -1;
  slave_keep_fd_ = -1;
}

}  // namespace splam::drivers
