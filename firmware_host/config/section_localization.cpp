// [localization]: the localizer's thresholds (core/localization/localizer.hpp documents each).
// Every key is optional; an absent key keeps the default. The laser mounting is
// laser_x_m / laser_y_m / laser_th_rad (the laser's pose on the base).
#include "core/localization/localizer.hpp"
#include "firmware_host/config/config.hpp"

namespace splam::host {

void read_section(TableReader& t, core::LocalizerParams& p) {
  t.get("laser_x_m", p.T_base_laser.x_m, -2.0, 2.0);
  t.get("laser_y_m", p.T_base_laser.y_m, -2.0, 2.0);
  t.get("laser_th_rad", p.T_base_laser.th_rad, -3.15, 3.15);

  t.get("min_observed_points", p.min_observed_points, 2, 4096);
  t.get("d_min_m", p.d_min_m, 0.01, 5.0);
  t.get("l_max_m", p.l_max_m, 0.0, 10.0);
  t.get("end_check_m", p.end_check_m, 0.01, 5.0);
  t.get("min_overlap_m", p.min_overlap_m, 0.0, 10.0);
  t.get("max_candidates", p.max_candidates, 1, 4096);
  t.get("max_associations", p.max_associations, 1, 4);

  t.get("iterations", p.iterations, 1, 100);
  t.get("association_rounds", p.association_rounds, 1, 5);
  t.get("reassociate_m", p.reassociate_m, 0.0, 1.0);
  t.get("reassociate_rad", p.reassociate_rad, 0.0, 1.0);
  t.get("point_gate_m", p.point_gate_m, 0.01, 5.0);
  t.get("point_gate_min_m", p.point_gate_min_m, 0.001, 5.0);
  if (p.point_gate_min_m > p.point_gate_m) t.fail("point_gate_min_m", "must be <= point_gate_m");
  t.get("huber_m", p.huber_m, 0.001, 1.0);
  t.get("use_prior", p.use_prior);
  t.get("point_sigma_m", p.point_sigma_m, 0.001, 1.0);
  t.get("independent_points", p.independent_points, 1.0, 100000.0);
  t.get("young_feature_observations", p.young_feature_observations, 0.0, 1000.0);
  t.get("young_by_part", p.young_by_part);
  t.get("max_points", p.max_points, 10, 4096);
  t.get("min_matches", p.min_matches, 3, 4096);
  t.get("degenerate_eig", p.degenerate_eig, 0.0, 1e6);
  t.get("rotation_scale_m", p.rotation_scale_m, 0.1, 100.0);
  t.get("range_weight_ref_m", p.range_weight_ref_m, 0.0, 100.0);
  t.get("range_weight_min", p.range_weight_min, 0.0, 100.0);
  t.get("range_weight_max", p.range_weight_max, 0.0, 100.0);
  t.get("support_m", p.support_m, 0.001, 1.0);
  t.get("scan_to_scan", p.scan_to_scan);
  t.get("scan_to_scan_capacity", p.scan_to_scan_capacity, 16, 4096);
  t.get("scan_to_scan_cov_scale", p.scan_to_scan_cov_scale, 1e-3, 1e3);
  t.get("recheck_rotation_rad", p.recheck_rotation_rad, 0.0, 3.15);
  t.get("recheck_support_ratio", p.recheck_support_ratio, 0.0, 10.0);
  t.get("max_correction_m", p.max_correction_m, 0.0, 10.0);
  t.get("max_correction_rad", p.max_correction_rad, 0.0, 3.15);
  t.get("end_weight", p.end_weight, 0.0, 100.0);
  t.get("end_gate_m", p.end_gate_m, 0.001, 5.0);
  t.get("end_gate_min_m", p.end_gate_min_m, 0.001, 5.0);
  if (p.end_gate_min_m > p.end_gate_m) t.fail("end_gate_min_m", "must be <= end_gate_m");
  t.get("end_huber_sigmas", p.end_huber_sigmas, 0.1, 100.0);
  t.get("end_scatter", p.end_scatter);

  t.get("noise_trans_per_m", p.noise_trans_per_m, 0.0, 10.0);
  t.get("noise_rot_per_m", p.noise_rot_per_m, 0.0, 10.0);
  t.get("noise_rot_per_rad", p.noise_rot_per_rad, 0.0, 10.0);
  t.get("noise_trans_floor_m", p.noise_trans_floor_m, 0.0, 1.0);
  t.get("noise_rot_floor_rad", p.noise_rot_floor_rad, 0.0, 1.0);

  t.get("calibrate_odometry", p.calibrate_odometry);
  t.get("calibration_forgetting", p.calibration_forgetting, 0.0, 1.0);
  t.get("calibration_regularization", p.calibration_regularization, 0.0, 1e6);
  t.get("calibrate_odometry_scale", p.calibrate_odometry_scale);
  t.get("scale_calibration_forgetting", p.scale_calibration_forgetting, 0.0, 1.0);
  t.get("scale_calibration_regularization_m2", p.scale_calibration_regularization_m2, 0.0, 1e6);
  t.get("scale_calibration_max", p.scale_calibration_max, 0.0, 0.5);
  t.get("scale_calibration_min_info", p.scale_calibration_min_info, 0.0, 1e9);

  t.get("quality_sigma_m", p.quality_sigma_m, 0.001, 1.0);
  t.get("fallback_quality_decay", p.fallback_quality_decay, 0.0, 1.0);

  t.get("min_new_feature_length_m", p.min_new_feature_length_m, 0.0, 100.0);
  t.get("min_new_feature_points", p.min_new_feature_points, 2, 4096);
  t.get("known_point_m", p.known_point_m, 0.0, 5.0);
  t.get("map_inlier_m", p.map_inlier_m, 0.001, 5.0);
  t.get("curve_gain_min", p.curve_gain_min, 0.0, 1.0);
  t.get("reshape_rms_m", p.reshape_rms_m, 0.0, 1.0);
  t.get("reshape_extra_length_m", p.reshape_extra_length_m, 0.0, 100.0);
  t.get("reshape_max_length_m", p.reshape_max_length_m, 0.0, 100.0);
  t.get("merge_angle_rad", p.merge_angle_rad, 0.0, 1.0);
  t.get("merge_offset_m", p.merge_offset_m, 0.0, 5.0);
  t.get("merge_gap_m", p.merge_gap_m, 0.0, 10.0);
  t.get("see_through_m", p.see_through_m, 0.0, 10.0);
  t.get("prune_contradictions", p.prune_contradictions, 1, 1000);
  t.get("recent_capacity", p.recent_capacity, 1, 1 << 20);
  std::int64_t recent_scans = static_cast<std::int64_t>(p.recent_scans);
  t.get("recent_scans", recent_scans, 1, 1 << 30);
  p.recent_scans = static_cast<std::uint64_t>(recent_scans);
  t.get("update_map", p.update_map);
}

}  // namespace splam::host
