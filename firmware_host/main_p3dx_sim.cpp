// p3dx-sim: an emulated Pioneer P3DX (ARCOS server) on a pseudo-terminal, for any ARCOS client
// (splamd, ARIA's demos, ...). Prints the device path alone on the first line of standard output
// (flushed), then runs in real time until SIGTERM or SIGINT.
//
//   p3dx-sim [--world FILE] [--subclass p3dx|p3dx-sh] [--link PATH] [--baud N] [--tcp PORT]
//
// --baud is the rate the controller listens at after power-up (default 9600, 0: any); a client
// at another rate hears nothing until it finds this one (HOSTBAUD then changes it until CLOSE).
//
// --link makes PATH a symlink to the pty (a stable name, like a udev rule would give).
// --tcp PORT also serves ARCOS on TCP (127.0.0.1, as MobileSim on 8101): one client at a time,
// the same controller as the pty.
//
// Exit codes (firmware_host/common/exit_codes.hpp): 0 after SIGTERM/SIGINT or --help, 64 usage,
// 65 the world file missing or malformed, 70 the pty, link or TCP port cannot be set up (as
// splamd --sim's simulated robot) or an internal error.
#include <csignal>
#include <cstdio>
#include <cstdlib>
#include <cstring>
#include <chrono>
#include <exception>
#include <optional>
#include <string>
#include <thread>

#include "firmware_host/common/exit_codes.hpp"
#include "firmware_host/common/paths.hpp"
#include "hil_mocks/common/sim_process.hpp"
#include "hil_mocks/p3dx/p3dx_emulator.hpp"
#include "hil_mocks/p3dx/p3dx_pty_server.hpp"
#include "hil_mocks/world/world.hpp"
#include "rt/clock.hpp"

namespace {

using splam::host::kExitData;
using splam::host::kExitInternal;
using splam::host::kExitOk;
using splam::host::kExitUsage;

int usage(const char* why) {
  std::fprintf(stderr, "p3dx-sim: %s\nusage: p3dx-sim [--world FILE] [--subclass p3dx|p3dx-sh] [--link PATH] [--baud N] [--tcp PORT]\n", why);
  return kExitUsage;
}

int run(int argc, char** argv) {
  using namespace splam;
  std::string world_path, subclass = "p3dx-sh", link;
  int tcp_port = -1;
  int baud = 9600;
  for (int i = 1; i < argc; ++i) {
    const std::string a = argv[i];
    auto value = [&]() -> const char* { return i + 1 < argc ? argv[++i] : nullptr; };
    if (a == "--world") {
      const char* v = value();
      if (!v) return usage("--world needs a file");
      world_path = v;
    } else if (a == "--subclass") {
      const char* v = value();
      if (!v) return usage("--subclass needs p3dx or p3dx-sh");
      subclass = v;
    } else if (a == "--link") {
      const char* v = value();
      if (!v) return usage("--link needs a path");
      link = v;
    } else if (a == "--baud") {
      const char* v = value();
      char* end = nullptr;
      const long b = v ? std::strtol(v, &end, 10) : -1;
      if (!v || *end != '\0' || (b != 0 && b != 9600 && b != 19200 && b != 38400 && b != 57600 && b != 115200)) {
        return usage("--baud needs 0, 9600, 19200, 38400, 57600 or 115200");
      }
      baud = static_cast<int>(b);
    } else if (a == "--tcp") {
      const char* v = value();
      char* end = nullptr;
      const long port = v ? std::strtol(v, &end, 10) : -1;
      if (!v || *end != '\0' || port < 0 || port > 65535) return usage("--tcp needs a port 0..65535");
      tcp_port = static_cast<int>(port);
    } else if (a == "-h" || a == "--help") {
      usage("an emulated P3DX on a pty");
      return kExitOk;
    } else {
      return usage(("unknown argument '" + a + "'").c_str());
    }
  }
  hil::p3dx::P3dxParams params;
  if (!hil::p3dx::P3dxParams::for_subclass(subclass, params)) {
    return usage(("unknown subclass '" + subclass + "' (p3dx or p3dx-sh)").c_str());
  }
  params.host_baud = baud;
  if (world_path.empty()) world_path = host::config_path("worlds/corridors.json").string();

  std::optional<hil::World> world = hil::load_world_or_report("p3dx-sim", world_path);
  if (!world) return kExitData;

  const volatile std::sig_atomic_t& g_stop = hil::install_stop_signals();

  hil::p3dx::P3dxEmulator emu(*world, params);
  hil::p3dx::P3dxPtyServer server(emu);
  std::string err;
  if (!server.open(&err)) {
    std::fprintf(stderr, "p3dx-sim: %s\n", err.c_str());
    return kExitInternal;
  }
  if (!link.empty() && !server.link_to(link, &err)) {
    std::fprintf(stderr, "p3dx-sim: %s\n", err.c_str());
    return kExitInternal;
  }
  if (tcp_port >= 0 && !server.listen_tcp(tcp_port, &err)) {
    std::fprintf(stderr, "p3dx-sim: %s\n", err.c_str());
    return kExitInternal;
  }
  std::printf("%s\n", server.slave_path().c_str());
  std::fflush(stdout);
  const core::Pose2 s = world->start();
  std::fprintf(stderr, "p3dx-sim: %s (%s) in world '%s' at (%.3f, %.3f, %.3f)%s%s\n",
               server.slave_path().c_str(), subclass.c_str(), world->name().c_str(), s.x_m, s.y_m,
               s.th_rad, link.empty() ? "" : ", link ", link.c_str());
  if (tcp_port >= 0) std::fprintf(stderr, "p3dx-sim: ARCOS also on tcp 127.0.0.1:%d\n", server.tcp_port());

  rt::MonotonicClock clock;
  hil::p3dx::P3dxRealtimeRunner runner(server, clock);
  runner.start();
  while (!g_stop) std::this_thread::sleep_for(std::chrono::milliseconds(20));
  runner.stop();
  const auto t = emu.telemetry();
  std::fprintf(stderr, "p3dx-sim: stopping: %llu SIPs sent, %llu commands, %llu bad checksums; true pose (%.3f, %.3f, %.3f)\n",
               static_cast<unsigned long long>(t.sips_sent), static_cast<unsigned long long>(t.commands),
               static_cast<unsigned long long>(t.bad_checksums), t.true_pose.x_m, t.true_pose.y_m,
               t.true_pose.th_rad);
  server.close();
  if (!link.empty()) std::remove(link.c_str());
  return kExitOk;
}

}  // namespace

int main(int argc, char** argv) { return splam::host::guarded_main("p3dx-sim", run, argc, argv); }
