#pragma once
// The daemon's control socket: `splamd ctl status|pause|resume|stop|home|goto X,Y[,TH]`.
//
// A Unix stream socket in the runtime directory (default_ctl_socket_path), mode 0660 so that only
// the daemon's user and group can connect. One request per connection:
//
//   request  one line of printable ASCII, the ctl arguments joined by single spaces, ending in "\n"
//            ("\r\n" and a missing "\n" before the client's EOF are accepted too):
//              status | pause | resume | stop | home | goto X,Y | goto X,Y,TH
//            X, Y in metres and TH in radians in the current map's frame, as decimal numbers
//            (format_request_line writes the shortest text that reads back to the same double).
//            At most CtlServerLimits::max_request_bytes bytes, newline included.
//   reply    one or more lines, each ending in "\n", then the server closes the connection. The
//            first line starts with "ok" or "error:" ("error: <why>" for a request the server could
//            not read or parse); `status` replies add `key: value` lines the daemon composes.
//
// The line is the command line itself, so `echo status | socat - UNIX-CONNECT:PATH` works by hand.
#include <poll.h>
#include <sys/types.h>

#include <chrono>
#include <cstddef>
#include <cstdint>
#include <functional>
#include <string>
#include <string_view>
#include <vector>

namespace splam::host::daemon {

struct CtlRequest {
  enum class Kind : std::uint8_t { kStatus, kPause, kResume, kStop, kHome, kGoto };
  Kind kind = Kind::kStatus;
  // kGoto only: the goal in the current map's frame.
  double x_m = 0.0;
  double y_m = 0.0;
  double th_rad = 0.0;
  bool has_th = false;  // false: any heading at the goal

  bool operator==(const CtlRequest&) const = default;
};

/// "status", "pause", "resume", "stop", "home", "goto".
const char* ctl_kind_name(CtlRequest::Kind kind);

/// The arguments after "ctl" ({"goto", "1.5,-2,0.3"}) into out. False with a message naming the
/// problem in *error (if given) and out untouched; non-finite coordinates are refused.
bool parse_ctl_args(const std::vector<std::string>& args, CtlRequest& out, std::string* error);

/// The request's wire line, "\n" included ("goto 1.5,-2,0.3\n").
std::string format_request_line(const CtlRequest& req);
/// One wire line, with or without its "\n" / "\r\n". False with a message, as parse_ctl_args.
bool parse_request_line(std::string_view line, CtlRequest& out, std::string* error);

/// True when a reply's first line says "ok".
bool ctl_reply_ok(std::string_view reply);

/// Where the socket lives: override_path if non-empty; else $RUNTIME_DIRECTORY/ctl.sock (systemd's
/// RuntimeDirectory=; the first entry when it lists several); else $XDG_RUNTIME_DIR/splamd/ctl.sock;
/// else /run/splamd/ctl.sock for root; else /tmp/splamd-<uid>/ctl.sock.
std::string default_ctl_socket_path(const std::string& override_path = "");

/// Who is on the other end of a connection (SO_PEERCRED at accept); -1 where the kernel said nothing.
struct CtlPeer {
  pid_t pid = -1;
  uid_t uid = static_cast<uid_t>(-1);
  gid_t gid = static_cast<gid_t>(-1);
};

struct CtlServerLimits {
  // From accept to the reply's last byte: a client that is slow or silent is answered
  // "error: ..." and dropped at this point, so it costs the io thread nothing beyond it.
  int request_deadline_ms = 250;
  std::size_t max_request_bytes = 256;  // a goto line is under 80
  // Connections being read or answered at once; more are told "error: busy" and closed.
  int max_connections = 8;
};

/// The server end, run on the daemon's io thread. Nothing in it blocks: poll() waits at most its
/// timeout. Not thread-safe: one thread owns it.
class CtlServer {
 public:
  using Handler = std::function<std::string(const CtlRequest&, const CtlPeer&)>;
  using SimpleHandler = std::function<std::string(const CtlRequest&)>;

  explicit CtlServer(CtlServerLimits limits = {});
  ~CtlServer();
  CtlServer(const CtlServer&) = delete;
  CtlServer& operator=(const CtlServer&) = delete;

  /// Creates the parent folder (0750) if missing and refuses one owned by another user (not root);
  /// replaces a stale socket, a symbolic link or an empty file at path, but fails when a live
  /// server answers there or the file has content; binds, sets mode 0660, listens. False with a
  /// message naming path. Closes what was open before.
  bool open(const std::string& path, std::string* error);

  /// Waits up to timeout_ms (negative: until something happens) for connections and request
  /// bytes, then accepts, reads, answers what is ready and drops connections past their deadline.
  /// handler gets each complete valid request and returns the reply ("\n" added where missing;
  /// empty means "ok\n"; an exception becomes "error: <what>\n"). Invalid requests are answered
  /// "error: <why>\n" without calling it. Returns the number of requests given to handler.
  int poll(int timeout_ms, const Handler& handler);
  int poll(int timeout_ms, const SimpleHandler& handler);

  /// Closes every connection and the socket, and unlinks the socket file if it is still ours.
  void close();

  bool is_open() const { return listen_fd_ >= 0; }
  const std::string& path() const { return path_; }
  int fd() const { return listen_fd_; }  // readable when a client connects
  std::size_t connection_count() const { return conns_.size(); }

 private:
  using Clock = std::chrono::steady_clock;
  struct Connection {
    int fd = -1;
    CtlPeer peer;
    Clock::time_point deadline;
    std::string in;       // request bytes so far
    std::string out;      // reply not yet written
    std::size_t out_done = 0;
    bool writing = false;
    bool done = false;  // to be closed at the end of this poll
  };

  // Accepts every waiting client and serves what it already sent. Returns the requests handled.
  int accept_pending(const Handler& handler);
  // Reads what is there; answers a complete request. Returns true if handler ran.
  bool read_request(Connection& c, const Handler& handler);
  bool answer(Connection& c, std::string_view line, const Handler& handler);
  void start_reply(Connection& c, std::string reply);
  // Writes what the socket takes; marks c done when the reply is out or the client went away.
  void write_reply(Connection& c);

  CtlServerLimits limits_;
  std::string path_;
  int listen_fd_ = -1;
  dev_t sock_dev_ = 0;  // the socket file bound, so close() leaves a successor's file alone
  ino_t sock_ino_ = 0;
  std::vector<Connection> conns_;
  std::vector<pollfd> pollfds_;  // kept between polls: no allocation per call
};

/// The client end (`splamd ctl`): connects to socket_path, sends req, reads the reply until the
/// server closes, within timeout_ms in all. True with the reply (which may itself say "error:");
/// false with a message naming socket_path when there is no answer (no such file: "is splamd
/// running?"; permission denied; refused; timed out).
bool ctl_request(const std::string& socket_path, const CtlRequest& req, std::string* reply,
                 std::string* error, int timeout_ms = 2000);

}  // namespace splam::host::daemon
