#include <sys/socket.h>
#include <sys/stat.h>
#include <sys/un.h>
#include <unistd.h>

#include <atomic>
#include <catch2/catch.hpp>
#include <chrono>
#include <cmath>
#include <cstdlib>
#include <cstring>
#include <filesystem>
#include <fstream>
#include <limits>
#include <optional>
#include <string>
#include <thread>
#include <vector>

#include "firmware_host/daemon/ctl_socket.hpp"

using splam::host::daemon::ctl_kind_name;
using splam::host::daemon::ctl_reply_ok;
using splam::host::daemon::ctl_request;
using splam::host::daemon::CtlPeer;
using splam::host::daemon::CtlRequest;
using splam::host::daemon::CtlServer;
using splam::host::daemon::CtlServerLimits;
using splam::host::daemon::default_ctl_socket_path;
using splam::host::daemon::format_request_line;
using splam::host::daemon::parse_ctl_args;
using splam::host::daemon::parse_request_line;
using Kind = CtlRequest::Kind;
using Clock = std::chrono::steady_clock;

namespace {

// A fresh folder under /tmp: sun_path holds 107 bytes, more than a build tree's temp paths may leave.
struct TempDir {
  std::filesystem::path path;
  TempDir() {
    char tmpl[] = "/tmp/splamd-ctl-test-XXXXXX";
    const char* made = ::mkdtemp(tmpl);
    REQUIRE(made != nullptr);
    path = made;
  }
  ~TempDir() {
    std::error_code ec;
    std::filesystem::remove_all(path, ec);
  }
  std::string sock() const { return (path / "ctl.sock").string(); }
};

long long ms_since(Clock::time_point t0) {
  return std::chrono::duration_cast<std::chrono::milliseconds>(Clock::now() - t0).count();
}

sockaddr_un address_of(const std::string& path) {
  sockaddr_un addr{};
  addr.sun_family = AF_UNIX;
  std::memcpy(addr.sun_path, path.c_str(), path.size() + 1);
  return addr;
}

int raw_connect(const std::string& path) {
  const int fd = ::socket(AF_UNIX, SOCK_STREAM | SOCK_CLOEXEC, 0);
  REQUIRE(fd >= 0);
  const sockaddr_un addr = address_of(path);
  REQUIRE(::connect(fd, reinterpret_cast<const sockaddr*>(&addr), sizeof addr) == 0);
  return fd;
}

// Everything the server sends until it closes (EOF or reset), within timeout_ms; nullopt on timeout.
std::optional<std::string> read_until_closed(int fd, int timeout_ms) {
  timeval tv{timeout_ms / 1000, (timeout_ms % 1000) * 1000};
  ::setsockopt(fd, SOL_SOCKET, SO_RCVTIMEO, &tv, sizeof tv);
  std::string got;
  char buf[1024];
  while (true) {
    const ssize_t n = ::recv(fd, buf, sizeof buf, 0);
    if (n > 0) {
      got.append(buf, static_cast<std::size_t>(n));
    } else if (n == 0 || errno == ECONNRESET) {
      return got;
    } else if (errno != EINTR) {
      return std::nullopt;
    }
  }
}

// Polls server in this thread until done is set (the client thread finished), 5 s at most.
int serve_until(CtlServer& server, const std::atomic<bool>& done, const CtlServer::Handler& handler) {
  int handled = 0;
  const auto t0 = Clock::now();
  while (!done.load() && ms_since(t0) < 5000) handled += server.poll(10, handler);
  return handled;
}

struct ClientResult {
  bool ok = false;
  std::string reply;
  std::string error;
};

// ctl_request on a thread while the test thread serves; returns what the client saw.
ClientResult request_while_serving(CtlServer& server, const CtlRequest& req, const CtlServer::Handler& handler,
                                   int* handled = nullptr) {
  ClientResult r;
  std::atomic<bool> done{false};
  std::thread client([&] {
    r.ok = ctl_request(server.path(), req, &r.reply, &r.error);
    done.store(true);
  });
  const int n = serve_until(server, done, handler);
  client.join();
  if (handled) *handled = n;
  return r;
}

CtlRequest request_of(Kind kind) {
  CtlRequest r;
  r.kind = kind;
  return r;
}

CtlRequest goto_of(double x, double y, std::optional<double> th = std::nullopt) {
  CtlRequest r;
  r.kind = Kind::kGoto;
  r.x_m = x;
  r.y_m = y;
  if (th) {
    r.th_rad = *th;
    r.has_th = true;
  }
  return r;
}

// Sets or unsets an environment variable for a scope, then puts it back.
struct EnvGuard {
  std::string name;
  std::optional<std::string> old;
  EnvGuard(const char* n, const char* value) : name(n) {
    if (const char* v = std::getenv(n)) old = v;
    if (value) {
      ::setenv(n, value, 1);
    } else {
      ::unsetenv(n);
    }
  }
  ~EnvGuard() {
    if (old) {
      ::setenv(name.c_str(), old->c_str(), 1);
    } else {
      ::unsetenv(name.c_str());
    }
  }
};

}  // namespace

