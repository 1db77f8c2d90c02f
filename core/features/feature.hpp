#pragma once
// What the extractor hands to association and mapping: the features of one scan, in the sensor
// frame, each a line (degree-1 spline, two control points) or a cubic B-spline curve, with the
// points they were fitted to. Fixed capacity: a FeatureSet is a plain value (about 250 kB; keep
// it in a member or on the heap once, not on a small stack).
#include <array>
#include <cstdint>
#include <span>

#include "core/scan/laser_scan.hpp"
#include "core/spline/bspline.hpp"

namespace splam::core {

enum class FeatureKind : std::uint8_t { kLine, kCurve };

/// How a feature's end came about; association needs it (only a wall end is a true end).
enum class EndKind : std::uint8_t {
  kWallEnd,      // the wall really ends there (a corner, or something farther is seen beyond it)
  kOcclusion,    // the beam beyond the end hits something nearer: the wall may go on behind it
  kFieldOfView,  // the first or last beam of the scan, or beyond it nothing in range
};

struct Feature {
  FeatureKind kind = FeatureKind::kLine;
  BSpline2 curve;           // sensor frame; runs from the first_beam end to the last_beam end
  int first_beam = 0;       // scan beam indices of the first and last point used
  int last_beam = 0;
  int first_point = 0;      // indices into FeatureSet::points of the same points
  int last_point = 0;
  int point_count = 0;      // inliers the fit used (outliers between first and last are dropped)
  double residual_rms_m = 0.0;  // RMS distance of the inliers to the curve
  double length_m = 0.0;
  EndKind end_kind[2] = {EndKind::kWallEnd, EndKind::kWallEnd};  // [0] first_beam end, [1] last
  // Where the wall really ends, located (sensor frame), for the ends that are: a corner with the
  // neighbouring feature (the two lines' intersection), or an end the next beam sees past (the
  // wall end lies between the last beam on the wall and the first past it: their midpoint on the
  // wall's tangent line). end_sigma_m is its standard deviation along the wall; 0: not located
  // (an occlusion, the field of view, a grazing view or a wide gap).
  std::array<Vec2, 2> end_point{Vec2::Zero(), Vec2::Zero()};
  std::array<float, 2> end_sigma_m{0.0f, 0.0f};
};

/// [rt] A feature's end (side 0: the first_beam end, 1: the last) and its unit tangent there,
/// pointing out of the feature.
void feature_end(const Feature& f, int side, Vec2& end, Vec2& tangent_out);

inline constexpr int kMaxFeatures = 256;

struct FeatureSet {
  std::array<Feature, kMaxFeatures> items;
  int count = 0;
  /// The scan's valid points in the sensor frame (after motion-skew correction), in beam order.
  std::array<Vec2, kMaxBeams> points;
  std::array<std::int16_t, kMaxBeams> point_beam{};  // beam index of each point
  std::array<float, kMaxBeams> point_range_m{};      // measured range of each point
  int point_count = 0;
  std::int64_t stamp_ns = 0;  // the scan's stamp (time of beam 0, the frame of the points)
  /// Features dropped for lack of room (kMaxFeatures); 0 in practice.
  int dropped = 0;

  std::span<const Feature> features() const { return {items.data(), static_cast<std::size_t>(count)}; }
};

}  // namespace splam::core
