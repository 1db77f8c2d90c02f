#pragma once
// The simulated robot of `splamd --sim`: the emulated P3DX (ARCOS) and URG-04LX (SCIP 2.0) on two
// pseudo-terminals, in one world, on one thread of a TimeDomain (in the simulated domain it takes
// turns with the daemon's threads, so a run is deterministic). The daemon opens the ptys through
// its unchanged drivers, as it would /dev/p3dx and /dev/urg.
//
// The P3DX's serial line is modelled at its baud rate (10 bits a byte): a SIP reaches the host
// when its last byte would have, so the host's "arrival minus transmission time" stamp is right.
// The laser sees the world from the true pose at each step's time (a history sampled at every
// physics tick and every wake-up). The truth (poses, coverage, contacts) is kept for the outputs.
#include <atomic>
#include <cstdint>
#include <deque>
#include <mutex>
#include <string>
#include <vector>

#include "drivers/serial/pty.hpp"
#include "hil_mocks/faults/fault_injector.hpp"
#include "hil_mocks/p3dx/p3dx_emulator.hpp"
#include "hil_mocks/sim/sim_config.hpp"
#include "hil_mocks/urg04lx/pose_history.hpp"
#include "hil_mocks/urg04lx/urg_emulator.hpp"
#include "hil_mocks/world/free_space.hpp"
#include "hil_mocks/world/world.hpp"
#include "rt/time_domain.hpp"

namespace splam::hil::sim {

/// Something that happens to the simulated robot at a simulated time (tests of the daemon's
/// reactions): its battery runs down, someone presses its motors button, the laser reports
/// hardware trouble (status 50, which the client's reset clears).
struct SimEvent {
  enum class Kind : std::uint8_t { kBatteryVolts, kMotorsButton, kLaserTrouble };
  double t_s = 0.0;  // from the start of the run
  Kind kind = Kind::kBatteryVolts;
  double value = 0.0;
};

struct SimDevicesConfig {
  std::string link_dir;                  // <link_dir>/p3dx and <link_dir>/urg point at the ptys
  std::uint32_t seed = 1;
  OdometryErrorParams odometry;          // [sim.odometry], turned into wheel errors
  std::string subclass = "p3dx-sh";
  int baud = 9600;                       // the P3DX's host link
  std::uint32_t urg_timer_start_ms = 0;  // --urg-timer-start (the 24-bit wrap)
  bool urg_noise = true;
  rt::TimeNs tick_ns = 10 * rt::kNsPerMs;  // pose-history step (the P3DX integrates at 5 ms inside)
  std::vector<SimEvent> events;          // in any order
  std::vector<double> kidnap_at_s;       // --kidnap-at: the true robot teleported at these times
  double kidnap_min_distance_m = 3.0;    // ... at least this far from where it is
  double kidnap_min_turn_rad = 0.7853981633974483;  // ... and turned by at least this (45 deg)
  double kidnap_clearance_m = 0.5;       // ... onto a covered reachable cell this clear of the walls
  // Byte faults and pulled cables on each link, both directions ([sim.faults.arcos], [sim.faults.scip]).
  faults::FaultParams arcos_faults, scip_faults;
};

/// A pulled cable and what the robot did meanwhile (the reliability scenarios' measure).
struct OutageRecord {
  int device = 0;                       // 0 the P3DX's cable, 1 the URG-04LX's
  rt::TimeNs down_ns = 0, up_ns = -1;   // pulled, plugged back (-1: not yet)
  rt::TimeNs last_to_host_ns = -1;      // the device's last bytes to the host before it
  bool moving = false;                  // the robot was moving when it was pulled
  rt::TimeNs stop_commanded_ns = -1;    // then: first time the robot's target speed was zero
  rt::TimeNs at_rest_ns = -1;           // ... and first time it was at rest after that
};

/// From a given moment on (a test hook's thread stall): the robot's first zero target speed, and
/// the first time it was at rest after that.
struct StopWatch {
  rt::TimeNs since_ns = 0;
  int tag = 0;                          // the caller's
  bool moving = false;                  // the robot was moving at since_ns
  rt::TimeNs stop_commanded_ns = -1;
  rt::TimeNs at_rest_ns = -1;
};

/// What the fault injection did to one device's link (both directions).
struct LinkFaults {
  faults::FaultCounts to_host, from_host;
  int outages = 0;  // cables pulled so far
};

/// One kidnap of the simulated robot: where the true robot was, where it was put (odometry untouched).
struct KidnapRecord {
  rt::TimeNs t_ns = 0;
  core::Pose2 from, to;
};

/// P3DX wheel and wheelbase errors that give the odometry error of [sim.odometry] (its systematic
/// part exactly, its random part per metre of wheel travel and per radian turned).
void apply_odometry_error(const OdometryErrorParams& e, p3dx::P3dxParams& p);

struct TruthSample {
  rt::TimeNs t_ns = 0;
  core::Pose2 pose;
};

class SimDevices {
 public:
  SimDevices(const World& world, const SimDevicesConfig& config, rt::TimeDomain& domain);
  SimDevices(const SimDevices&) = delete;
  SimDevices& operator=(const SimDevices&) = delete;