TEST_CASE("ctl: every command parses, goto with and without TH", "[host][daemon]") {
  const std::vector<std::pair<std::string, Kind>> plain = {
      {"status", Kind::kStatus}, {"pause", Kind::kPause}, {"resume", Kind::kResume},
      {"stop", Kind::kStop},     {"home", Kind::kHome}};
  for (const auto& [word, kind] : plain) {
    INFO(word);
    CtlRequest r = goto_of(9, 9, 9);  // every field must be reset
    std::string error;
    REQUIRE(parse_ctl_args({word}, r, &error));
    CHECK(r == request_of(kind));
    CHECK(std::string(ctl_kind_name(kind)) == word);
  }
  CtlRequest r;
  std::string error;
  REQUIRE(parse_ctl_args({"goto", "1.5,-2"}, r, &error));
  CHECK(r == goto_of(1.5, -2.0));
  CHECK_FALSE(r.has_th);
  REQUIRE(parse_ctl_args({"goto", "1.5,-2,0.3"}, r, &error));
  CHECK(r == goto_of(1.5, -2.0, 0.3));
  CHECK(r.has_th);
  REQUIRE(parse_ctl_args({"goto", "+3, 4e-1 ,-3.14159"}, r, &error));
  CHECK(r == goto_of(3.0, 0.4, -3.14159));
  CHECK(std::string(ctl_kind_name(Kind::kGoto)) == "goto");
}

