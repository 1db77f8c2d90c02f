// [features]: the feature extractor's thresholds (core/features/feature_params.hpp), each key
// named as the field, with its unit in the name. All keys optional.
#include "core/features/feature_params.hpp"
#include "firmware_host/config/config.hpp"

namespace splam::host {

void read_section(TableReader& t, core::FeatureParams& p) {
  t.get("min_range_m", p.min_range_m, 0.0, 10.0);
  t.get("max_range_m", p.max_range_m, 0.1, 100.0);
  if (p.max_range_m <= p.min_range_m) t.fail("max_range_m", "must be above min_range_m");
  t.get("range_noise_fraction", p.range_noise_fraction, 0.0, 0.2);
  t.get("range_noise_min_m", p.range_noise_min_m, 0.0001, 0.5);
  t.get("cluster_c0_m", p.cluster_c0_m, 0.0, 5.0);
  t.get("cluster_max_gap_beams", p.cluster_max_gap_beams, 0, 1000);
  t.get("min_points", p.min_points, 2, 1000);
  t.get("split_threshold_m", p.split_threshold_m, 0.001, 2.0);
  t.get("split_noise_sigmas", p.split_noise_sigmas, 0.0, 20.0);
  t.get("merge_threshold_m", p.merge_threshold_m, 0.0, 1.0);
  t.get("merge_noise_sigmas", p.merge_noise_sigmas, 0.0, 20.0);
  t.get("small_piece_max_rms_sigmas", p.small_piece_max_rms_sigmas, 0.0, 20.0);
  t.get("refill_max_rms_sigmas", p.refill_max_rms_sigmas, 0.0, 20.0);
  t.get("refill_max_points", p.refill_max_points, 2, 4096);
  t.get("curve_min_segment_m", p.curve_min_segment_m, 0.01, 20.0);
  t.get("curve_min_run", p.curve_min_run, 1, 100);
  t.get("curve_max_junction_turn_rad", p.curve_max_junction_turn_rad, 0.0, 3.2);
  t.get("curve_max_jump_sigmas", p.curve_max_jump_sigmas, 0.0, 100.0);
  t.get("curve_max_jump_m", p.curve_max_jump_m, 0.0, 5.0);
  t.get("curve_max_jump_spacings", p.curve_max_jump_spacings, 0.0, 100.0);
  t.get("curve_t_min", p.curve_t_min, 0.0, 1000.0);
  t.get("curve_min_sagitta_m", p.curve_min_sagitta_m, 0.0, 5.0);
  t.get("curve_t_weak", p.curve_t_weak, 0.0, 1000.0);
  t.get("curve_min_sagitta_weak_m", p.curve_min_sagitta_weak_m, 0.0, 5.0);
  t.get("curve_vs_lines_rms_ratio", p.curve_vs_lines_rms_ratio, 0.1, 10.0);
  t.get("curve_max_length_ratio", p.curve_max_length_ratio, 1.0, 10.0);
  t.get("curve_max_rms_sigmas", p.curve_max_rms_sigmas, 0.1, 100.0);
  t.get("curve_target_rms_sigmas", p.curve_target_rms_sigmas, 0.1, 100.0);
  t.get("curve_fit_max_points", p.curve_fit_max_points, 16, 2048);
  t.get("curve_lmeds_iterations", p.curve_lmeds_iterations, 0, 20);
  t.get("curve_lmeds_clamp_sigmas", p.curve_lmeds_clamp_sigmas, 0.5, 20.0);
  t.get("curve_min_points_per_control", p.curve_min_points_per_control, 2, 100);
  t.get("lmeds_confidence", p.lmeds_confidence, 0.5, 0.999999);
  t.get("lmeds_outlier_fraction", p.lmeds_outlier_fraction, 0.0, 0.9);
  t.get("lmeds_inlier_sigmas", p.lmeds_inlier_sigmas, 0.5, 20.0);
  t.get("lmeds_trigger_sigmas", p.lmeds_trigger_sigmas, 0.0, 100.0);
  t.get("lmeds_seed", p.lmeds_seed);
  t.get("feature_max_rms_m", p.feature_max_rms_m, 0.001, 5.0);
  t.get("feature_max_rms_sigmas", p.feature_max_rms_sigmas, 0.0, 100.0);
  t.get("end_occlusion_margin_m", p.end_occlusion_margin_m, 0.0, 10.0);
  t.get("end_search_beams", p.end_search_beams, 1, 100);
  t.get("wall_end_margin_m", p.wall_end_margin_m, 0.0, 10.0);
  t.get("wall_end_max_gap_m", p.wall_end_max_gap_m, 0.001, 10.0);
  t.get("wall_end_min_sin", p.wall_end_min_sin, 0.0, 1.0);
  t.get("wall_end_sigma_floor_m", p.wall_end_sigma_floor_m, 0.0001, 1.0);
  t.get("wall_end_fit_sigma", p.wall_end_fit_sigma);
  t.get("wall_end_curve_points", p.wall_end_curve_points, 2, 4096);
  t.get("wall_end_min_length_m", p.wall_end_min_length_m, 0.0, 100.0);
  t.get("wall_end_min_radius_m", p.wall_end_min_radius_m, 0.0, 1e6);
  t.get("corner_min_angle_rad", p.corner_min_angle_rad, 0.0, 1.58);
  t.get("corner_max_offset_m", p.corner_max_offset_m, 0.0, 10.0);
}

}  // namespace splam::host
