#include "hil_mocks/p3dx/p3dx_pty_server.hpp"

#include <arpa/inet.h>
#include <fcntl.h>
#include <netinet/in.h>
#include <sys/socket.h>
#include <unistd.h>

#include <array>
#include <cerrno>
#include <chrono>
#include <cstring>

namespace splam::hil::p3dx {

P3dxPtyServer::~P3dxPtyServer() {
  close_tcp_client();
  if (tcp_listen_fd_ >= 0) ::close(tcp_listen_fd_);
}

bool P3dxPtyServer::listen_tcp(int port, std::string* error) {
  const int fd = ::socket(AF_INET, SOCK_STREAM | SOCK_NONBLOCK | SOCK_CLOEXEC, 0);
  if (fd < 0) {
    if (error) *error = std::string("tcp: socket: ") + std::strerror(errno);
    return false;
  }
  const int one = 1;
  ::setsockopt(fd, SOL_SOCKET, SO_REUSEADDR, &one, sizeof one);
  sockaddr_in a{};
  a.sin_family = AF_INET;
  a.sin_addr.s_addr = htonl(INADDR_LOOPBACK);
  a.sin_port = htons(static_cast<std::uint16_t>(port));
  if (::bind(fd, reinterpret_cast<sockaddr*>(&a), sizeof a) != 0 || ::listen(fd, 1) != 0) {
    if (error) *error = "tcp: port " + std::to_string(port) + ": " + std::strerror(errno);
    ::close(fd);
    return false;
  }
  socklen_t len = sizeof a;
  ::getsockname(fd, reinterpret_cast<sockaddr*>(&a), &len);
  tcp_port_ = ntohs(a.sin_port);
  tcp_listen_fd_ = fd;
  return true;
}

void P3dxPtyServer::close_tcp_client() {
  if (tcp_client_fd_ >= 0) ::close(tcp_client_fd_);
  tcp_client_fd_ = -1;
}

void P3dxPtyServer::poll_tcp(TimeNs now_ns) {
  if (tcp_listen_fd_ < 0) return;
  if (tcp_client_fd_ < 0) {
    const int c = ::accept4(tcp_listen_fd_, nullptr, nullptr, SOCK_NONBLOCK | SOCK_CLOEXEC);
    if (c >= 0) tcp_client_fd_ = c;  // one client at a time; others wait in the backlog
  }
  if (tcp_client_fd_ < 0) return;
  std::array<std::uint8_t, 512> buf{};
  for (;;) {
    const ssize_t n = ::read(tcp_client_fd_, buf.data(), buf.size());
    if (n > 0) {
      emu_.receive(std::span<const std::uint8_t>(buf.data(), static_cast<std::size_t>(n)), now_ns);
      continue;
    }
    if (n == 0 || (errno != EAGAIN && errno != EWOULDBLOCK && errno != EINTR)) close_tcp_client();
    break;
  }
}

bool P3dxPtyServer::open(std::string* error) {
  in_.clear();
  out_.clear();
  return pty_.open(error);
}

void P3dxPtyServer::drain_input(int wait_ms) {
  in_.clear();
  if (!pty_.is_open()) return;
  std::array<std::uint8_t, 512> buf{};
  int wait = wait_ms;
  for (;;) {
    const drivers::IoResult r = pty_.read_master(buf, wait);
    if (r.status != drivers::IoStatus::kOk || r.bytes == 0) break;
    in_.insert(in_.end(), buf.begin(), buf.begin() + static_cast<long>(r.bytes));
    wait = 0;
  }
}

std::size_t P3dxPtyServer::flush_output() {
  out_.clear();
  emu_.take_output(out_);
  if (out_.empty()) return 0;
  if (tcp_client_fd_ >= 0) {
    const ssize_t n = ::send(tcp_client_fd_, out_.data(), out_.size(), MSG_NOSIGNAL | MSG_DONTWAIT);
    if (n < 0 && errno != EAGAIN && errno != EWOULDBLOCK) close_tcp_client();
  }
  if (!pty_.is_open() || !line_speeds_match()) {
    dropped_ += out_.size();
    return 0;
  }
  const drivers::IoResult r = pty_.write_master(out_, 0);
  if (r.bytes < out_.size()) dropped_ += out_.size() - r.bytes;
  return r.bytes;
}

bool P3dxPtyServer::line_speeds_match() const {
  // A UART at another rate hears only garbage: model it as hearing nothing, both ways.
  const int emu_baud = emu_.host_baud();
  const int client_baud = pty_.slave_baud();
  return emu_baud == 0 || client_baud == 0 || emu_baud == client_baud;
}

std::size_t P3dxPtyServer::pump(TimeNs now_ns, int wait_ms) {
  drain_input(wait_ms);
  if (!line_speeds_match()) in_.clear();
  if (!in_.empty()) emu_.receive(in_, now_ns);
  poll_tcp(now_ns);
  emu_.step(now_ns);
  return flush_output();
}

std::size_t P3dxPtyServer::pump(const rt::Clock& clock, int wait_ms) {
  drain_input(wait_ms);
  const TimeNs now = clock.now_ns();
  if (!line_speeds_match()) in_.clear();
  if (!in_.empty()) emu_.receive(in_, now);
  poll_tcp(now);
  emu_.step(now);
  return flush_output();
}

void P3dxRealtimeRunner::start() {
  if (run_.exchange(true)) return;
  thread_ = std::thread([this] {
    while (run_.load(std::memory_order_acquire)) {
      if (!server_.is_open()) {
        std::this_thread::sleep_for(std::chrono::milliseconds(2));
        continue;
      }
      server_.pump(clock_, 2);
    }
  });
}

void P3dxRealtimeRunner::stop() {
  run_.store(false, std::memory_order_release);
  if (thread_.joinable()) thread_.join();
}

}  // namespace splam::hil::p3dx