TEST_CASE("ctl: bad arguments are refused with a message naming the problem", "[host][daemon]") {
  struct Bad {
    std::vector<std::string> args;
    std::vector<std::string> says;  // each must appear in the message
  };
  const std::vector<Bad> cases = {
      {{}, {"needs a command", "goto X,Y[,TH]"}},
      {{"dance"}, {"unknown ctl command 'dance'", "status"}},
      {{"STATUS"}, {"unknown ctl command 'STATUS'"}},
      {{""}, {"unknown ctl command ''"}},
      {{"status", "now"}, {"'status' takes no arguments", "'now'"}},
      {{"home", "1,2"}, {"'home' takes no arguments"}},
      {{"goto"}, {"goto needs X,Y[,TH] in metres and radians, got nothing"}},
      {{"goto", "1.5"}, {"goto needs X,Y[,TH] in metres and radians, got '1.5'"}},
      {{"goto", ""}, {"goto needs X,Y[,TH]", "got ''"}},
      {{"goto", "1,2,3,4"}, {"got '1,2,3,4'", "4 fields"}},
      {{"goto", "1.5,", "-2"}, {"goto takes one argument", "'1.5,' '-2'"}},
      {{"goto", "1.5", "-2"}, {"goto takes one argument", "got 2"}},
      {{"goto", "1.5,,0.3"}, {"Y is empty", "'1.5,,0.3'"}},
      {{"goto", ",2"}, {"X is empty"}},
      {{"goto", "abc,2"}, {"X 'abc' is not a number"}},
      {{"goto", "1,2m"}, {"Y '2m' is not a number"}},
      {{"goto", "1,2,x"}, {"TH 'x' is not a number"}},
      {{"goto", "1,0x10"}, {"Y '0x10' is not a number"}},
      {{"goto", "1,+"}, {"Y '+' is not a number"}},
      {{"goto", "nan,2"}, {"X must be finite", "'nan'"}},
      {{"goto", "1,inf"}, {"Y must be finite", "'inf'"}},
      {{"goto", "1,2,-infinity"}, {"TH must be finite"}},
      {{"goto", "1e999,2"}, {"X '1e999' is out of range"}},
  };
  for (const auto& bad : cases) {
    std::string shown;
    for (const auto& a : bad.args) shown += "[" + a + "]";
    INFO("args " << shown);
    CtlRequest r = goto_of(7, 8, 9);
    const CtlRequest before = r;
    std::string error;
    CHECK_FALSE(parse_ctl_args(bad.args, r, &error));
    INFO("message: " << error);
    for (const auto& s : bad.says) CHECK(error.find(s) != std::string::npos);
    CHECK(r == before);  // untouched on error
  }
  CtlRequest r;
  CHECK_FALSE(parse_ctl_args({"goto", "x,y"}, r, nullptr));  // no message wanted: no crash
}

TEST_CASE("ctl: a request line reads back as the request it was formatted from", "[host][daemon]") {
  std::vector<CtlRequest> all = {request_of(Kind::kStatus), request_of(Kind::kPause), request_of(Kind::kResume),
                                 request_of(Kind::kStop),   request_of(Kind::kHome),  goto_of(1.5, -2.0),
                                 goto_of(1.5, -2.0, 0.3),   goto_of(0.1, 1e-300, -3.141592653589793),
                                 goto_of(123456.789, -0.0, 0.0), goto_of(-1e6, 2.0 / 3.0)};
  for (const auto& req : all) {
    const std::string line = format_request_line(req);
    INFO(line);
    REQUIRE(!line.empty());
    CHECK(line.back() == '\n');
    CHECK(line.find('\n') == line.size() - 1);
    CtlRequest back = goto_of(5, 5, 5);
    std::string error;
    REQUIRE(parse_request_line(line, back, &error));
    CHECK(back == req);
    CHECK(std::signbit(back.y_m) == std::signbit(req.y_m));
  }
  CHECK(format_request_line(request_of(Kind::kStatus)) == "status\n");
  CHECK(format_request_line(goto_of(1.5, -2.0)) == "goto 1.5,-2\n");
  CHECK(format_request_line(goto_of(1.5, -2.0, 0.3)) == "goto 1.5,-2,0.3\n");

  CtlRequest r;
  std::string error;
  CHECK(parse_request_line("pause\r\n", r, &error));
  CHECK(r.kind == Kind::kPause);
  CHECK(parse_request_line("  goto\t1,2  ", r, &error));  // no newline: the client's EOF ended it
  CHECK(r == goto_of(1, 2));
  CHECK_FALSE(parse_request_line("\n", r, &error));
  CHECK(error.find("empty request") != std::string::npos);
  CHECK_FALSE(parse_request_line("stat\x01us\n", r, &error));
  CHECK(error.find("0x01") != std::string::npos);
  CHECK_FALSE(parse_request_line("status\nstop\n", r, &error));  // a second line is not a request
  CHECK_FALSE(parse_request_line("st\xc3\xa4tus", r, &error));
  CHECK(error.find("printable ASCII") != std::string::npos);
  CHECK_FALSE(parse_request_line("goto 1.5", r, &error));
  CHECK(error.find("got '1.5'") != std::string::npos);
  CHECK_FALSE(parse_request_line("goto nan,1", r, &error));
  CHECK(error.find("finite") != std::string::npos);

  CHECK(ctl_reply_ok("ok\n"));
  CHECK(ctl_reply_ok("ok"));
  CHECK(ctl_reply_ok("ok: going home\n"));
  CHECK_FALSE(ctl_reply_ok("okay\n"));
  CHECK_FALSE(ctl_reply_ok("error: no map yet\n"));
  CHECK_FALSE(ctl_reply_ok(""));
}

