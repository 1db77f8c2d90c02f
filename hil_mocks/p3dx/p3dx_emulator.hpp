#pragma once
// An emulated Pioneer P3DX behind an ARCOS server, meant to be indistinguishable from the robot for
// an ARCOS client (../shared/protocols/ARCOS.md): junk before the first header is skipped, SYNC0/1
// are echoed and SYNC2 answered with name, "Pioneer" and the subclass, OPEN/CLOSE with or without
// an argument, SIPs every 100 ms after OPEN, CONFIGpac on CONFIG, motion only after ENABLE 1, a 2 s
// watchdog that stops the robot (and revives on the next packet), acceleration limits.
//
// Physics: unicycle kinematics of the P3DX in a World (disk of kRobotRadius_m); the true pose,
// plus odometry integrated by the "controller" from encoders that see systematic error (wheel
// radius and wheelbase mismatch) and random error per metre and per radian; bumpers and stall on
// contact; the 15-bit wrap of the position counters.
//
// Time is passed in: step(now_ns) advances physics to now and queues the SIPs that are due, so a
// test can run it on a SimClock faster than real time; P3dxPtyServer puts it on a pty and
// P3dxRealtimeRunner on a thread. All public methods are thread-safe (one mutex): a combined
// robot simulator may read true_pose() from another thread.
#include <cstdint>
#include <mutex>
#include <random>
#include <span>
#include <string>
#include <vector>

#include "core/geometry/pose2.hpp"
#include "hil_mocks/p3dx/p3dx_wire.hpp"
#include "hil_mocks/world/world.hpp"

namespace splam::hil::p3dx {

using TimeNs = std::int64_t;

struct P3dxParams {
  std::string name = "splam-p3dx";
  std::string subclass = "p3dx-sh";     // "p3dx" (DistConvFactor 0.485) or "p3dx-sh" (1.0)
  std::string serial = "SIM0001";
  double dist_conv = 1.0;               // mm per position count; set from subclass by for_subclass()
  double angle_conv_rad = 0.001534;     // rad per THPOS count (2 pi / 4096)
  double vel_conv = 1.0;
  double diff_conv = 0.0056;
  // Motion limits (the firmware's defaults; SETV/SETA/SETRV/SETRA change them).
  double top_vel_mmps = 2200.0, top_rotvel_dps = 500.0;
  double max_vel_mmps = 1500.0, max_rotvel_dps = 300.0;
  double accel_mmps2 = 300.0, decel_mmps2 = 300.0;
  double rot_accel_dps2 = 100.0, rot_decel_dps2 = 100.0;
  double stop_decel_mmps2 = 2000.0;      // watchdog / bumper / E-stop stops
  double stop_rot_decel_dps2 = 600.0;
  // Geometry and odometry errors.
  double wheelbase_m = 2.0 / 0.0056e3;  // nominal (consistent with DiffConvFactor), what the
                                        // controller integrates with
  double wheelbase_error = 0.0;         // true = nominal * (1 + error)
  double left_wheel_error = 0.0;        // true travel = encoder travel * (1 + error)
  double right_wheel_error = 0.0;
  double noise_m_per_sqrt_m = 0.0;      // random wheel travel error, std dev per sqrt(metre)
  double noise_rad_per_sqrt_rad = 0.0;  // random heading error, std dev per sqrt(radian turned)
  std::uint32_t seed = 1;
  double robot_radius_m = kRobotRadius_m;
  // Protocol timing.
  TimeNs sip_period_ns = 100'000'000;
  TimeNs watchdog_ns = 2'000'000'000;
  // What the next packet after a watchdog stop does (docs/interop.md). false (the default): the
  // stop clears the commanded velocities and position moves, so the robot stays at rest until a
  // new motion command; a reconnecting client's SYNC0 (the same bytes as PULSE) never sets it
  // driving again. true: the manual's rule (MAN-AROS p.43, not checked on hardware), the robot
  // revives and accelerates back to its last commanded speed.
  bool watchdog_revives_last_speed = false;
  // The CONFIGpac's fields after autobaud, in the order ARIA reads them (59 bytes more; p3dx-sim
  // sends them). false: the 101 bytes the emulator sent before, which the simulated robot of
  // splamd --sim keeps: its runs are chaotic in the start time, and 62 ms more on a 9600-baud line
  // took corridors seed 1 from 0.035 m to 0.54 m ATE (docs/daemon.md).
  bool config_later_fields = true;
  TimeNs physics_step_ns = 5'000'000;   // integration step inside step()
  double battery_v = 13.0;
  int host_baud = 9600;                 // the rate it listens at after power-up (0: any rate);
                                        // HOSTBAUD changes it until CLOSE
  bool sonar_enabled_at_open = true;
  double sonar_max_range_m = 5.0;

