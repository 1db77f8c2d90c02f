#pragma once
// splamd's process: the threads, their hand-overs, the shutdown order, the outputs.
//
//   arcos         SIPs in, commands out; a command from a pose older than its timeout is a stop
//   scip          scans in (the URG client), pushed into the scan ring
//   localization  pairs each scan with the odometry over its sweep, localizes and maps
//   control       the controller and safety of core/control on every localized pose, and a tick
//   planner       the pose graph step and the SRT explorer between two scans
//   supervisor    signals, deadlines, the end of the run, the status line, the watchdog
//   io            events.log, the outputs, the recorder, the control socket
//
// Every wait goes through a TimeDomain: real time on the robot, the simulated one under --sim and
// --replay (the same seed then gives the same trajectory at any --speed).
#include <cstdint>
#include <filesystem>
#include <string>
#include <vector>

#include "hil_mocks/sim/sim_devices.hpp"

namespace splam::host::daemon {

enum class Mode : std::uint8_t { kLive, kSim, kReplay };

struct DaemonOptions {
  Mode mode = Mode::kLive;
  std::filesystem::path config_file;  // empty: the mode's default
  std::string world;                  // --sim: a file or a name of config/worlds
  std::uint32_t seed = 1;
  double speed = 0.0;                 // simulated seconds per wall second; 0: as fast as possible
  double duration_s = 0.0;            // > 0: stop after this long (simulated or real)
  std::uint32_t urg_timer_start_ms = 0;
  std::filesystem::path out_dir;
  std::string record_file;            // --record
  std::string replay_file;            // --replay
  std::string ctl_socket;             // empty: the default place
  bool quiet = false;                 // no status line
  std::vector<double> kidnap_at_s;    // --kidnap-at (--sim): the true robot teleported at these times
  double patrol_until_s = 0.0;        // --patrol-until: once explored, drive between tree nodes until then
  std::vector<hil::sim::SimEvent> sim_events;  // --sim-event: the simulated robot's battery, its button
  struct Stall {                      // --stall (a test hook): a thread does nothing for a while
    std::string thread;               // "control" or "localization"
    double at_s = 0.0, for_s = 0.0;
  };
  std::vector<Stall> stalls;
};

/// Runs the daemon to its end; returns the exit code (firmware_host/common/exit_codes.hpp).
int run_daemon(const DaemonOptions& options);

}  // namespace splam::host::daemon