TEST_CASE("ctl: the socket path follows the runtime directory", "[host][daemon]") {
  EnvGuard rd("RUNTIME_DIRECTORY", nullptr);
  EnvGuard xdg("XDG_RUNTIME_DIR", nullptr);
  const std::string fallback =
      ::geteuid() == 0 ? "/run/splamd/ctl.sock" : "/tmp/splamd-" + std::to_string(::geteuid()) + "/ctl.sock";
  CHECK(default_ctl_socket_path() == fallback);
  CHECK(default_ctl_socket_path("/x/y.sock") == "/x/y.sock");
  {
    EnvGuard x("XDG_RUNTIME_DIR", "/run/user/1000/");
    CHECK(default_ctl_socket_path() == "/run/user/1000/splamd/ctl.sock");
    EnvGuard r("RUNTIME_DIRECTORY", "/run/splamd:/run/other");
    CHECK(default_ctl_socket_path() == "/run/splamd/ctl.sock");
    CHECK(default_ctl_socket_path("/x/y.sock") == "/x/y.sock");
  }
  {
    EnvGuard r("RUNTIME_DIRECTORY", "/run/custom");
    CHECK(default_ctl_socket_path() == "/run/custom/ctl.sock");
  }
  {
    EnvGuard empty("XDG_RUNTIME_DIR", "");
    CHECK(default_ctl_socket_path() == fallback);
  }
}

TEST_CASE("ctl: each command reaches the handler and the client gets its reply", "[host][daemon]") {
  TempDir dir;
  CtlServer server;
  std::string error;
  REQUIRE(server.open(dir.sock(), &error));
  CHECK(server.path() == dir.sock());
  CHECK(server.fd() >= 0);

  const std::vector<CtlRequest> all = {request_of(Kind::kStatus), request_of(Kind::kPause),
                                       request_of(Kind::kResume), request_of(Kind::kStop),
                                       request_of(Kind::kHome),   goto_of(1.5, -2.0),
                                       goto_of(-0.25, 3.75, -1.2)};
  for (const auto& req : all) {
    INFO(format_request_line(req));
    std::vector<CtlRequest> seen;
    std::vector<CtlPeer> peers;
    const auto handler = [&](const CtlRequest& r, const CtlPeer& p) -> std::string {
      seen.push_back(r);
      peers.push_back(p);
      if (r.kind == Kind::kStatus) return "ok\nstate: exploring\nnodes: 12\n";
      return std::string("ok: ") + ctl_kind_name(r.kind);  // no "\n": the server adds it
    };
    int handled = 0;
    const ClientResult c = request_while_serving(server, req, handler, &handled);
    INFO("client error: " << c.error);
    REQUIRE(c.ok);
    CHECK(handled == 1);
    REQUIRE(seen.size() == 1);
    CHECK(seen[0] == req);
    CHECK(peers[0].uid == ::geteuid());
    CHECK(peers[0].gid == ::getegid());
    CHECK(peers[0].pid == ::getpid());
    if (req.kind == Kind::kStatus) {
      CHECK(c.reply == "ok\nstate: exploring\nnodes: 12\n");
    } else {
      CHECK(c.reply == std::string("ok: ") + ctl_kind_name(req.kind) + "\n");
    }
    CHECK(ctl_reply_ok(c.reply));
  }
  CHECK(server.connection_count() == 0);

  SECTION("the one-argument handler, an empty reply and a throwing handler") {
    int calls = 0;
    const CtlServer::SimpleHandler simple = [&](const CtlRequest& r) -> std::string {
      ++calls;
      if (r.kind == Kind::kHome) throw std::runtime_error("no map yet");
      return "";
    };
    const CtlServer::Handler wrapped = [&](const CtlRequest& r, const CtlPeer&) { return simple(r); };
    ClientResult c = request_while_serving(server, request_of(Kind::kPause), wrapped);
    REQUIRE(c.ok);
    CHECK(c.reply == "ok\n");
    c = request_while_serving(server, request_of(Kind::kHome), wrapped);
    REQUIRE(c.ok);
    CHECK(c.reply == "error: no map yet\n");
    CHECK_FALSE(ctl_reply_ok(c.reply));
    CHECK(calls == 2);

    // The SimpleHandler overload itself, with a client already waiting when poll starts.
    std::string reply;
    std::string err;
    std::atomic<bool> done{false};
    std::thread client([&] {
      (void)ctl_request(server.path(), request_of(Kind::kResume), &reply, &err);
      done.store(true);
    });
    const auto t0 = Clock::now();
    int handled = 0;
    while (!done.load() && ms_since(t0) < 5000) handled += server.poll(10, simple);
    client.join();
    CHECK(handled == 1);
    CHECK(reply == "ok\n");
    CHECK(calls == 3);
  }
}

