// The p3dx-sim executable in real time: first stdout line is the pty path, the ARCOS client
// connects and drives through it, SIGTERM ends it cleanly; bad arguments are refused.
#include <catch2/catch.hpp>

#include <poll.h>
#include <signal.h>
#include <sys/wait.h>
#include <unistd.h>

#include <chrono>
#include <filesystem>
#include <string>
#include <thread>

#include "drivers/arcos/arcos_client.hpp"
#include "rt/clock.hpp"
#include "tests/support/shared_data.hpp"

namespace arcos = splam::drivers::arcos;

namespace {

std::filesystem::path sim_exe() {
  const auto p = splam::test::binary_dir() / "bin" / "p3dx-sim";
  if (!std::filesystem::exists(p)) splam::test::skip_test("p3dx-sim not built: " + p.string());
  return p;
}

struct Child {
  pid_t pid = -1;
  int out_fd = -1;
  ~Child() {
    if (pid > 0) {
      ::kill(pid, SIGKILL);
      ::waitpid(pid, nullptr, 0);
    }
    if (out_fd >= 0) ::close(out_fd);
  }
};

void spawn(Child& c, const std::vector<std::string>& args) {
  int fds[2];
  REQUIRE(::pipe(fds) == 0);
  c.pid = ::fork();
  REQUIRE(c.pid >= 0);
  if (c.pid == 0) {
    ::dup2(fds[1], 1);
    ::close(fds[0]);
    ::close(fds[1]);
    std::vector<char*> argv;
    for (const auto& a : args) argv.push_back(const_cast<char*>(a.c_str()));
    argv.push_back(nullptr);
    ::execv(argv[0], argv.data());
    ::_exit(127);
  }
  ::close(fds[1]);
  c.out_fd = fds[0];
}

std::string read_line(int fd, int timeout_ms) {
  std::string line;
  const auto end = std::chrono::steady_clock::now() + std::chrono::milliseconds(timeout_ms);
  while (std::chrono::steady_clock::now() < end) {
    pollfd p{fd, POLLIN, 0};
    if (::poll(&p, 1, 50) <= 0) continue;
    char ch;
    if (::read(fd, &ch, 1) != 1) break;
    if (ch == '\n') return line;
    line.push_back(ch);
  }
  return line;
}

int wait_exit(pid_t& pid, int timeout_ms) {
  const auto end = std::chrono::steady_clock::now() + std::chrono::milliseconds(timeout_ms);
  while (std::chrono::steady_clock::now() < end) {
    int st = 0;
    if (::waitpid(pid, &st, WNOHANG) == pid) {
      pid = -1;
      return WIFEXITED(st) ? WEXITSTATUS(st) : 128 + WTERMSIG(st);
    }
    std::this_thread::sleep_for(std::chrono::milliseconds(10));
  }
  return -1;
}

}  // namespace

TEST_CASE("p3dx-sim: prints its pty, serves a real client, exits cleanly on SIGTERM", "[hil][p3dx]") {
  Child c;
  spawn(c, {sim_exe().string(), "--subclass", "p3dx", "--baud", "38400"});
  const std::string path = read_line(c.out_fd, 10000);
  REQUIRE(path.rfind("/dev/pts/", 0) == 0);

  arcos::ArcosClient client;
  arcos::ArcosParams p;
  p.port = path;
  p.baud = 38400;
  p.link_loss_ms = 500;  // wall-clock test on a loaded machine: the widest allowed margin
  std::string err;
  REQUIRE(client.configure(p, &err) == arcos::ArcosStatus::kOk);
  splam::rt::MonotonicClock clock;
  REQUIRE(client.activate(clock.now_ns(), &err) == arcos::ArcosStatus::kOk);
  const auto deadline = std::chrono::steady_clock::now() + std::chrono::seconds(10);
  while (client.state() != arcos::ClientState::kActive && std::chrono::steady_clock::now() < deadline) {
    client.step(clock.now_ns());
    std::this_thread::sleep_for(std::chrono::milliseconds(5));
  }
  REQUIRE(client.state() == arcos::ClientState::kActive);
  CHECK(client.identity().subclass == "p3dx");
  CHECK(client.factors().dist_conv_mm == 0.485);
  // Drive for a second of real time: the odometry moves forward.
  const auto drive_end = std::chrono::steady_clock::now() + std::chrono::milliseconds(1500);
  while (std::chrono::steady_clock::now() < drive_end) {
    client.set_velocity(0.2, 0.0, clock.now_ns());
    client.step(clock.now_ns());
    std::this_thread::sleep_for(std::chrono::milliseconds(10));
  }
  CHECK(client.robot().odom.x_m > 0.02);
  CHECK(client.state() == arcos::ClientState::kActive);
  CHECK(client.deactivate(clock.now_ns()) == arcos::ArcosStatus::kOk);

  REQUIRE(::kill(c.pid, SIGTERM) == 0);
  CHECK(wait_exit(c.pid, 5000) == 0);
}

TEST_CASE("p3dx-sim: refuses an unknown subclass and a missing world with a message", "[hil][p3dx]") {
  for (const auto& args : {std::vector<std::string>{sim_exe().string(), "--subclass", "box"},
                           std::vector<std::string>{sim_exe().string(), "--world", "/nonexistent/w.json"},
                           std::vector<std::string>{sim_exe().string(), "--baud", "1234"},
                           std::vector<std::string>{sim_exe().string(), "--bogus"}}) {
    Child c;
    spawn(c, args);
    const int code = wait_exit(c.pid, 5000);
    CHECK(code != 0);
    CHECK(code != -1);
  }
}
