// urg-sim: the emulated Hokuyo URG-04LX on a pseudo-terminal. Prints the device path alone on the
// first line of standard output (flushed) and serves SCIP 2.0 until killed.
//   urg-sim [--world FILE] [--pose X,Y,THETA] [--no-noise] [--seed N] [--timer-start MS]
// Default world: config/worlds/corridors.json at its start pose; THETA in radians.
// Exit codes (firmware_host/common/exit_codes.hpp): 0 after SIGTERM/SIGINT or --help, 64 usage,
// 65 the world file missing or malformed, 70 the pty cannot be set up (as splamd --sim's simulated
// robot) or an internal error.
#include <csignal>
#include <cstdio>
#include <cstdlib>
#include <exception>
#include <optional>
#include <string>

#include "firmware_host/common/exit_codes.hpp"
#include "firmware_host/common/paths.hpp"
#include "hil_mocks/urg04lx/urg_pty_server.hpp"
#include "hil_mocks/world/world.hpp"
#include "rt/clock.hpp"

namespace {
using splam::host::kExitData;
using splam::host::kExitInternal;
using splam::host::kExitOk;
using splam::host::kExitUsage;

volatile std::sig_atomic_t g_stop = 0;
void on_signal(int) { g_stop = 1; }

int usage(const char* why) {
  std::fprintf(stderr, "urg-sim: %s\nusage: urg-sim [--world FILE] [--pose X,Y,THETA] [--no-noise] [--seed N] "
                       "[--timer-start MS]\n", why);
  return kExitUsage;
}

int run(int argc, char** argv) {
  using namespace splam;
  std::string world_path = host::config_path("worlds/corridors.json").string();
  bool have_pose = false;
  core::Pose2 pose;
  hil::UrgEmulatorConfig cfg;
  for (int i = 1; i < argc; ++i) {
    const std::string a = argv[i];
    auto value = [&](const char* name) -> const char* {
      if (i + 1 >= argc) return nullptr;
      (void)name;
      return argv[++i];
    };
    if (a == "--world") {
      const char* v = value("--world");
      if (!v) return usage("--world needs a file");
      world_path = v;
    } else if (a == "--pose") {
      const char* v = value("--pose");
      if (!v || std::sscanf(v, "%lf,%lf,%lf", &pose.x_m, &pose.y_m, &pose.th_rad) != 3)
        return usage("--pose needs X,Y,THETA (metres, metres, radians)");
      have_pose = true;
    } else if (a == "--no-noise") {
      cfg.noise_enabled = false;
    } else if (a == "--seed") {
      const char* v = value("--seed");
      if (!v) return usage("--seed needs a number");
      cfg.seed = std::strtoull(v, nullptr, 10);
    } else if (a == "--timer-start") {
      const char* v = value("--timer-start");
      if (!v) return usage("--timer-start needs milliseconds");
      cfg.timer_start_ms = static_cast<std::uint32_t>(std::strtoul(v, nullptr, 10));
    } else if (a == "--help" || a == "-h") {
      usage("help");
      return kExitOk;
    } else {
      return usage(("unknown argument " + a).c_str());
    }
  }
  std::optional<hil::World> loaded;
  try {
    loaded.emplace(hil::World::load_file(world_path));
  } catch (const std::exception& e) {  // missing or malformed
    std::fprintf(stderr, "urg-sim: %s\n", e.what());
    return kExitData;
  }
  const hil::World& world = *loaded;
  if (!have_pose) pose = world.start();
  rt::MonotonicClock clock;
  hil::UrgEmulator emu(cfg, &world, [pose](rt::TimeNs) { return pose; }, clock.now_ns());
  hil::UrgPtyServer server(emu);
  std::string err;
  if (!server.open(&err)) {
    std::fprintf(stderr, "urg-sim: %s\n", err.c_str());
    return kExitInternal;
  }
  std::signal(SIGINT, on_signal);
  std::signal(SIGTERM, on_signal);
  std::printf("%s\n", server.slave_path().c_str());
  std::fflush(stdout);
  std::fprintf(stderr, "urg-sim: URG-04LX (SCIP 1.1 at boot) on %s, world %s, pose %.3f,%.3f,%.3f\n",
               server.slave_path().c_str(), world_path.c_str(), pose.x_m, pose.y_m, pose.th_rad);
  while (!g_stop) server.pump(clock, 5);
  return kExitOk;
}

}  // namespace

int main(int argc, char** argv) { return splam::host::guarded_main("urg-sim", run, argc, argv); }