TEST_CASE("ctl: invalid request lines get error replies and never reach the handler", "[host][daemon]") {
  TempDir dir;
  CtlServer server;
  std::string error;
  REQUIRE(server.open(dir.sock(), &error));
  int calls = 0;
  const CtlServer::Handler handler = [&](const CtlRequest&, const CtlPeer&) {
    ++calls;
    return std::string("ok");
  };
  const std::vector<std::pair<std::string, std::string>> cases = {
      {"dance\n", "error: unknown ctl command 'dance'"},
      {"goto 1.5\n", "error: goto needs X,Y[,TH] in metres and radians, got '1.5'"},
      {"goto inf,0\n", "error: goto: X must be finite"},
      {"status please\n", "error: 'status' takes no arguments"},
      {"\n", "error: empty request"},
      {"stop\x07\n", "error: the request holds byte 0x07"},
  };
  for (const auto& [line, want] : cases) {
    INFO(line);
    const int fd = raw_connect(dir.sock());
    REQUIRE(::send(fd, line.data(), line.size(), MSG_NOSIGNAL) == static_cast<ssize_t>(line.size()));
    CHECK(server.poll(1000, handler) == 0);
    const auto got = read_until_closed(fd, 2000);
    ::close(fd);
    REQUIRE(got.has_value());
    CHECK(got->rfind(want, 0) == 0);
    CHECK(got->back() == '\n');
    CHECK(got->find('\n') == got->size() - 1);
  }
  CHECK(calls == 0);

  // A line without "\n" ended by the client's shutdown is still a request.
  const int fd = raw_connect(dir.sock());
  REQUIRE(::send(fd, "stop", 4, MSG_NOSIGNAL) == 4);
  ::shutdown(fd, SHUT_WR);
  CHECK(server.poll(1000, handler) == 1);
  const auto got = read_until_closed(fd, 2000);
  ::close(fd);
  REQUIRE(got.has_value());
  CHECK(*got == "ok\n");
  CHECK(calls == 1);
}

