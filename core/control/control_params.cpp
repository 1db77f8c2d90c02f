#include "core/control/control_params.hpp"

#include <algorithm>

namespace splam::core {

namespace {
// NaN and non-positive values become the floor: the controller must run whatever it is given.
double at_least(double v, double floor) { return v >= floor ? v : floor; }
}  // namespace

ControlParams sanitized(ControlParams p) {
  p.v_max_mps = std::min(at_least(p.v_max_mps, 0.0), kP3dxVCapMps);
  p.w_max_radps = std::min(at_least(p.w_max_radps, 0.0), kP3dxWCapRadps);
  p.a_max_mps2 = at_least(p.a_max_mps2, 1e-3);
  p.alpha_max_radps2 = at_least(p.alpha_max_radps2, 1e-3);
  p.brake_decel_mps2 = at_least(p.brake_decel_mps2, 1e-3);
  p.slow_decel_mps2 = std::min({at_least(p.slow_decel_mps2, 1e-3), p.a_max_mps2, p.brake_decel_mps2});
  p.profile_decel_share = std::clamp(at_least(p.profile_decel_share, 0.1), 0.1, 1.0);
  p.reach_m = at_least(p.reach_m, 1e-3);
  p.heading_tol_rad = at_least(p.heading_tol_rad, 1e-4);
  p.turn_start_rad = at_least(p.turn_start_rad, 0.0);
  p.turn_done_rad = std::min(at_least(p.turn_done_rad, 0.0), p.turn_start_rad);
  p.lookahead_m = at_least(p.lookahead_m, 0.01);
  p.dt_min_s = at_least(p.dt_min_s, 1e-6);
  p.dt_max_s = at_least(p.dt_max_s, p.dt_min_s);
  p.nominal_dt_s = std::clamp(at_least(p.nominal_dt_s, p.dt_min_s), p.dt_min_s, p.dt_max_s);
  p.recover_poses = std::max(p.recover_poses, 1);
  p.recovery_turn_radps = std::min(at_least(p.recovery_turn_radps, 1e-3), std::max(p.w_max_radps, 1e-3));
  return p;
}

}  // namespace splam::core
