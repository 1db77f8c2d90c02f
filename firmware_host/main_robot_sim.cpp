// robot-sim: the emulated P3DX (ARCOS) and URG-04LX (SCIP 2.0) in one process, sharing the world,
// the true pose and the clock: the laser sees the world from where the robot really is at the time
// each step is measured. Prints the ARCOS device path alone on the first line of standard output,
// the SCIP device path on the second (flushed), then runs in real time until SIGTERM or SIGINT.
//
//   robot-sim [--world FILE] [--subclass p3dx|p3dx-sh] [--baud N] [--link-arcos PATH]
//             [--link-scip PATH] [--laser-x M] [--no-noise] [--seed N] [--timer-start MS]
// Exit codes (firmware_host/common/exit_codes.hpp): 0 after SIGTERM/SIGINT or --help, 64 usage,
// 65 the world file missing or malformed, 70 a pty or link cannot be set up (as splamd --sim's
// simulated robot) or an internal error.
#include <csignal>
#include <cstdio>
#include <cstdlib>
#include <exception>
#include <optional>
#include <string>

#include "firmware_host/common/exit_codes.hpp"
#include "firmware_host/common/paths.hpp"
#include "hil_mocks/common/sim_process.hpp"
#include "hil_mocks/p3dx/p3dx_emulator.hpp"
#include "hil_mocks/p3dx/p3dx_pty_server.hpp"
#include "hil_mocks/urg04lx/pose_history.hpp"
#include "hil_mocks/urg04lx/urg_pty_server.hpp"
#include "hil_mocks/world/world.hpp"
#include "rt/clock.hpp"

namespace {

using splam::host::kExitData;
using splam::host::kExitInternal;
using splam::host::kExitOk;
using splam::host::kExitUsage;

int usage(const char* why) {
  std::fprintf(stderr,
               "robot-sim: %s\nusage: robot-sim [--world FILE] [--subclass p3dx|p3dx-sh] [--baud N] "
               "[--link-arcos PATH] [--link-scip PATH] [--laser-x M] [--no-noise] [--seed N] [--timer-start MS]\n",
               why);
  return kExitUsage;
}

int run(int argc, char** argv) {
  using namespace splam;
  std::string world_path, subclass = "p3dx-sh", link_arcos, link_scip;
  int baud = 9600;
  hil::UrgEmulatorConfig urg_cfg;
  for (int i = 1; i < argc; ++i) {
    const std::string a = argv[i];
    auto value = [&]() -> const char* { return i + 1 < argc ? argv[++i] : nullptr; };
    const char* v = nullptr;
    if (a == "--world") {
      if (!(v = value())) return usage("--world needs a file");
      world_path = v;
    } else if (a == "--subclass") {
      if (!(v = value())) return usage("--subclass needs p3dx or p3dx-sh");
      subclass = v;
    } else if (a == "--baud") {
      if (!(v = value())) return usage("--baud needs a rate");
      baud = std::atoi(v);
    } else if (a == "--link-arcos") {
      if (!(v = value())) return usage("--link-arcos needs a path");
      link_arcos = v;
    } else if (a == "--link-scip") {
      if (!(v = value())) return usage("--link-scip needs a path");
      link_scip = v;
    } else if (a == "--laser-x") {
      if (!(v = value())) return usage("--laser-x needs metres");
      urg_cfg.T_base_laser.x_m = std::atof(v);
    } else if (a == "--no-noise") {
      urg_cfg.noise_enabled = false;
    } else if (a == "--seed") {
      if (!(v = value())) return usage("--seed needs a number");
      urg_cfg.seed = std::strtoull(v, nullptr, 10);
    } else if (a == "--timer-start") {
      if (!(v = value())) return usage("--timer-start needs milliseconds");
      urg_cfg.timer_start_ms = static_cast<std::uint32_t>(std::strtoul(v, nullptr, 10));
    } else if (a == "-h" || a == "--help") {
      usage("an emulated P3DX and URG-04LX on two ptys");
      return kExitOk;
    } else {
      return usage(("unknown argument '" + a + "'").c_str());
    }
  }
  hil::p3dx::P3dxParams params;
  if (!hil::p3dx::P3dxParams::for_subclass(subclass, params))
    return usage(("unknown subclass '" + subclass + "' (p3dx or p3dx-sh)").c_str());
  params.host_baud = baud;
  if (world_path.empty()) world_path = host::config_path("worlds/corridors.json").string();
  std::optional<hil::World> world = hil::load_world_or_report("robot-sim", world_path);
  if (!world) return kExitData;
  const volatile std::sig_atomic_t& g_stop = hil::install_stop_signals();

  rt::MonotonicClock clock;
  hil::p3dx::P3dxEmulator robot(*world, params);
  hil::p3dx::P3dxPtyServer robot_server(robot);
  // The laser asks the history where the robot was; the laser's own loop records the true pose
  // before every pump, i.e. every few ms, so interpolation between samples is exact enough.
  hil::PoseHistory history;
  history.add(clock.now_ns(), robot.true_pose());
  hil::UrgEmulator laser(urg_cfg, &*world, [&history](rt::TimeNs t) { return history.at(t); }, clock.now_ns());
  hil::UrgPtyServer laser_server(laser);
  std::string err;
  if (!robot_server.open(&err) || (!link_arcos.empty() && !robot_server.link_to(link_arcos, &err)) ||
      (!link_scip.empty() && !laser_server.set_link(link_scip, &err)) || !laser_server.open(&err)) {
    std::fprintf(stderr, "robot-sim: %s\n", err.c_str());
    return kExitInternal;
  }
  std::printf("%s\n%s\n", robot_server.slave_path().c_str(), laser_server.slave_path().c_str());
  std::fflush(stdout);
  std::fprintf(stderr, "robot-sim: ARCOS on %s, SCIP on %s, world '%s'\n", robot_server.slave_path().c_str(),
               laser_server.slave_path().c_str(), world->name().c_str());

  hil::p3dx::P3dxRealtimeRunner robot_runner(robot_server, clock);
  robot_runner.start();
  while (!g_stop) {
    history.add(clock.now_ns(), robot.true_pose());
    laser_server.pump(clock, 2);
  }
  robot_runner.stop();
  robot_server.close();
  if (!link_arcos.empty()) std::remove(link_arcos.c_str());
  if (!link_scip.empty()) std::remove(link_scip.c_str());
  return kExitOk;
}

}  // namespace

int main(int argc, char** argv) { return splam::host::guarded_main("robot-sim", run, argc, argv); }