TEST_CASE("ctl: the socket file has mode 0660, its folder is made 0750, close() removes it", "[host][daemon]") {
  TempDir dir;
  const std::string path = (dir.path / "run" / "splamd" / "ctl.sock").string();
  CtlServer server;
  std::string error;
  const mode_t old_umask = ::umask(077);  // the group bits must not hang on the umask
  const bool opened = server.open(path, &error);
  ::umask(old_umask);
  INFO(error);
  REQUIRE(opened);
  struct stat st {};
  REQUIRE(::stat(path.c_str(), &st) == 0);
  CHECK(S_ISSOCK(st.st_mode));
  CHECK((st.st_mode & 07777) == 0660);
  REQUIRE(::stat((dir.path / "run" / "splamd").c_str(), &st) == 0);
  CHECK(S_ISDIR(st.st_mode));
  CHECK((st.st_mode & 07777) == 0750);
  server.close();
  CHECK_FALSE(std::filesystem::exists(path));
  CHECK_FALSE(server.is_open());
  CHECK(server.poll(0, [](const CtlRequest&) { return std::string("ok"); }) == 0);

  // Reopened and destroyed: the destructor unlinks too.
  {
    CtlServer again;
    REQUIRE(again.open(path, &error));
    CHECK(std::filesystem::exists(path));
  }
  CHECK_FALSE(std::filesystem::exists(path));
}

TEST_CASE("ctl: a stale socket or empty leftover file is replaced, a live server is not", "[host][daemon]") {
  TempDir dir;
  const std::string path = dir.sock();
  std::string error;
  const auto serve_one = [&](CtlServer& server) {
    const ClientResult c = request_while_serving(server, request_of(Kind::kStatus),
                                                 [](const CtlRequest&, const CtlPeer&) { return std::string("ok"); });
    INFO(c.error);
    CHECK(c.ok);
    CHECK(c.reply == "ok\n");
  };

  SECTION("a socket bound by a process that died without unlinking it") {
    const int fd = ::socket(AF_UNIX, SOCK_STREAM, 0);
    REQUIRE(fd >= 0);
    const sockaddr_un addr = address_of(path);
    REQUIRE(::bind(fd, reinterpret_cast<const sockaddr*>(&addr), sizeof addr) == 0);
    REQUIRE(::listen(fd, 1) == 0);
    ::close(fd);
    struct stat st {};
    REQUIRE(::lstat(path.c_str(), &st) == 0);
    REQUIRE(S_ISSOCK(st.st_mode));
    // The client sees it as stale too, and says where.
    std::string reply;
    CHECK_FALSE(ctl_request(path, request_of(Kind::kStatus), &reply, &error, 500));
    CHECK(error.find(path) != std::string::npos);
    CHECK(error.find("is splamd running?") != std::string::npos);

    CtlServer server;
    INFO(error);
    REQUIRE(server.open(path, &error));
    serve_one(server);
  }
  SECTION("an empty plain file") {
    std::ofstream(path).flush();
    REQUIRE(std::filesystem::is_regular_file(path));
    CtlServer server;
    INFO(error);
    REQUIRE(server.open(path, &error));
    serve_one(server);
  }
  SECTION("a file with content is left alone") {
    std::ofstream(path) << "not a socket\n";
    CtlServer server;
    CHECK_FALSE(server.open(path, &error));
    CHECK(error.find(path) != std::string::npos);
    CHECK(error.find("not a socket") != std::string::npos);
    CHECK(std::filesystem::file_size(path) == 13);
  }
  SECTION("a live server keeps its socket") {
    CtlServer first;
    REQUIRE(first.open(path, &error));
    CtlServer second;
    CHECK_FALSE(second.open(path, &error));
    CHECK(error.find("another process is listening") != std::string::npos);
    CHECK(error.find(path) != std::string::npos);
    CHECK_FALSE(second.is_open());
    // The probe left no trace in the first: it still serves, and its file is still there.
    first.poll(50, [](const CtlRequest&) { return std::string("ok"); });
    CHECK(first.connection_count() == 0);
    serve_one(first);
    // The loser's destructor must not take the winner's file.
    { CtlServer third; CHECK_FALSE(third.open(path, &error)); }
    CHECK(std::filesystem::exists(path));
    serve_one(first);
  }
  SECTION("a server whose file was replaced leaves its successor's file alone at close") {
    CtlServer first;
    REQUIRE(first.open(path, &error));
    REQUIRE(std::filesystem::remove(path));
    CtlServer second;
    REQUIRE(second.open(path, &error));
    first.close();
    CHECK(std::filesystem::exists(path));
    serve_one(second);
  }
  SECTION("a folder someone else owns is refused") {
    if (::geteuid() != 0) {
      WARN("not root: cannot hand the folder to another uid");
      return;
    }
    const auto other = dir.path / "theirs";
    std::filesystem::create_directory(other);
    REQUIRE(::chown(other.c_str(), 12345, 12345) == 0);
    CtlServer server;
    CHECK_FALSE(server.open((other / "ctl.sock").string(), &error));
    CHECK(error.find("belongs to uid 12345") != std::string::npos);
    CHECK(error.find(other.string()) != std::string::npos);
  }
  SECTION("a path too long for sun_path") {
    CtlServer server;
    const std::string longer = (dir.path / std::string(120, 'a')).string();
    CHECK_FALSE(server.open(longer, &error));
    CHECK(error.find("at most 107") != std::string::npos);
  }
}