  /// Defaults for "p3dx" or "p3dx-sh" (the conversion factors of §1.7); false if unknown.
  static bool for_subclass(const std::string& subclass, P3dxParams& out);
};

struct P3dxTelemetry {
  core::Pose2 true_pose;       // in the world frame
  core::Pose2 odom_pose_mm;    // the controller's odometry: x,y in mm, th in rad (counter frame)
  double v_mmps = 0.0, w_dps = 0.0;  // actual
  double target_v_mmps = 0.0, target_w_dps = 0.0;
  bool open = false, motors_enabled = false, watchdog_tripped = false;
  bool bumped = false, stalled = false;
  std::uint64_t sips_sent = 0, commands = 0, bad_checksums = 0, junk_bytes = 0;
  TimeNs last_packet_ns = 0;
  std::uint16_t xpos_raw = 0, ypos_raw = 0;
  std::int16_t thpos_raw = 0;
};

class P3dxEmulator {
 public:
  P3dxEmulator(const World& world, P3dxParams params);
  P3dxEmulator(const World& world, P3dxParams params, core::Pose2 start);

  /// Bytes from the client (any chunking, junk allowed).
  void receive(std::span<const std::uint8_t> bytes, TimeNs now_ns);
  /// Advances physics and the SIP schedule to now_ns (monotonic; earlier times are ignored).
  void step(TimeNs now_ns);
  /// Moves the queued output (echoes, replies, SIPs) into `out` (appended); returns the count.
  std::size_t take_output(std::vector<std::uint8_t>& out);

  core::Pose2 true_pose() const;
  P3dxTelemetry telemetry() const;
  /// The serial rate the controller currently talks at (0: any).
  int host_baud() const;
  const P3dxParams& params() const { return params_; }
  /// Places the robot (simulator set-up, kidnapping); odometry is untouched.
  void set_true_pose(const core::Pose2& p);
  /// The battery's voltage from now on (the SIP's battery field).
  void set_battery_v(double v);
  /// The robot's own motors button: the motors are disabled until a client enables them again.
  void press_motors_button();
  /// Power cycle of the controller: session closed, counters and odometry reset to 0.
  void reset_controller();

 private:
  enum class Link : std::uint8_t { kIdle, kGotSync0, kGotSync1, kReady, kOpen };

  void handle(const Command& c, TimeNs now_ns);
  void integrate(double dt_s);
  void queue(std::vector<std::uint8_t> frame);
  void queue_sip();
  void queue_config();
  void queue_encoder();
  void close_session();
  void clear_motion();  // targets to zero, position moves cancelled
  double sonar_range_mm(int i) const;

  mutable std::mutex mu_;
  const World& world_;
  P3dxParams params_;
  CommandReceiver rx_;
  Command cmd_;
  std::vector<std::uint8_t> out_;
  std::mt19937 rng_;
  std::normal_distribution<double> gauss_{0.0, 1.0};

  Link link_ = Link::kIdle;
  TimeNs now_ns_ = 0;
  bool time_started_ = false;
  TimeNs next_sip_ns_ = 0;
  TimeNs last_packet_ns_ = 0;
  std::uint64_t sips_sent_ = 0, commands_ = 0;

  bool motors_enabled_ = false, watchdog_tripped_ = false, estop_ = false;
  bool sonar_on_ = true;
  int encoder_stream_ = 0;  // ENCODER 1: ENCODERpac with every SIP
  bool vel2_mode_ = false;
  int host_baud_ = 9600;
  double target_v_ = 0.0, target_w_ = 0.0;           // mm/s, deg/s
  double target_vl_ = 0.0, target_vr_ = 0.0;         // VEL2 mode, mm/s
  // Position moves (MOVE, HEAD, DHEAD): translation and rotation each either follow a velocity
  // (VEL / RVEL) or drive to a goal with the max velocity and accel/decel in force, until a
  // velocity command (VEL, RVEL, ROTATE, VEL2), STOP, E-STOP, ENABLE 0 or CLOSE cancels them.
  bool trans_pos_ = false, rot_pos_ = false;
  double trans_goal_mm_ = 0.0;   // the encoders' mean travel at the goal
  double rot_goal_rad_ = 0.0;    // the controller's (unwrapped) heading at the goal
  double v_ = 0.0, w_ = 0.0;                         // actual, mm/s and deg/s
  core::Pose2 truth_;
  double odo_x_mm_ = 0.0, odo_y_mm_ = 0.0, odo_th_rad_ = 0.0;
  double enc_left_mm_ = 0.0, enc_right_mm_ = 0.0;
  bool bumped_front_ = false, bumped_rear_ = false, stalled_ = false;
};

}  // namespace splam::hil::p3dx
