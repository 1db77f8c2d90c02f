// robot-sim as a process: two pty paths on stdout, the laser seeing the world from the robot.
#include <catch2/catch.hpp>

#include <signal.h>
#include <sys/wait.h>
#include <unistd.h>

#include <cmath>
#include <cstdio>
#include <filesystem>
#include <memory>
#include <string>

#include "drivers/scip/urg_client.hpp"
#include "drivers/usb/usb_discovery.hpp"
#include "hil_mocks/world/world.hpp"
#include "tests/support/shared_data.hpp"

using namespace splam;

namespace {

struct Child {
  pid_t pid = -1;
  FILE* out = nullptr;
  ~Child() {
    if (pid > 0) {
      ::kill(pid, SIGTERM);
      int st = 0;
      ::waitpid(pid, &st, 0);
    }
    if (out) std::fclose(out);
  }
};

bool spawn(const std::string& exe, const std::vector<std::string>& args, Child* c) {
  int fds[2];
  if (::pipe(fds) != 0) return false;
  c->pid = ::fork();
  if (c->pid == 0) {
    ::dup2(fds[1], 1);
    ::close(fds[0]);
    ::close(fds[1]);
    std::vector<char*> argv{const_cast<char*>(exe.c_str())};
    for (const auto& a : args) argv.push_back(const_cast<char*>(a.c_str()));
    argv.push_back(nullptr);
    ::execv(exe.c_str(), argv.data());
    ::_exit(127);
  }
  ::close(fds[1]);
  c->out = ::fdopen(fds[0], "r");
  return c->pid > 0 && c->out;
}

std::string read_line(FILE* f) {
  char buf[512];
  if (!std::fgets(buf, sizeof buf, f)) return {};
  std::string s(buf);
  while (!s.empty() && s.back() == '\n') s.pop_back();
  return s;
}

}  // namespace

TEST_CASE("robot-sim prints ARCOS then SCIP paths and its laser sees the world from the robot", "[hil]") {
  const auto exe = splam::test::binary_dir() / "bin" / "robot-sim";
  if (!std::filesystem::exists(exe)) splam::test::skip_test("robot-sim not built");
  const auto world_path = splam::test::source_dir() / "config" / "worlds" / "corridors.json";
  Child c;
  REQUIRE(spawn(exe.string(), {"--world", world_path.string(), "--no-noise"}, &c));
  const std::string arcos = read_line(c.out), scip_path = read_line(c.out);
  REQUIRE(arcos.rfind("/dev/pts/", 0) == 0);
  REQUIRE(scip_path.rfind("/dev/pts/", 0) == 0);
  CHECK(arcos != scip_path);

  drivers::usb::UrgIdentity id;
  std::string err;
  REQUIRE(drivers::usb::identify_urg(scip_path, &id, &err));
  CHECK(id.serial == "H0614967");

  rt::MonotonicClock clock;
  drivers::scip::UrgClient client(clock);
  drivers::scip::UrgConfig cfg;
  cfg.device_path = scip_path;
  REQUIRE(client.configure(cfg) == drivers::scip::ConfigError::kOk);
  REQUIRE(client.activate());
  auto scan = std::make_unique<core::LaserScan>();
  bool got = false;
  for (int i = 0; i < 100 && !got; ++i) got = client.read(scan.get(), 50) == drivers::scip::ReadResult::kScan;
  REQUIRE(got);
  // The robot has not moved: every valid beam matches a ray cast from the world's start pose.
  const hil::World world = hil::World::load_file(world_path);
  const core::Pose2 start = world.start();
  int checked = 0;
  for (std::size_t b = 0; b < scan->beam_count; b += 10) {
    if (!scan->valid(b)) continue;
    const auto hit = world.ray_cast(start.translation(), start.th_rad + scan->geometry.angle(b), 6.0);
    REQUIRE(hit.has_value());
    CHECK(scan->range_m[b] == Approx(hit->range_m).margin(0.0015));
    ++checked;
  }
  CHECK(checked > 10);
  client.deactivate();
}
