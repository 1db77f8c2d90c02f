// splamd: the onboard SPLAM daemon. See --help and the README.
#include <unistd.h>

#include <cstdio>
#include <cstdlib>
#include <cmath>
#include <exception>
#include <stdexcept>
#include <string>
#include <vector>

#include "drivers/usb/usb_discovery.hpp"
#include "firmware_host/common/exit_codes.hpp"
#include "firmware_host/config/config.hpp"
#include "firmware_host/daemon/ctl_socket.hpp"
#include "firmware_host/daemon/daemon.hpp"

namespace {

using namespace splam::host;

constexpr const char* kUsage =
    "usage: splamd [--config FILE] [--out DIR] [--record FILE]            the real robot\n"
    "       splamd --sim [--world FILE|NAME] [--seed N] [--speed X] [--duration S]\n"
    "              [--urg-timer-start MS] [--sim-event T:battery=V|T:motors-button]\n"
    "              [--kidnap-at S]... (the true robot teleported at S s: kidnap recovery)\n"
    "              [--patrol-until S] (explored, drive between tree nodes until S s: soak runs)\n"
    "              [--config FILE] [--record FILE] --out DIR\n"
    "       splamd --replay FILE --out DIR\n"
    "       splamd --check-config FILE | --list-devices | --version | --help\n"
    "       splamd ctl [--socket PATH] status|pause|resume|stop|home|goto X,Y[,TH]\n"
    "test hook: --stall control|localization:AT_S:FOR_S (the thread does nothing for a while)\n"
    "exit codes: 0 ok, 64 usage, 65 data, 69 device, 70 internal, 78 config\n";

int usage_error(const std::string& why) {
  std::fprintf(stderr, "splamd: %s\n%s", why.c_str(), kUsage);
  return kExitUsage;
}

bool parse_number(const char* s, double& out) {
  char* end = nullptr;
  out = std::strtod(s, &end);
  return end != s && *end == '\0';
}

int run_ctl(const std::vector<std::string>& args_in) {
  std::vector<std::string> args = args_in;
  std::string socket;
  if (args.size() >= 2 && args[0] == "--socket") {
    socket = args[1];
    args.erase(args.begin(), args.begin() + 2);
  }
  daemon::CtlRequest req;
  std::string err, reply;
  if (!daemon::parse_ctl_args(args, req, &err)) return usage_error(err);
  // The service's socket (RuntimeDirectory=splamd) first, where it exists.
  std::string path = daemon::default_ctl_socket_path(socket);
  if (socket.empty() && std::getenv("RUNTIME_DIRECTORY") == nullptr && ::access("/run/splamd/ctl.sock", F_OK) == 0)
    path = "/run/splamd/ctl.sock";
  if (!daemon::ctl_request(path, req, &reply, &err)) {
    std::fprintf(stderr, "splamd ctl: %s\n", err.c_str());
    return kExitDevice;
  }
  std::fputs(reply.c_str(), stdout);
  return daemon::ctl_reply_ok(reply) ? kExitOk : kExitUsage;
}

int list_devices() {
  using namespace splam::drivers::usb;
  const auto devices = find_devices(kHokuyoVid, kHokuyoPid, DiscoveryRoots{}, nullptr);
  if (devices.empty()) std::printf("no Hokuyo URG attached (USB %04x:%04x)\n", kHokuyoVid, kHokuyoPid);
  for (const auto& d : devices)
    std::printf("urg\t%s\t%s\n", d.node.empty() ? "(no tty bound)" : d.node.c_str(), d.sysfs_name.c_str());
  return kExitOk;
}

}  // namespace