TEST_CASE("ctl: a silent client is dropped at its deadline and others are served after", "[host][daemon]") {
  TempDir dir;
  CtlServerLimits limits;
  limits.request_deadline_ms = 100;
  CtlServer server(limits);
  std::string error;
  REQUIRE(server.open(dir.sock(), &error));
  int calls = 0;
  const CtlServer::Handler handler = [&](const CtlRequest&, const CtlPeer&) {
    ++calls;
    return std::string("ok");
  };

  const auto t0 = Clock::now();
  const int silent = raw_connect(dir.sock());
  CHECK(server.poll(0, handler) == 0);  // accepted, nothing to read yet
  REQUIRE(server.connection_count() == 1);
  // Each poll returns within its own timeout (slack for a loaded or sanitized run).
  long long longest_poll_ms = 0;
  while (server.connection_count() > 0 && ms_since(t0) < 3000) {
    const auto p0 = Clock::now();
    server.poll(40, handler);
    longest_poll_ms = std::max(longest_poll_ms, ms_since(p0));
  }
  const long long dropped_after_ms = ms_since(t0);
  CHECK(longest_poll_ms < 40 + 200);
  CHECK(server.connection_count() == 0);
  CHECK(dropped_after_ms >= 100);        // the deadline, not something else, dropped it
  CHECK(dropped_after_ms < 100 + 1000);
  const auto got = read_until_closed(silent, 2000);
  ::close(silent);
  REQUIRE(got.has_value());
  CHECK(*got == "error: no complete request within 100 ms\n");
  CHECK(calls == 0);

  // One long poll with a silent client: it comes back at the deadline, not at its timeout.
  const int silent2 = raw_connect(dir.sock());
  const auto p0 = Clock::now();
  server.poll(0, handler);  // accept it
  CHECK(server.connection_count() == 1);
  server.poll(5000, handler);
  CHECK(ms_since(p0) < 100 + 1000);
  CHECK(server.connection_count() == 0);
  ::close(silent2);

  const ClientResult c = request_while_serving(server, goto_of(1, 2), handler);
  INFO(c.error);
  CHECK(c.ok);
  CHECK(c.reply == "ok\n");
  CHECK(calls == 1);
}

