#pragma once
// The motion controller's settings (config section [control]): motion bounds, segment tracking,
// the safety zone and the localization-loss recovery. Plain values; sanitized() makes a set the
// controller can run with (caps, positive bounds) without throwing.
#include <numbers>

namespace splam::core {

// The P3DX's own top speeds: hard caps, whatever the config says.
inline constexpr double kP3dxVCapMps = 1.2;
inline constexpr double kP3dxWCapRadps = 5.24;  // 300 deg/s

struct ControlParams {
  // Motion bounds, between consecutive commands (v and w are also capped at the P3DX's).
  double v_max_mps = 0.5;
  double w_max_radps = 1.0;
  double a_max_mps2 = 0.3;
  double alpha_max_radps2 = 1.0;

  // Segment tracking.
  double reach_m = 0.08;            // arrived within this of `to` (or once past it along the segment)
  double heading_tol_rad = 0.03;    // a final heading / turn in place is done within this
  double turn_start_rad = 0.5;      // heading error above which the robot stops and turns in place ...
  double turn_done_rad = 0.1;       // ... until it is below this (hysteresis)
  double lookahead_m = 0.4;         // cross-track: the desired heading meets the segment this far ahead
  double k_heading = 1.5;           // tracking: w per rad of heading error (1/s)
  double k_turn = 2.0;              // turn in place: w per rad of error near the target (1/s)
  double profile_decel_share = 0.8; // stopping at `to` (and at a heading) plans with this share of
                                    // a_max (alpha_max), so the rate limit can follow the profile

  // Time.
  double nominal_dt_s = 0.1;        // the first cycle's dt (URG-04LX: 10 scans/s)
  double dt_min_s = 0.001;          // dt from consecutive now_ns, clamped to [dt_min, dt_max]
  double dt_max_s = 0.2;
  double pose_timeout_s = 0.5;      // a pose older than this stops the robot (no blind driving)
  // A scan that came this long ago and is still not localized (and the localizer is not waiting
  // for its odometry) stops the robot at once: a stalled localization is caught one scan after
  // the stall, long before the last pose's age passes pose_timeout_s (poses reach 0.35 s of age
  // in normal running: the sweep, the line, the SIP after it, a scan period).
  double localization_timeout_s = 0.15;

  // Safety: the robot is a disk; the zone is its forward sweep, inflated by side_margin, plus
  // the braking distance at the current speed and stop_margin ahead.
  double robot_radius_m = 0.26;
  double side_margin_m = 0.06;      // 0.32 m half-width: a centred 1.2 m door leaves 0.28 m a side
  double contact_margin_m = 0.02;   // any return this close to the disk stops translation
  double stop_margin_m = 0.10;      // gap left ahead of the inflated disk when stopped
  double brake_decel_mps2 = 0.8;    // safety braking (may exceed a_max)
  double slow_decel_mps2 = 0.2;     // the slowing profile (<= a_max: approached smoothly)
  double reaction_s = 0.1;          // one cycle at the commanded speed before the next one acts
  double creep_mps = 0.01;          // a safety limit below this is a stop
  double sonar_half_cone_rad = 0.13;  // a sonar echo lies anywhere on its cone's arc: 3 points
  double sonar_max_range_m = 3.0;   // echoes beyond (no echo: 5 m on the P3DX) are ignored

  // Recovery from a localization loss.
  double min_quality = 0.2;         // below: recovery starts
  double quality_margin = 0.1;      // recovered at min_quality + this ...
  int recover_poses = 3;            // ... for this many consecutive poses
  double recovery_turn_radps = 0.3;
  double recovery_turn_rad = 2.0 * std::numbers::pi;  // one full turn, from the odometry's w
  double recovery_timeout_s = 20.0; // the drive to the last good pose
  double rest_mps = 0.02;           // measured speeds below these: at rest (stopping done)
  double rest_radps = 0.05;
};

/// The params with v and w capped at the P3DX's, every bound positive, slow_decel <= a_max and
/// brake_decel, dt_min <= dt_max, turn_done <= turn_start; other values unchanged.
ControlParams sanitized(ControlParams p);

}  // namespace splam::core
