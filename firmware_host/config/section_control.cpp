// [control]: the motion controller, its safety zone and the localization-loss recovery
// (core/control/control_params.hpp documents each key). All keys optional; the P3DX's top
// speeds stay hard caps whatever is set here.
#include "core/control/control_params.hpp"
#include "firmware_host/config/config.hpp"

namespace splam::host {

void read_section(TableReader& t, core::ControlParams& p) {
  t.get("v_max_mps", p.v_max_mps, 0.01, core::kP3dxVCapMps);
  t.get("w_max_radps", p.w_max_radps, 0.01, core::kP3dxWCapRadps);
  t.get("a_max_mps2", p.a_max_mps2, 0.01, 10.0);
  t.get("alpha_max_radps2", p.alpha_max_radps2, 0.01, 50.0);
  t.get("reach_m", p.reach_m, 0.005, 2.0);
  t.get("heading_tol_rad", p.heading_tol_rad, 0.001, 1.0);
  t.get("turn_start_rad", p.turn_start_rad, 0.01, 3.15);
  t.get("turn_done_rad", p.turn_done_rad, 0.001, 3.15);
  t.get("lookahead_m", p.lookahead_m, 0.01, 10.0);
  t.get("k_heading", p.k_heading, 0.0, 100.0);
  t.get("k_turn", p.k_turn, 0.0, 100.0);
  t.get("pose_timeout_s", p.pose_timeout_s, 0.01, 10.0);
  t.get("localization_timeout_s", p.localization_timeout_s, 0.01, 10.0);
  t.get("robot_radius_m", p.robot_radius_m, 0.05, 2.0);
  t.get("side_margin_m", p.side_margin_m, 0.0, 1.0);
  t.get("contact_margin_m", p.contact_margin_m, 0.0, 1.0);
  t.get("stop_margin_m", p.stop_margin_m, 0.0, 2.0);
  t.get("brake_decel_mps2", p.brake_decel_mps2, 0.05, 10.0);
  t.get("slow_decel_mps2", p.slow_decel_mps2, 0.01, 10.0);
  t.get("sonar_max_range_m", p.sonar_max_range_m, 0.0, 10.0);
  t.get("min_quality", p.min_quality, 0.0, 1.0);
  t.get("quality_margin", p.quality_margin, 0.0, 1.0);
  t.get("recover_poses", p.recover_poses, 1, 1000);
  t.get("recovery_turn_radps", p.recovery_turn_radps, 0.01, 5.0);
  t.get("recovery_timeout_s", p.recovery_timeout_s, 0.1, 3600.0);
  if (p.turn_done_rad > p.turn_start_rad) t.fail("turn_done_rad", "must be <= turn_start_rad");
}

}  // namespace splam::host
