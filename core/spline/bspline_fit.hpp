#pragma once
// Least-squares B-spline fit to an ordered run of points (Piegl and Tiller, ch. 9): chord-length
// parameters, knots by averaging, normal equations solved by Cholesky, then a few parameter
// corrections (each point re-projected onto the curve) so noisy chord lengths do not bend it.
// Everything lives in a caller-owned workspace: no heap allocation.
#include <array>
#include <numbers>
#include <span>

#include "core/spline/bspline.hpp"

namespace splam::core {

/// Most points one fit takes (a full scan, or an extension's samples plus new points).
inline constexpr int kMaxFitPoints = 2048;

struct BSplineFitParams {
  int degree = 3;
  /// Turning of the tangent one span may take. A C2 cubic with knots by arc length deviates from
  /// a circle by about theta^4 r / 384 per span of theta: 22.5 deg keeps r = 3 m within 0.2 mm.
  double max_turn_per_span_rad = std::numbers::pi / 8.0;
  /// Fewest points per control point: more control points than this follow the noise.
  int min_points_per_control = 4;
  int max_control_points = kMaxControlPoints;
  /// A run whose total-least-squares line fits within this RMS comes out as a degree-1 line
  /// (a spline of a straight run must be straight). 0 disables.
  double straight_rms_m = 0.0;
  /// Control points are added (up to the caps) while the fit's RMS is above this. 0 disables.
  /// The default suits exact data; the feature extractor sets it from the range noise.
  double target_rms_m = 1e-4;
  /// Chord lengths over a running mean of 2 h + 1 points (h this) for the first parameters: with
  /// range noise above the point spacing (a scan at range) raw chord lengths are mostly noise.
  /// 0 for exact data.
  int param_smoothing_half_window = 0;
  /// Passes of parameter correction after the first solve.
  int parameter_corrections = 2;
  /// Chords used to measure the bending of the run are at least this long (noise immunity).
  double bend_chord_min_m = 0.10;
  /// extend(): the old part is sampled at this step and weighted so it stays put.
  double extend_sample_step_m = 0.01;
  double extend_old_weight = 20.0;
};

struct BSplineFitWorkspace {
  std::array<double, kMaxFitPoints> u{};       // parameter per point
  std::array<double, kMaxFitPoints> weight{};  // weight per point
  std::array<Vec2, kMaxFitPoints> points{};    // scratch points (extension)
};

struct BSplineFitResult {
  bool ok = false;
  double rms_m = 0.0;      // RMS distance of the points to the curve (at their parameters)
  double max_m = 0.0;      // largest such distance
};

/// Best line through points in the total-least-squares sense (centroid and principal direction).
struct LineFit {
  Vec2 centroid = Vec2::Zero();
  Vec2 direction = Vec2::UnitX();  // unit
  double rms_m = 0.0;
  bool ok = false;
};
/// [rt] Weighted (weights may be empty: all 1) total-least-squares line.
LineFit fit_line_tls(std::span<const Vec2> points, std::span<const double> weights = {});

/// [rt] Normalised chord-length parameters in [0, 1] over the points smoothed by a running mean
/// of 2 half_window + 1 points (0: the raw chord lengths).
void chord_length_params(std::span<const Vec2> points, std::span<double> u, int half_window);

/// [rt] Total turning of the run's tangent over chords of at least params.bend_chord_min_m.
double run_bending_rad(std::span<const Vec2> points, const BSplineFitParams& params);

/// [rt] Fits `out` to the ordered points; control-point count from the point count and the
/// bending, raised while above target_rms_m; a straight run gives a line. weights may be empty.
BSplineFitResult fit_bspline(std::span<const Vec2> points, const BSplineFitParams& params,
                             BSplineFitWorkspace& ws, BSpline2& out,
                             std::span<const double> weights = {});

/// [rt] The fit with a given degree and control-point count; ws.u must hold the points'
/// parameters in [0, 1] (increasing) unless init_params is true (chord length then). Interior
/// knots average the parameters (every span gets points), or with knots_uniform are evenly
/// spaced in the parameter (for unevenly dense points, as when extending).
BSplineFitResult fit_bspline_fixed(std::span<const Vec2> points, int degree, int control_count,
                                   int parameter_corrections, bool init_params,
                                   BSplineFitWorkspace& ws, BSpline2& out,
                                   std::span<const double> weights = {}, bool knots_uniform = false);

}  // namespace splam::core
