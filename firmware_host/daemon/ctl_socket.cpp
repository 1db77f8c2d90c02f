#include "firmware_host/daemon/ctl_socket.hpp"

#include <fcntl.h>
#include <sys/socket.h>
#include <sys/stat.h>
#include <sys/time.h>
#include <sys/un.h>
#include <unistd.h>

#include <algorithm>
#include <cerrno>
#include <charconv>
#include <cmath>
#include <cstddef>
#include <cstdio>
#include <cstdlib>
#include <cstring>
#include <exception>
#include <system_error>
#include <utility>

namespace splam::host::daemon {
namespace {

using Clock = std::chrono::steady_clock;

constexpr const char* kCommandList = "status, pause, resume, stop, home or goto X,Y[,TH]";
constexpr const char* kGotoUsage = "goto needs X,Y[,TH] in metres and radians";
constexpr int kListenBacklog = 16;
constexpr std::size_t kReadChunkBytes = 512;
// A status reply is a few hundred bytes; past this the other end is not splamd.
constexpr std::size_t kMaxReplyBytes = 1 << 20;

void set_error(std::string* error, std::string message) {
  if (error) *error = std::move(message);
}

std::string errno_text(int err) { return std::generic_category().message(err); }

std::string quoted(std::string_view s) { return "'" + std::string(s) + "'"; }

// Milliseconds from now to t, rounded up so a wait ending there does not wake just before it.
int ms_until(Clock::time_point t) {
  const auto left = t - Clock::now();
  if (left <= Clock::duration::zero()) return 0;
  const auto ms = std::chrono::ceil<std::chrono::milliseconds>(left).count();
  return ms > 1'000'000 ? 1'000'000 : static_cast<int>(ms);
}

bool kind_from_name(std::string_view name, CtlRequest::Kind& out) {
  using K = CtlRequest::Kind;
  for (K k : {K::kStatus, K::kPause, K::kResume, K::kStop, K::kHome, K::kGoto}) {
    if (name == ctl_kind_name(k)) {
      out = k;
      return true;
    }
  }
  return false;
}

std::string_view trim_blanks(std::string_view s) {
  while (!s.empty() && (s.front() == ' ' || s.front() == '\t')) s.remove_prefix(1);
  while (!s.empty() && (s.back() == ' ' || s.back() == '\t')) s.remove_suffix(1);
  return s;
}

// One goto coordinate; what ("X", "Y", "TH") names it in the message.
bool parse_coordinate(std::string_view field, const char* what, std::string_view whole, double& out,
                      std::string* error) {
  field = trim_blanks(field);
  if (field.empty()) {
    set_error(error, std::string(kGotoUsage) + ", got " + quoted(whole) + " (" + what + " is empty)");
    return false;
  }
  // from_chars takes no leading '+', which people type.
  std::string_view digits = field;
  if (digits.front() == '+') digits.remove_prefix(1);
  double v = 0.0;
  const auto [end, ec] = std::from_chars(digits.data(), digits.data() + digits.size(), v);
  if (ec == std::errc::result_out_of_range) {
    set_error(error, std::string("goto: ") + what + " " + quoted(field) + " is out of range");
    return false;
  }
  if (digits.empty() || ec != std::errc() || end != digits.data() + digits.size()) {
    set_error(error, std::string("goto: ") + what + " " + quoted(field) + " is not a number (" + kGotoUsage + ")");
    return false;
  }
  if (!std::isfinite(v)) {
    set_error(error, std::string("goto: ") + what + " must be finite, got " + quoted(field));
    return false;
  }
  out = v;
  return true;
}

bool parse_goto(std::string_view arg, CtlRequest& out, std::string* error) {
  std::vector<std::string_view> fields;
  for (std::size_t start = 0;;) {
    const std::size_t comma = arg.find(',', start);
    if (comma == std::string_view::npos) {
      fields.push_back(arg.substr(start));
      break;
    }
    fields.push_back(arg.substr(start, comma - start));
    start = comma + 1;
  }
  if (fields.size() < 2) {
    set_error(error, std::string(kGotoUsage) + ", got " + quoted(arg));
    return false;
  }
  if (fields.size() > 3) {
    set_error(error, std::string(kGotoUsage) + ", got " + quoted(arg) + " (" + std::to_string(fields.size()) +
                         " fields)");
    return false;
  }
  CtlRequest r;
  r.kind = CtlRequest::Kind::kGoto;
  if (!parse_coordinate(fields[0], "X", arg, r.x_m, error)) return false;
  if (!parse_coordinate(fields[1], "Y", arg, r.y_m, error)) return false;
  if (fields.size() == 3) {
    if (!parse_coordinate(fields[2], "TH", arg, r.th_rad, error)) return false;
    r.has_th = true;
  }
  out = r;
  return true;
}

void append_number(std::string& s, double v) {
  char buf[32];  // the shortest round-trip form of a double is at most 24 characters
  const auto [end, ec] = std::to_chars(buf, buf + sizeof buf, v);
  if (ec == std::errc()) s.append(buf, end);
}

bool make_address(const std::string& path, sockaddr_un& addr, socklen_t& len, std::string* error) {
  addr = sockaddr_un{};
  addr.sun_family = AF_UNIX;
  if (path.empty()) {
    set_error(error, "the control socket path is empty");
    return false;
  }
  if (path.find('\0') != std::string::npos) {
    set_error(error, "the control socket path holds a NUL byte");
    return false;
  }
  if (path.size() >= sizeof addr.sun_path) {
    set_error(error, "control socket path " + quoted(path) + " is " + std::to_string(path.size()) +
                         " bytes; a Unix socket path takes at most " + std::to_string(sizeof addr.sun_path - 1));
    return false;
  }
  std::memcpy(addr.sun_path, path.data(), path.size());
  len = static_cast<socklen_t>(offsetof(sockaddr_un, sun_path) + path.size() + 1);
  return true;
}

const sockaddr* as_sockaddr(const sockaddr_un& addr) { return reinterpret_cast<const sockaddr*>(&addr); }

// Creates the socket's folder (and any missing above it) with mode 0750, and refuses a folder that
// someone else owns: whoever owns it could swap our socket for theirs (/tmp/splamd-<uid> made in
// advance by another user).
bool ensure_parent_dir(const std::string& path, std::string* error) {
  const std::size_t slash = path.rfind('/');
  if (slash == std::string::npos || slash == 0) return true;  // the working folder, or /
  const std::string dir = path.substr(0, slash);
  struct stat st {};
  if (::stat(dir.c_str(), &st) != 0) {
    if (errno != ENOENT) {
      set_error(error, "cannot look at the control socket's folder " + quoted(dir) + ": " + errno_text(errno));
      return false;
    }
    for (std::size_t at = dir.find('/', 1);; at = dir.find('/', at + 1)) {
      const std::string prefix = at == std::string::npos ? dir : dir.substr(0, at);
      if (::mkdir(prefix.c_str(), 0750) == 0) {
        ::chmod(prefix.c_str(), 0750);  // the umask may have taken the group's bits
      } else if (errno != EEXIST) {
        set_error(error, "cannot create the control socket's folder " + quoted(prefix) + ": " + errno_text(errno));
        return false;
      }
      if (at == std::string::npos) break;
    }
    if (::stat(dir.c_str(), &st) != 0) {
      set_error(error, "cannot look at the control socket's folder " + quoted(dir) + ": " + errno_text(errno));
      return false;
    }
  }
  if (!S_ISDIR(st.st_mode)) {
    set_error(error, "the control socket's folder " + quoted(dir) + " is not a folder");
    return false;
  }
  if (st.st_uid != ::geteuid() && st.st_uid != 0) {
    set_error(error, "the control socket's folder " + quoted(dir) + " belongs to uid " + std::to_string(st.st_uid) +
                         ", neither to us (uid " + std::to_string(::geteuid()) + ") nor to root");
    return false;
  }
  return true;
}

// Removes what a previous run left at path: a socket nobody listens on, a symbolic link or an
// empty file. A live server there, or a file with content (a mistyped path), is refused.
bool remove_stale(const std::string& path, const sockaddr_un& addr, socklen_t len, std::string* error) {
  struct stat st {};
  if (::lstat(path.c_str(), &st) != 0) {
    if (errno == ENOENT) return true;
    set_error(error, "cannot look at control socket " + quoted(path) + ": " + errno_text(errno));
    return false;
  }
  if (S_ISSOCK(st.st_mode)) {
    const int probe = ::socket(AF_UNIX, SOCK_STREAM | SOCK_NONBLOCK | SOCK_CLOEXEC, 0);
    if (probe < 0) {
      set_error(error, "cannot create a socket: " + errno_text(errno));
      return false;
    }
    const int rc = ::connect(probe, as_sockaddr(addr), len);
    const int err = errno;
    ::close(probe);
    // EAGAIN: a listener whose backlog is full, alive all the same.
    if (rc == 0 || err == EAGAIN) {
      set_error(error, "another process is listening on control socket " + quoted(path) +
                           " (is splamd already running?)");
      return false;
    }
    if (err != ECONNREFUSED) {
      set_error(error, "cannot tell whether control socket " + quoted(path) + " is in use: " + errno_text(err));
      return false;
    }
  } else if (S_ISREG(st.st_mode)) {
    if (st.st_size != 0) {
      set_error(error, "control socket path " + quoted(path) + " is a file with content, not a socket; not removing it");
      return false;
    }
  } else if (!S_ISLNK(st.st_mode)) {
    set_error(error, "control socket path " + quoted(path) + " is neither a socket nor a file; not removing it");
    return false;
  }
  if (::unlink(path.c_str()) != 0 && errno != ENOENT) {
    set_error(error, "cannot remove the stale control socket " + quoted(path) + ": " + errno_text(errno));
    return false;
  }
  return true;
}

std::string with_newline(std::string reply) {
  if (reply.empty()) return "ok\n";
  if (reply.back() != '\n') reply.push_back('\n');
  return reply;
}

}  // namespace

const char* ctl_kind_name(CtlRequest::Kind kind) {
  switch (kind) {
    case CtlRequest::Kind::kStatus: return "status";
    case CtlRequest::Kind::kPause: return "pause";
    case CtlRequest::Kind::kResume: return "resume";
    case CtlRequest::Kind::kStop: return "stop";
    case CtlRequest::Kind::kHome: return "home";
    case CtlRequest::Kind::kGoto: return "goto";
  }
  return "?";
}

bool parse_ctl_args(const std::vector<std::string>& args, CtlRequest& out, std::string* error) {
  if (args.empty()) {
    set_error(error, std::string("ctl needs a command: ") + kCommandList);
    return false;
  }
  CtlRequest::Kind kind{};
  if (!kind_from_name(args[0], kind)) {
    set_error(error, "unknown ctl command " + quoted(args[0]) + " (one of " + kCommandList + ")");
    return false;
  }
  if (kind != CtlRequest::Kind::kGoto) {
    if (args.size() > 1) {
      set_error(error, quoted(args[0]) + " takes no arguments, got " + quoted(args[1]));
      return false;
    }
    out = CtlRequest{};
    out.kind = kind;
    return true;
  }
  if (args.size() == 1) {
    set_error(error, std::string(kGotoUsage) + ", got nothing");
    return false;
  }
  if (args.size() > 2) {
    std::string got;
    for (std::size_t i = 1; i < args.size(); ++i) got += (i > 1 ? " " : "") + quoted(args[i]);
    set_error(error, "goto takes one argument, X,Y[,TH] without spaces; got " + std::to_string(args.size() - 1) +
                         ": " + got);
    return false;
  }
  return parse_goto(args[1], out, error);
}

std::string format_request_line(const CtlRequest& req) {
  std::string line = ctl_kind_name(req.kind);
  if (req.kind == CtlRequest::Kind::kGoto) {
    line.push_back(' ');
    append_number(line, req.x_m);
    line.push_back(',');
    append_number(line, req.y_m);
    if (req.has_th) {
      line.push_back(',');
      append_number(line, req.th_rad);
    }
  }
  line.push_back('\n');
  return line;
}

bool parse_request_line(std::string_view line, CtlRequest& out, std::string* error) {
  if (!line.empty() && line.back() == '\n') line.remove_suffix(1);
  if (!line.empty() && line.back() == '\r') line.remove_suffix(1);
  // Only printable ASCII: the words come back quoted in error replies, whose first line must stay one line.
  for (std::size_t i = 0; i < line.size(); ++i) {
    const auto c = static_cast<unsigned char>(line[i]);
    if ((c < 0x20 && c != '\t') || c >= 0x7f) {
      char buf[128];
      std::snprintf(buf, sizeof buf, "the request holds byte 0x%02x at offset %zu; only printable ASCII is read", c, i);
      set_error(error, buf);
      return false;
    }
  }
  std::vector<std::string> words;
  for (std::size_t i = 0; i < line.size();) {
    if (line[i] == ' ' || line[i] == '\t') {
      ++i;
      continue;
    }
    std::size_t j = i;
    while (j < line.size() && line[j] != ' ' && line[j] != '\t') ++j;
    words.emplace_back(line.substr(i, j - i));
    i = j;
  }
  if (words.empty()) {
    set_error(error, std::string("empty request; send one of ") + kCommandList);
    return false;
  }
  return parse_ctl_args(words, out, error);
}

bool ctl_reply_ok(std::string_view reply) {
  if (reply.substr(0, 2) != "ok") return false;
  return reply.size() == 2 || reply[2] == '\n' || reply[2] == '\r' || reply[2] == ' ' || reply[2] == ':';
}

std::string default_ctl_socket_path(const std::string& override_path) {
  if (!override_path.empty()) return override_path;
  auto without_trailing_slash = [](std::string_view s) {
    while (s.size() > 1 && s.back() == '/') s.remove_suffix(1);
    return std::string(s);
  };
  if (const char* rd = std::getenv("RUNTIME_DIRECTORY"); rd && *rd) {
    // systemd joins several RuntimeDirectory= entries with ':'; the first is ours.
    const std::string_view dirs(rd);
    const std::string_view first = dirs.substr(0, dirs.find(':'));
    if (!first.empty()) return without_trailing_slash(first) + "/ctl.sock";
  }
  if (const char* xdg = std::getenv("XDG_RUNTIME_DIR"); xdg && *xdg) {
    return without_trailing_slash(xdg) + "/splamd/ctl.sock";
  }
  if (::geteuid() == 0) return "/run/splamd/ctl.sock";
  return "/tmp/splamd-" + std::to_string(::geteuid()) + "/ctl.sock";
}

// ---- server ----

CtlServer::CtlServer(CtlServerLimits limits) : limits_(limits) {
  limits_.request_deadline_ms = std::max(limits_.request_deadline_ms, 1);
  limits_.max_request_bytes = std::max<std::size_t>(limits_.max_request_bytes, 8);
  limits_.max_connections = std::max(limits_.max_connections, 1);
}

CtlServer::~CtlServer() { close(); }

bool CtlServer::open(const std::string& path, std::string* error) {
  close();
  sockaddr_un addr{};
  socklen_t len = 0;
  if (!make_address(path, addr, len, error)) return false;
  if (!ensure_parent_dir(path, error)) return false;
  if (!remove_stale(path, addr, len, error)) return false;
  const int fd = ::socket(AF_UNIX, SOCK_STREAM | SOCK_NONBLOCK | SOCK_CLOEXEC, 0);
  if (fd < 0) {
    set_error(error, "cannot create a socket: " + errno_text(errno));
    return false;
  }
  if (::bind(fd, as_sockaddr(addr), len) != 0) {
    const int err = errno;
    ::close(fd);
    set_error(error, "cannot bind control socket " + quoted(path) + ": " + errno_text(err) +
                         (err == EADDRINUSE ? " (another process created it meanwhile)" : ""));
    return false;
  }
  // Before listen() nobody can connect, so the mode is right before the first client can try.
  struct stat st {};
  if (::chmod(path.c_str(), 0660) != 0 || ::lstat(path.c_str(), &st) != 0 || ::listen(fd, kListenBacklog) != 0) {
    const int err = errno;
    ::unlink(path.c_str());
    ::close(fd);
    set_error(error, "cannot set up control socket " + quoted(path) + ": " + errno_text(err));
    return false;
  }
  listen_fd_ = fd;
  path_ = path;
  sock_dev_ = st.st_dev;
  sock_ino_ = st.st_ino;
  return true;
}

void CtlServer::close() {
  for (auto& c : conns_) ::close(c.fd);
  conns_.clear();
  if (listen_fd_ < 0) return;
  struct stat st {};
  // A successor that replaced the file keeps it.
  if (::lstat(path_.c_str(), &st) == 0 && S_ISSOCK(st.st_mode) && st.st_dev == sock_dev_ && st.st_ino == sock_ino_) {
    ::unlink(path_.c_str());
  }
  ::close(listen_fd_);
  listen_fd_ = -1;
  path_.clear();
}

int CtlServer::poll(int timeout_ms, const SimpleHandler& handler) {
  return poll(timeout_ms, [&handler](const CtlRequest& req, const CtlPeer&) { return handler(req); });
}

int CtlServer::poll(int timeout_ms, const Handler& handler) {
  if (listen_fd_ < 0) return 0;
  int wait_ms = timeout_ms < 0 ? -1 : timeout_ms;
  pollfds_.clear();
  pollfds_.push_back(pollfd{listen_fd_, POLLIN, 0});
  for (const auto& c : conns_) {
    pollfds_.push_back(pollfd{c.fd, static_cast<short>(c.writing ? POLLOUT : POLLIN), 0});
    const int to_deadline = ms_until(c.deadline);
    wait_ms = wait_ms < 0 ? to_deadline : std::min(wait_ms, to_deadline);
  }
  if (::poll(pollfds_.data(), pollfds_.size(), wait_ms) < 0) {
    for (auto& p : pollfds_) p.revents = 0;  // EINTR: only the deadlines below
  }

  int handled = 0;
  // pollfds_[i + 1] is conns_[i]: accept_pending appends after this loop.
  const std::size_t polled = conns_.size();
  for (std::size_t i = 0; i < polled; ++i) {
    Connection& c = conns_[i];
    if (pollfds_[i + 1].revents == 0) continue;
    if (c.writing) {
      write_reply(c);
    } else if (read_request(c, handler)) {
      ++handled;
    }
  }
  if (pollfds_[0].revents & POLLIN) handled += accept_pending(handler);

  const auto now = Clock::now();
  for (auto& c : conns_) {
    if (c.done || c.deadline > now) continue;
    if (!c.writing) {
      start_reply(c, "error: no complete request within " + std::to_string(limits_.request_deadline_ms) + " ms\n");
      write_reply(c);  // whatever the socket takes now; the client is dropped either way
    }
    c.done = true;
  }
  std::erase_if(conns_, [](const Connection& c) {
    if (c.done) ::close(c.fd);
    return c.done;
  });
  return handled;
}

int CtlServer::accept_pending(const Handler& handler) {
  int handled = 0;
  while (true) {
    const int fd = ::accept4(listen_fd_, nullptr, nullptr, SOCK_NONBLOCK | SOCK_CLOEXEC);
    if (fd < 0) {
      if (errno == EINTR || errno == ECONNABORTED) continue;
      break;  // EAGAIN: none left; EMFILE and the like: the next poll tries again
    }
    if (static_cast<int>(conns_.size()) >= limits_.max_connections) {
      static constexpr char kBusy[] = "error: busy, try again\n";
      (void)::send(fd, kBusy, sizeof kBusy - 1, MSG_NOSIGNAL | MSG_DONTWAIT);
      ::close(fd);
      continue;
    }
    Connection c;
    c.fd = fd;
    c.deadline = Clock::now() + std::chrono::milliseconds(limits_.request_deadline_ms);
    ucred cred{};
    socklen_t len = sizeof cred;
    if (::getsockopt(fd, SOL_SOCKET, SO_PEERCRED, &cred, &len) == 0 && len == sizeof cred) {
      c.peer.pid = cred.pid;
      c.peer.uid = cred.uid;
      c.peer.gid = cred.gid;
    }
    conns_.push_back(std::move(c));
    // A client usually sends its line right after connecting: serve it without another wait.
    if (read_request(conns_.back(), handler)) ++handled;
  }
  return handled;
}

bool CtlServer::read_request(Connection& c, const Handler& handler) {
  char buf[kReadChunkBytes];
  while (!c.done && !c.writing) {
    const std::size_t room = limits_.max_request_bytes - c.in.size();
    const ssize_t n = ::recv(c.fd, buf, std::min(room, sizeof buf), 0);
    if (n > 0) {
      const std::size_t old = c.in.size();
      c.in.append(buf, static_cast<std::size_t>(n));
      const std::size_t nl = c.in.find('\n', old);
      if (nl != std::string::npos) return answer(c, std::string_view(c.in).substr(0, nl), handler);
      if (c.in.size() >= limits_.max_request_bytes) {
        start_reply(c, "error: request longer than " + std::to_string(limits_.max_request_bytes) + " bytes\n");
        write_reply(c);
      }
    } else if (n == 0) {
      // The client shut its side: what it sent is the line (`printf status | socat ...`).
      if (c.in.empty()) {
        c.done = true;  // connected and left, e.g. open()'s liveness probe
        return false;
      }
      return answer(c, c.in, handler);
    } else if (errno == EINTR) {
      continue;
    } else {
      if (errno != EAGAIN && errno != EWOULDBLOCK) c.done = true;
      return false;
    }
  }
  return false;
}

bool CtlServer::answer(Connection& c, std::string_view line, const Handler& handler) {
  CtlRequest req;
  std::string why;
  if (!parse_request_line(line, req, &why)) {
    start_reply(c, "error: " + why + "\n");
    write_reply(c);
    return false;
  }
  std::string reply;
  try {
    reply = handler(req, c.peer);
  } catch (const std::exception& e) {
    reply = std::string("error: ") + e.what();
  } catch (...) {
    reply = "error: the request failed";
  }
  start_reply(c, std::move(reply));
  write_reply(c);
  return true;
}

void CtlServer::start_reply(Connection& c, std::string reply) {
  c.out = with_newline(std::move(reply));
  c.out_done = 0;
  c.writing = true;
}

void CtlServer::write_reply(Connection& c) {
  while (c.out_done < c.out.size()) {
    const ssize_t n = ::send(c.fd, c.out.data() + c.out_done, c.out.size() - c.out_done, MSG_NOSIGNAL);
    if (n > 0) {
      c.out_done += static_cast<std::size_t>(n);
    } else if (n < 0 && errno == EINTR) {
      continue;
    } else if (n < 0 && (errno == EAGAIN || errno == EWOULDBLOCK)) {
      return;  // the rest on POLLOUT, until the deadline
    } else {
      break;  // the client went away
    }
  }
  c.done = true;
}

// ---- client ----

bool ctl_request(const std::string& socket_path, const CtlRequest& req, std::string* reply, std::string* error,
                 int timeout_ms) {
  if (reply) reply->clear();
  sockaddr_un addr{};
  socklen_t len = 0;
  if (!make_address(socket_path, addr, len, error)) return false;
  timeout_ms = std::max(timeout_ms, 1);
  const auto deadline = Clock::now() + std::chrono::milliseconds(timeout_ms);
  const std::string where = quoted(socket_path);
  const std::string within = " within " + std::to_string(timeout_ms) + " ms";

  const int fd = ::socket(AF_UNIX, SOCK_STREAM | SOCK_CLOEXEC, 0);
  if (fd < 0) {
    set_error(error, "cannot create a socket: " + errno_text(errno));
    return false;
  }
  // A blocking connect to a full backlog waits up to SO_SNDTIMEO.
  timeval tv{};
  tv.tv_sec = timeout_ms / 1000;
  tv.tv_usec = static_cast<suseconds_t>((timeout_ms % 1000) * 1000);
  ::setsockopt(fd, SOL_SOCKET, SO_SNDTIMEO, &tv, sizeof tv);
  if (::connect(fd, as_sockaddr(addr), len) != 0) {
    const int err = errno;
    ::close(fd);
    switch (err) {
      case ENOENT:
      case ENOTDIR:
        set_error(error, "no control socket at " + where + ": is splamd running?");
        break;
      case EACCES:
      case EPERM:
        set_error(error, "permission denied on control socket " + where +
                             ": only splamd's user and group may connect (mode 0660)");
        break;
      case ECONNREFUSED:
        set_error(error, "nothing listens on control socket " + where + " (a stale file): is splamd running?");
        break;
      case EAGAIN:
      case EINPROGRESS:
      case ETIMEDOUT:
        set_error(error, "splamd did not take the connection on " + where + within);
        break;
      default:
        set_error(error, "cannot connect to control socket " + where + ": " + errno_text(err));
    }
    return false;
  }
  ::fcntl(fd, F_SETFL, ::fcntl(fd, F_GETFL) | O_NONBLOCK);

  auto fail = [&](std::string message) {
    ::close(fd);
    set_error(error, std::move(message));
    return false;
  };
  const std::string line = format_request_line(req);
  std::size_t sent = 0;
  while (sent < line.size()) {
    const ssize_t n = ::send(fd, line.data() + sent, line.size() - sent, MSG_NOSIGNAL);
    if (n > 0) {
      sent += static_cast<std::size_t>(n);
      continue;
    }
    if (n < 0 && errno == EINTR) continue;
    if (n < 0 && (errno == EAGAIN || errno == EWOULDBLOCK)) {
      pollfd p{fd, POLLOUT, 0};
      const int left = ms_until(deadline);
      if (left == 0 || ::poll(&p, 1, left) == 0) return fail("splamd did not take the request on " + where + within);
      continue;
    }
    break;  // the server closed early: it may still have said why
  }
  ::shutdown(fd, SHUT_WR);

  std::string got;
  char buf[4096];
  while (true) {
    const ssize_t n = ::recv(fd, buf, sizeof buf, 0);
    if (n > 0) {
      got.append(buf, static_cast<std::size_t>(n));
      if (got.size() > kMaxReplyBytes) return fail("the reply on " + where + " is longer than 1 MiB");
      continue;
    }
    if (n == 0) break;
    if (errno == EINTR) continue;
    if (errno == EAGAIN || errno == EWOULDBLOCK) {
      pollfd p{fd, POLLIN, 0};
      const int left = ms_until(deadline);
      if (left == 0 || ::poll(&p, 1, left) == 0) return fail("no reply from splamd on " + where + within);
      continue;
    }
    // A server that closes with our bytes unread resets the connection after its reply.
    if (errno == ECONNRESET && !got.empty()) break;
    return fail("reading the reply on " + where + ": " + errno_text(errno));
  }
  ::close(fd);
  if (got.empty()) {
    set_error(error, "splamd closed the connection on " + where + " without a reply");
    return false;
  }
  if (reply) *reply = std::move(got);
  return true;
}

}  // namespace splam::host::daemon