TEST_CASE("ctl: a 100 kB line without a newline is refused and others are served after", "[host][daemon]") {
  TempDir dir;
  CtlServerLimits limits;
  limits.request_deadline_ms = 200;
  CtlServer server(limits);
  std::string error;
  REQUIRE(server.open(dir.sock(), &error));
  int calls = 0;
  const CtlServer::Handler handler = [&](const CtlRequest&, const CtlPeer&) {
    ++calls;
    return std::string("ok");
  };

  std::optional<std::string> got;
  std::atomic<bool> done{false};
  std::thread flood([&] {
    const int fd = raw_connect(dir.sock());
    const std::string junk(100 * 1024, 'x');
    // The server may close before taking all of it; that is the point.
    (void)::send(fd, junk.data(), junk.size(), MSG_NOSIGNAL);
    got = read_until_closed(fd, 3000);
    ::close(fd);
    done.store(true);
  });
  const auto t0 = Clock::now();
  long long longest_poll_ms = 0;
  while (!done.load() && ms_since(t0) < 5000) {
    const auto p0 = Clock::now();
    server.poll(20, handler);
    longest_poll_ms = std::max(longest_poll_ms, ms_since(p0));
  }
  flood.join();
  CHECK(longest_poll_ms < 20 + 200);
  CHECK(ms_since(t0) < 200 + 1000);  // refused at once, or at worst at the deadline
  REQUIRE(got.has_value());
  if (!got->empty()) CHECK(got->rfind("error: request longer than 256 bytes", 0) == 0);
  CHECK(server.connection_count() == 0);
  CHECK(calls == 0);

  const ClientResult c = request_while_serving(server, request_of(Kind::kStop), handler);
  INFO(c.error);
  CHECK(c.ok);
  CHECK(c.reply == "ok\n");
  CHECK(calls == 1);
}

TEST_CASE("ctl: clients past max_connections are told busy", "[host][daemon]") {
  TempDir dir;
  CtlServerLimits limits;
  limits.max_connections = 1;
  limits.request_deadline_ms = 2000;
  CtlServer server(limits);
  std::string error;
  REQUIRE(server.open(dir.sock(), &error));
  const CtlServer::Handler handler = [](const CtlRequest&, const CtlPeer&) { return std::string("ok"); };
  const int silent = raw_connect(dir.sock());
  server.poll(0, handler);
  REQUIRE(server.connection_count() == 1);
  const int second = raw_connect(dir.sock());
  server.poll(200, handler);
  const auto got = read_until_closed(second, 2000);
  ::close(second);
  REQUIRE(got.has_value());
  CHECK(*got == "error: busy, try again\n");
  CHECK(server.connection_count() == 1);
  ::close(silent);  // EOF with nothing sent: closed quietly
  server.poll(200, handler);
  CHECK(server.connection_count() == 0);
}

TEST_CASE("ctl: a client with no server names the path", "[host][daemon]") {
  TempDir dir;
  std::string reply = "stale";
  std::string error;
  SECTION("no such file") {
    const std::string path = dir.sock();
    CHECK_FALSE(ctl_request(path, request_of(Kind::kStatus), &reply, &error, 500));
    CHECK(reply.empty());
    CHECK(error.find(path) != std::string::npos);
    CHECK(error.find("is splamd running?") != std::string::npos);
  }
  SECTION("no such folder") {
    const std::string path = (dir.path / "gone" / "ctl.sock").string();
    CHECK_FALSE(ctl_request(path, request_of(Kind::kStatus), &reply, &error, 500));
    CHECK(error.find(path) != std::string::npos);
    CHECK(error.find("is splamd running?") != std::string::npos);
  }
  SECTION("a server that never answers: the client gives up at its timeout") {
    CtlServer server;
    REQUIRE(server.open(dir.sock(), &error));  // listening, never polled
    const auto t0 = Clock::now();
    CHECK_FALSE(ctl_request(dir.sock(), request_of(Kind::kStatus), &reply, &error, 150));
    const long long took = ms_since(t0);
    CHECK(took >= 140);
    CHECK(took < 150 + 1000);
    CHECK(error.find(dir.sock()) != std::string::npos);
    CHECK(error.find("no reply") != std::string::npos);
  }
  SECTION("a path too long for sun_path") {
    const std::string path = "/tmp/" + std::string(110, 'b');
    CHECK_FALSE(ctl_request(path, request_of(Kind::kStatus), &reply, &error, 500));
    CHECK(error.find(path) != std::string::npos);
  }
}