  /// Opens both ptys and their links. False + message on failure.
  bool open(std::string* error);
  std::string arcos_link() const { return config_.link_dir + "/p3dx"; }
  std::string scip_link() const { return config_.link_dir + "/urg"; }

  /// The thread's body: takes part in the domain in `slot` until stop().
  void run(int slot);
  void stop() { stop_after(0); }
  /// Ends run() once the simulated time reaches t_ns (the robot comes to rest on the last commands).
  void stop_after(rt::TimeNs t_ns) {
    stop_at_ns_.store(t_ns, std::memory_order_release);
    stop_.store(true, std::memory_order_release);
  }

  // The truth; safe from any thread. The true pose is kept at every tick for the last
  // kTruthKept ticks at least (100 s at 10 ms): older times give the oldest kept.
  static constexpr std::size_t kTruthKept = 10000;
  core::Pose2 true_pose_at(rt::TimeNs t_ns) const;
  double coverage() const;
  int collisions() const;
  double distance_m() const;
  /// Time and true path length when coverage first reached 95 % (-1: never).
  double time_to_95_s() const;
  double path_to_95_m() const;
  p3dx::P3dxTelemetry telemetry() const { return robot_.telemetry(); }
  /// The time the P3DX last received a motion command, a stop and a motors-off (-1: never).
  struct CommandLog {
    rt::TimeNs last_bytes_ns = -1;    // any bytes from the host
    rt::TimeNs last_motion_ns = -1;   // a non-zero velocity took effect
    rt::TimeNs stopped_at_ns = -1;    // the robot at rest (after the last motion)
    rt::TimeNs motors_off_ns = -1;    // motors disabled by the host
  };
  CommandLog command_log() const;
  /// The kidnaps done so far, in time order.
  std::vector<KidnapRecord> kidnaps() const;
  /// The faults injected so far on a device's link (0 the P3DX's, 1 the URG's).
  LinkFaults link_faults(int device) const;
  std::vector<OutageRecord> outages() const;
  /// Starts a StopWatch at t_ns (any thread); stop_watches() in the order started.
  void watch_stop(rt::TimeNs t_ns, int tag);
  std::vector<StopWatch> stop_watches() const;

 private:
  void step_to(rt::TimeNs t_ns);
  void pump_p3dx_wire(rt::TimeNs t_ns);
  void queue_p3dx_output(rt::TimeNs t_ns);
  /// Pulls or plugs back a device's cable as its outages say; true while it is pulled.
  bool update_link(int dev, rt::TimeNs t_ns);
  void write_to_host(int dev, std::span<const std::uint8_t> bytes);
  /// A seeded random pose for kidnap k: a covered, reachable cell clear of the walls, at least
  /// kidnap_min_distance_m and kidnap_min_turn_rad from `from` (false: no such cell).
  bool kidnap_pose(std::size_t k, const core::Pose2& from, core::Pose2& to) const;

  const World& world_;
  SimDevicesConfig config_;
  rt::TimeDomain& domain_;
  p3dx::P3dxEmulator robot_;
  PoseHistory history_;
  UrgEmulator laser_;
  drivers::PtyPair arcos_pty_, scip_pty_;
  // Per device (0 the P3DX, 1 the URG): the faults toward the host and from it, the cable's state.
  faults::FaultInjector to_host_[2], from_host_[2];
  bool unplugged_[2] = {false, false};
  rt::TimeNs last_to_host_ns_[2] = {-1, -1};
  std::vector<OutageRecord> outage_log_;
  std::vector<StopWatch> stop_watches_;
  bool moving_ = false;  // at the last tick
  std::vector<std::uint8_t> faulted_;
  std::atomic<bool> stop_{false};
  std::atomic<rt::TimeNs> stop_at_ns_{0};
  rt::TimeNs t0_ns_ = 0;

  // The P3DX's line: frames queued with the time their last byte reaches the host.
  struct WireFrame {
    rt::TimeNs due_ns = 0;
    std::vector<std::uint8_t> bytes;
  };
  std::deque<WireFrame> wire_;
  rt::TimeNs wire_free_ns_ = 0;
  rt::TimeNs robot_now_ns_ = 0;
  std::vector<bool> event_done_;
  std::vector<bool> kidnap_done_;
  std::vector<std::uint8_t> out_buf_;

  mutable std::mutex mu_;  // the truth below
  FreeSpace free_space_;
  CoverageTracker coverage_;
  std::vector<TruthSample> truth_;
  std::uint64_t truth_scans_seen_ = 0;
  int collisions_ = 0;
  bool contact_ = false;
  bool motors_were_enabled_ = false;
  double distance_m_ = 0.0;
  double t95_s_ = -1.0, path95_m_ = -1.0;
  CommandLog log_;
  std::vector<KidnapRecord> kidnaps_;
};

}  // namespace splam::hil::sim
