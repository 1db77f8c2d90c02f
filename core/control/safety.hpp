#pragma once
// The safety filter, run in every control cycle whatever the planner or the tracker want. The
// robot is a disk (robot_radius_m); it only drives forward. Its path is the forward sweep of the
// disk inflated by side_margin_m: a return at (x >= 0, |y| < half-width) is hit after the free
// travel x - sqrt(half_width^2 - y^2). Returns behind the centre line recede and are ignored,
// except those within contact_margin_m of the disk (touching: translation stops). Sonar echoes
// (glass, low obstacles, the sides and rear the laser does not see) count as the laser's, each as
// three points on its cone's arc. The allowed speed is the one that stops, after one reaction
// time, stop_margin_m short of the nearest return: at slow_decel while slowing (smooth, no
// oscillation at the zone's edge), at brake_decel when the zone v^2 / (2 brake_decel) +
// reaction + margin is entered. Rotation in place sweeps no new area and is never limited here.
// The sweep is straight ahead even while the tracker steers: an arc leaves it by s^2 w / (2 v) at
// travel s, 9 cm at worst (0.5 m/s, 1 rad/s, 0.3 m) but little on a tracked segment (w ~ 0).
#include <limits>
#include <span>

#include "core/control/command.hpp"
#include "core/control/control_params.hpp"

namespace splam::core {

struct PathClearance {
  double free_m = std::numeric_limits<double>::infinity();  // travel ahead before the inflated disk touches
  bool contact = false;    // a return within contact_margin_m of the disk (free_m is then 0)
  bool from_sonar = false; // the nearest return is a sonar echo
  Vec2 p_base_nearest{0.0, 0.0};
};

/// [rt] The free travel straight ahead, from laser returns and sonar echoes in the base frame.
PathClearance path_clearance(std::span<const Vec2> laser_base, std::span<const SonarReading> sonars,
                             const ControlParams& p);

/// [rt] The largest speed that stops margin_m short of free_m at decel_mps2 after reaction_s at
/// that speed; 0 when free_m <= margin_m.
double stopping_speed_mps(double free_m, double decel_mps2, double reaction_s, double margin_m);

struct SafetyLimit {
  double v_mps = 0.0;
  CommandReason reason = CommandReason::kTracking;  // kSafetySlow or kSafetyStop when limited
  bool limited = false;
};

/// [rt] Limits the wanted forward speed: never above the slowing profile, braking toward it at up
/// to brake_decel (v_prev: the last command; v_meas: odometry); a stop when the current speed is
/// inside the stop zone or the profile is below creep_mps.
SafetyLimit limit_translation(double v_wanted_mps, double v_prev_mps, double v_meas_mps, double dt_s,
                              const PathClearance& clearance, const ControlParams& p);

}  // namespace splam::core
