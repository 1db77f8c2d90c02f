#pragma once
// Every threshold of the feature extractor, with its unit in its name. Defaults are for the
// URG-04LX (0.3516 deg step, range noise about 1% of the range) and hold for the CARMEN lasers.
#include <cstdint>

namespace splam::core {

struct FeatureParams {
  // --- scan to points
  double min_range_m = 0.02;  // below: a sensor code, never a distance
  double max_range_m = 8.0;   // beams beyond are not used for features (noise grows with range)
  /// Expected range noise, sigma(r) = max(range_noise_min_m, range_noise_fraction * r); the
  /// split, merge, inlier and curvature tests scale with it.
  double range_noise_fraction = 0.01;
  double range_noise_min_m = 0.01;

  // --- first segmentation: Dietmayer, break when |p_a p_b| > C0 + C1 * min(r_a, r_b)
  /// C1 = sqrt(2 (1 - cos dphi)) comes from the actual angle between the two beams. C0: a wall at
  /// 70 deg incidence and 4 m has points 4 m * 0.00614 / cos(70 deg) = 0.072 m apart; with 1%
  /// range noise (sigma 0.04 m each, 0.057 m on the difference) 0.072 + 4 * 0.057 = 0.30 m keeps
  /// it in one cluster (C1 * r adds only 0.025 m there). Clusters are cut again by split-and-merge.
  double cluster_c0_m = 0.30;
  /// More beams than this without a point between two points also starts a new cluster: C1 from
  /// a wide angle would join points metres apart at range.
  int cluster_max_gap_beams = 3;
  int min_points = 6;  // a cluster or feature with fewer points is dropped

  // --- second segmentation: split-and-merge (Pavlidis and Horowitz)
  /// A piece is split at its farthest point from the chord when that distance exceeds
  /// split_threshold_m + split_noise_sigmas * sigma(range of that point).
  double split_threshold_m = 0.03;
  double split_noise_sigmas = 3.0;
  /// Adjacent pieces merge when their union's line fits within RMS
  /// merge_threshold_m + merge_noise_sigmas * sigma(mean range).
  double merge_threshold_m = 0.005;
  double merge_noise_sigmas = 1.3;
  /// A piece with fewer than min_points points (a corner beam, a beam between two splits) joins
  /// the adjacent piece whose union's line fits best, when that fits within RMS
  /// small_piece_max_rms_sigmas * sigma (mean range) and the feature cap; 0 disables.
  double small_piece_max_rms_sigmas = 0.0;
  /// Points of a cluster that no feature took (pieces too small, over the cap, without enough
  /// LMedS inliers) are covered anew, by dynamic programming (most points, then fewest lines),
  /// with lines of min_points to refill_max_points points, each within RMS
  /// min(feature cap, refill_max_rms_sigmas * sigma); such a line may take up to min_points - 1
  /// points of the feature beside it (a corner beam lies on both walls). 0 disables.
  double refill_max_rms_sigmas = 0.0;
  int refill_max_points = 64;

