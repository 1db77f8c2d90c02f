#pragma once
// What the daemon's threads hand each other, through the rings and mailboxes of rt/. Plain,
// fixed-size, trivially copyable (a bridge thread for other machines can read the mailboxes).
#include <array>
#include <cstdint>
#include <cstring>

#include "core/geometry/pose2.hpp"
#include "core/scan/laser_scan.hpp"
#include "rt/clock.hpp"

namespace splam::host::daemon {

using rt::TimeNs;

/// Thread slots: the order of the simulated interleaving (and nothing else).
enum Slot : int {
  kSlotDevices = 0,  // the simulated robot or the replay feeder
  kSlotArcos,
  kSlotScip,
  kSlotLocalization,
  kSlotControl,
  kSlotPlanner,
  kSlotSupervisor,
  kSlotIo,
  kSlotGraph,  // the pose graph's solves
};

/// Wake-ups between threads (TimeDomain events).
enum Event : int {
  kEvScan = 0,      // scip -> localization: a scan in the ring
  kEvPose,          // localization -> control: a localized pose
  kEvCommand,       // control -> arcos: a velocity command
  kEvPlanGo,        // localization -> planner: a localized scan to plan on
  kEvPlanDone,      // planner -> localization: done with the map and the scan
  kEvGoalResult,    // control -> planner
  kEvShutdown,      // supervisor -> everyone
  kEvOdom,          // arcos -> localization: a SIP in the odometry ring
  kEvGraphGo,       // planner -> graph: an optimization to solve
  kEvGraphDone,     // graph -> planner: solved
  kEvCount,
};

/// One odometry reading (a SIP), stamped when its first byte left the robot.
struct OdomMsg {
  TimeNs stamp_ns = 0;
  core::Pose2 odom;
  double v_mps = 0.0, w_radps = 0.0;
};

/// The robot's latest state (arcos -> control, supervisor, status).
struct RobotMsg {
  TimeNs stamp_ns = 0;
  std::uint64_t sip_count = 0;
  core::Pose2 odom;
  double v_mps = 0.0, w_radps = 0.0;
  double battery_v = 0.0;
  bool connected = false, motors_enabled = false, estop = false, stall = false;
  std::uint8_t front_bumpers = 0, rear_bumpers = 0;
  std::array<double, 16> sonar_range_m{};
};

struct ScanMsg {
  core::LaserScan scan;
  TimeNs arrival_mono_ns = 0;  // CLOCK_MONOTONIC when its last byte was read (end-to-end latency)
  std::uint64_t seq = 0;       // the scip thread's count: its obstacles' and its pose's too
};

/// A localized pose and what the safety checks need of its scan (localization -> control).
/// A scan's obstacles for the safety checks as soon as it arrives (localized = false), then its
/// localized pose once the odometry over its sweep is in (localized = true).
struct PoseMsg {
  bool localized = false;
  TimeNs stamp_ns = 0;          // the scan's (beam 0)
  core::Pose2 T_map_base;
  core::Pose2 odom_at_stamp;    // odometry at the same time (dead reckoning from here)
  // Maps the ARCOS thread's odometry (RobotMsg::odom) into odom_at_stamp's frame: after a lost
  // link the localizer takes the odometry up where it last used it, and dead reckoning from this
  // pose must use the same frame.
  core::Pose2 odom_offset;
  double quality = 0.0;
  TimeNs arrival_mono_ns = 0;
  std::uint64_t scan_index = 0;
  std::uint64_t seq = 0;        // ScanMsg::seq of its scan
  std::uint32_t points = 0;
  std::array<float, 2 * core::kMaxBeams> laser_base_xy{};  // returns in the base frame
};

/// The pose the controller acted on at its last step (control -> io, status, a bridge).
struct ControlPoseMsg {
  TimeNs stamp_ns = 0;  // the control step's time
  core::Pose2 T_map_base;
};

struct CommandMsg {
  double v_mps = 0.0, w_radps = 0.0;
  TimeNs pose_stamp_ns = 0;     // the pose it was computed from
  TimeNs arrival_mono_ns = 0;   // its scan's arrival (0: a tick's command)
};

struct GoalResultMsg {
  std::uint32_t goal_id = 0;
  bool reached = false;
  core::Pose2 T_map_base;
};

/// The planner's latest output (planner -> control, status).
struct PlannerMsg {
  std::uint32_t goal_id = 0;
  std::uint8_t goal_kind = 0;     // core::MotionGoal::Kind
  double from_x = 0, from_y = 0, to_x = 0, to_y = 0, heading_rad = 0;
  int target_node = -1;
  bool has_home = false, home_safe = false;
  double home_x = 0, home_y = 0;
  std::uint8_t state = 0;         // core::ExplorerState
  int nodes = 0;
  bool complete = false, finished = false, tree_full = false;
};

/// One trajectory.csv row before the truth is known (localization -> io).
struct TrajMsg {
  TimeNs stamp_ns = 0;
  std::uint64_t scan_index = 0;
  core::Pose2 est, odo;
  int matched = 0;
  double quality = 0.0;
  float latency_us = 0.0f;
  float odom_wait_ms = 0.0f;  // simulated or real time waited for the SIP after the sweep
  int features = 0;
};

/// A line of events.log from any thread (formatted by the producer into a fixed buffer).
struct EventMsg {
  TimeNs t_ns = 0;
  std::array<char, 120> text{};
  void set(const char* s) {
    std::strncpy(text.data(), s, text.size() - 1);
    text.back() = '\0';
  }
};

/// Bytes of one device read or written, for the recorder (device thread -> io).
struct ByteChunk {
  TimeNs t_ns = 0;
  std::uint8_t stream = 0;
  std::uint16_t len = 0;
  std::array<std::uint8_t, 240> data{};
};

/// Requests of the control socket (io -> planner).
struct CtlMsg {
  enum Kind : std::uint8_t { kStop, kResume, kHome, kGoto } kind = kStop;
  double x_m = 0, y_m = 0, th_rad = 0;
  bool has_th = false;
};

}  // namespace splam::host::daemon
