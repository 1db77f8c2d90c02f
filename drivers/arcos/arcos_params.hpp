#pragma once
// The ARCOS driver's parameters (a plain struct with the defaults); the config file's [arcos]
// section (firmware_host/config/section_arcos.cpp) and [serial.arcos] fill it.
#include <string>

namespace splam::drivers::arcos {

/// The driver's parameters; the config file's [arcos] section fills them.
struct ArcosParams {
  std::string port = "/dev/ttyUSB0";
  int baud = 9600;
  std::string subclass;            // empty: trust the robot's SYNC2 reply
  // Overrides of the subclass's conversion factors (0: the subclass's value), for a robot whose
  // firmware disagrees with the protocol page.
  double dist_conv_mm = 0.0;
  double angle_conv_rad = 0.0;
  double max_vel_mps = 0.7;        // commands are clamped to these
  double max_rotvel_dps = 100.0;
  // The robot's own ramps (SETA, SETRA after OPEN; 0: keep the firmware's, 300 mm/s^2 and
  // 100 deg/s^2 on a P3DX). A stop is as quick as decel allows: the controller's braking distance
  // must not assume more (the daemon sends its [control] brake_decel_mps2 here).
  double accel_mmps2 = 0.0, decel_mmps2 = 0.0;
  double rot_accel_dps2 = 0.0, rot_decel_dps2 = 0.0;
  int cmd_timeout_ms = 600;
  int pulse_period_ms = 250;       // keep-alive, at most 500 (robot watchdog is 2 s)
  int link_loss_ms = 300;          // no SIP for this long: link lost (SIPs every 100 ms: 3 missed)
  int sync_reply_timeout_ms = 300; // per handshake step
  int handshake_max_tries = 20;    // then the port is closed and opened again
  int reconnect_period_ms = 200;
  bool request_config = true;      // ask for a CONFIGpac (used for information only)
  bool enable_motors = true;
  bool use_vel2 = false;           // VEL2 (wheel speeds) instead of VEL + RVEL
  bool sonar = true;
  // Autobaud: when the handshake fails at a rate, try the next of baud, 9600, 38400, 19200,
  // 115200, 57600; once connected, switch the link to switch_to_baud (0: stay) with HOSTBAUD.
  bool autobaud = false;
  int switch_to_baud = 0;

  /// Empty when usable, else a message naming the bad key and its value.
  std::string validate() const;
};

}  // namespace splam::drivers::arcos