  // --- lines and curves
  /// D_min: pieces shorter than this (chord length) are curve candidates; a run of at least
  /// curve_min_run such non-collinear pieces becomes one curve (the paper's lambda_min).
  double curve_min_segment_m = 0.5;
  int curve_min_run = 2;
  /// Pieces form a run (a curve candidate) across junctions between two pieces shorter than
  /// D_min, a short piece and a bent long one, or two long ones (one bent, neither straight)
  /// where the direction turns by less than curve_max_junction_turn_rad;
  /// a jump between the pieces' end points of more than curve_max_jump_sigmas * sigma (and
  /// curve_max_jump_m at least) breaks the run. Corners of walls (60 deg or more) stay apart.
  double curve_max_junction_turn_rad = 1.0472;  // 60 deg
  double curve_max_jump_sigmas = 5.0;
  double curve_max_jump_m = 0.08;
  double curve_max_jump_spacings = 3.0;  // times the point spacing on either side
  /// A run of long pieces only is a curve candidate when a parabola over the whole run in its
  /// line frame has a sagitta of at least curve_min_sagitta_m and curve_t_min standard errors
  /// (real walls are not perfectly flat; this keeps them lines). A long piece whose sagitta is
  /// below curve_min_sagitta_m, measured to better than half of it, is straight: never in a curve.
  double curve_t_min = 6.0;
  double curve_min_sagitta_m = 0.015;
  /// A long piece joins a run only when it bends itself, by this weaker test.
  double curve_t_weak = 2.5;
  double curve_min_sagitta_weak_m = 0.01;
  /// A run becomes a curve only if the curve fits no worse than its line pieces (RMS ratio), and
  /// its length is at most curve_max_length_ratio times the length of the points' path (no loops).
  double curve_vs_lines_rms_ratio = 1.05;
  double curve_max_length_ratio = 1.3;
  /// A curve whose fit is worse than curve_max_rms_sigmas * sigma falls back to its line pieces.
  double curve_max_rms_sigmas = 2.0;
  double curve_target_rms_sigmas = 1.2;
  int curve_fit_max_points = 80;   // longer runs are fitted to every k-th point (speed)  // control points are added while the RMS is above
  int curve_lmeds_iterations = 2;      // LMedS correction passes on curves
  double curve_lmeds_clamp_sigmas = 2.5;  // residuals beyond this robust sigma are pulled in

  // --- LMedS lines (random sampling, Rousseeuw): draws for confidence P at outlier fraction e
  /// are ceil(log(1 - P) / log(1 - (1 - e)^2)) = 17 at P 0.99, e 0.5.
  double lmeds_confidence = 0.99;
  double lmeds_outlier_fraction = 0.5;
  double lmeds_inlier_sigmas = 2.5;  // inliers within this many robust sigmas
  /// LMedS runs only when the least-squares line shows outliers: a residual above
  /// lmeds_trigger_sigmas * sigma(range). Clean pieces keep the least-squares line.
  double lmeds_trigger_sigmas = 3.5;
  std::uint64_t lmeds_seed = 0x5eed5eedULL;  // mixed with the scan's sequence number

  /// A feature whose points fit worse than max(feature_max_rms_m, feature_max_rms_sigmas *
  /// sigma(mean range)) RMS is dropped: a wrong segmentation, of no use to localization.
  double feature_max_rms_m = 0.03;
  double feature_max_rms_sigmas = 2.5;
  /// Points per control point of a curve (a cubic needs 4 control points, so 4x this points).
  int curve_min_points_per_control = 5;

  // --- end kinds
  /// The nearest valid beam beyond an end (within end_search_beams) nearer by more than this
  /// marks an occlusion; no valid beam there (no return, out of range) marks the field of view.
  double end_occlusion_margin_m = 0.10;
  int end_search_beams = 3;
  /// Located wall ends (Feature::end_point): an end the next beam sees past by more than
  /// max(this, 3 sigma) beyond the wall's tangent line; the gap between the two beams' cuts of
  /// that line at most wall_end_max_gap_m; beams within asin(wall_end_min_sin) of the wall's
  /// direction (grazing, a column's silhouette) locate nothing. The standard deviation is that of
  /// a uniform error over the gap, floored at wall_end_sigma_floor_m.
  double wall_end_margin_m = 0.05;
  double wall_end_max_gap_m = 0.25;
  double wall_end_min_sin = 0.3;
  double wall_end_sigma_floor_m = 0.01;
  /// The sigma also counts how well the wall's end is fitted (its offset off the wall, from the
  /// range noise and the points behind it, moved along the wall by the view's incidence or the
  /// corner's angle); a curve's end counts only its last wall_end_curve_points points.
  bool wall_end_fit_sigma = true;
  int wall_end_curve_points = 20;
  /// Only features this long, and curves no tighter than this radius (through their ends and
  /// middle), locate their ends: a column's ends are silhouettes that move with the viewpoint.
  double wall_end_min_length_m = 0.5;
  double wall_end_min_radius_m = 1.0;
  /// A corner: the neighbouring feature's end is the next point beyond, their directions differ
  /// by at least corner_min_angle_rad and their tangent lines cross within corner_max_offset_m of
  /// both ends.
  double corner_min_angle_rad = 0.5;
  double corner_max_offset_m = 0.15;
};

}  // namespace splam::core