int main(int argc, char** argv) {
  std::vector<std::string> a(argv + 1, argv + argc);
  if (!a.empty() && a[0] == "ctl") return run_ctl({a.begin() + 1, a.end()});
  daemon::DaemonOptions o;
  try {
    for (std::size_t i = 0; i < a.size(); ++i) {
      const std::string& k = a[i];
      auto value = [&]() -> const std::string& {
        if (i + 1 >= a.size()) throw std::invalid_argument(k + " needs a value");
        return a[++i];
      };
      double x = 0.0;
      if (k == "--version") {
        std::printf("splamd %s\n", SPLAMD_VERSION);
        return kExitOk;
      } else if (k == "--help" || k == "-h") {
        std::fputs(kUsage, stdout);
        return kExitOk;
      } else if (k == "--check-config") {
        const std::string& f = value();
        try {
          (void)load_config(f);
        } catch (const std::exception& e) {
          std::fprintf(stderr, "splamd: %s\n", e.what());
          return kExitConfig;
        }
        std::printf("%s: ok\n", f.c_str());
        return kExitOk;
      } else if (k == "--list-devices") {
        return list_devices();
      } else if (k == "--sim") {
        o.mode = daemon::Mode::kSim;
      } else if (k == "--replay") {
        o.mode = daemon::Mode::kReplay;
        o.replay_file = value();
      } else if (k == "--config") {
        o.config_file = value();
      } else if (k == "--world") {
        o.world = value();
      } else if (k == "--out") {
        o.out_dir = value();
      } else if (k == "--record") {
        o.record_file = value();
      } else if (k == "--socket") {
        o.ctl_socket = value();
      } else if (k == "--quiet") {
        o.quiet = true;
      } else if (k == "--seed") {
        if (!parse_number(value().c_str(), x) || x < 0 || x != std::floor(x)) return usage_error("--seed needs a whole number");
        o.seed = static_cast<std::uint32_t>(x);
      } else if (k == "--speed") {
        if (!parse_number(value().c_str(), x) || x <= 0) return usage_error("--speed needs a positive factor of real time");
        o.speed = x;
      } else if (k == "--duration") {
        if (!parse_number(value().c_str(), x) || x <= 0) return usage_error("--duration needs positive seconds");
        o.duration_s = x;
      } else if (k == "--urg-timer-start") {
        if (!parse_number(value().c_str(), x) || x < 0 || x >= 16777216.0) return usage_error("--urg-timer-start needs ms in [0, 2^24)");
        o.urg_timer_start_ms = static_cast<std::uint32_t>(x);
      } else if (k == "--sim-event") {
        // T:battery=V or T:motors-button (what happens to the simulated robot at T seconds)
        const std::string v = value();
        const auto colon = v.find(':');
        splam::hil::sim::SimEvent e;
        if (colon == std::string::npos || !parse_number(v.substr(0, colon).c_str(), e.t_s) || e.t_s < 0)
          return usage_error("--sim-event needs T:battery=VOLTS or T:motors-button, got '" + v + "'");
        const std::string what = v.substr(colon + 1);
        if (what == "motors-button") {
          e.kind = splam::hil::sim::SimEvent::Kind::kMotorsButton;
        } else if (what.rfind("battery=", 0) == 0 && parse_number(what.substr(8).c_str(), e.value) && e.value > 0) {
          e.kind = splam::hil::sim::SimEvent::Kind::kBatteryVolts;
        } else {
          return usage_error("--sim-event: unknown event '" + what + "' (battery=VOLTS, motors-button)");
        }
        o.sim_events.push_back(e);
      } else if (k == "--patrol-until") {
        if (!parse_number(value().c_str(), x) || x <= 0) return usage_error("--patrol-until needs positive seconds");
        o.patrol_until_s = x;
      } else if (k == "--kidnap-at") {
        if (!parse_number(value().c_str(), x) || x <= 0) return usage_error("--kidnap-at needs positive seconds");
        o.kidnap_at_s.push_back(x);
      } else if (k == "--stall") {
        // THREAD:AT:FOR, a test hook: the thread does nothing for FOR seconds from AT
        const std::string v = value();
        const auto c1 = v.find(':'), c2 = v.find(':', c1 == std::string::npos ? c1 : c1 + 1);
        daemon::DaemonOptions::Stall st;
        if (c1 == std::string::npos || c2 == std::string::npos || !parse_number(v.substr(c1 + 1, c2 - c1 - 1).c_str(), st.at_s) ||
            !parse_number(v.substr(c2 + 1).c_str(), st.for_s) || st.at_s < 0 || st.for_s <= 0)
          return usage_error("--stall needs THREAD:AT_S:FOR_S, got '" + v + "'");
        st.thread = v.substr(0, c1);
        if (st.thread != "control" && st.thread != "localization")
          return usage_error("--stall: the thread is control or localization, got '" + st.thread + "'");
        o.stalls.push_back(st);
      } else {
        return usage_error("unknown argument '" + k + "'");
      }
    }
  } catch (const std::invalid_argument& e) {
    return usage_error(e.what());
  }
  if (o.mode != daemon::Mode::kLive && o.out_dir.empty()) return usage_error("--sim and --replay need --out DIR");
  if (o.mode != daemon::Mode::kSim && (!o.world.empty() || o.urg_timer_start_ms != 0 || !o.sim_events.empty() ||
                                       !o.kidnap_at_s.empty()))
    return usage_error("--world, --urg-timer-start, --sim-event and --kidnap-at are for --sim");
  if (o.mode == daemon::Mode::kReplay && !o.config_file.empty())
    return usage_error("--replay runs with the recording's own config; --config does not apply");
  try {
    return daemon::run_daemon(o);
  } catch (const std::exception& e) {
    std::fprintf(stderr, "splamd: internal error: %s\n", e.what());
    return kExitInternal;
  }
}
