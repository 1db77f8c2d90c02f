#pragma once
// From one laser scan to lines and cubic B-spline curves (paper section 3): scan to points,
// Dietmayer clustering, split-and-merge, runs of short non-collinear pieces marked curved,
// LMedS lines with a least-squares refit, cubic B-splines with the paper's LMedS correction,
// end kinds. Pure and allocation-free per scan: all workspaces are allocated by the constructor.
// Each step is a file of its own: extractor_internal.hpp lists them.
#include <cstdint>
#include <memory>

#include "core/features/feature.hpp"
#include "core/features/feature_params.hpp"
#include "core/geometry/pose2.hpp"
#include "core/scan/laser_scan.hpp"

namespace splam::core {

enum class ExtractStatus : std::uint8_t {
  kOk,
  kBadGeometry,   // beam_count 0 or above kMaxBeams, or a zero angle step
  kTooManyFeatures,  // some features were dropped (FeatureSet::dropped says how many)
};

class FeatureExtractor {
 public:
  explicit FeatureExtractor(const FeatureParams& params = {});  // preallocates
  ~FeatureExtractor();
  FeatureExtractor(const FeatureExtractor&) = delete;
  FeatureExtractor& operator=(const FeatureExtractor&) = delete;

  const FeatureParams& params() const { return params_; }

  /// [rt] Scan (sensor frame) to features in the sensor frame at beam 0.
  ExtractStatus extract(const LaserScan& scan, FeatureSet& out);
  /// [rt] As above, with motion-skew correction: motion_during_scan is the sensor's pose at the
  /// last beam expressed in its frame at beam 0 (from odometry); beam i is placed from the pose
  /// interpolated at i / (beam_count - 1), so the points are all in the frame at beam 0.
  ExtractStatus extract(const LaserScan& scan, const Pose2& motion_during_scan, FeatureSet& out);
  /// [rt] As above, for an interlaced scan (geometry.interlace_delay_s): odd_sweep is the sensor's
  /// pose during the odd beams' sweep in its frame during the even beams'; both sweeps are placed
  /// in the frame halfway between (the scan's mean pose, which the scan's time stands for).
  ExtractStatus extract(const LaserScan& scan, const Pose2& motion_during_scan, const Pose2& odd_sweep, FeatureSet& out);

  /// [rt] The later stages only, on points already in out.points / point_beam / point_range_m
  /// (point_count set); beam_count is the scan's, for the field-of-view ends.
  ExtractStatus extract_from_points(int beam_count, std::uint64_t sequence, FeatureSet& out);

  /// Expected range noise at range r (FeatureParams::range_noise_*).
  double sigma_m(double range_m) const;

  struct Workspace;

 private:
  /// [rt] Feature::end_point / end_sigma_m of every feature of out.
  void locate_wall_ends(FeatureSet& out);

  FeatureParams params_;
  std::unique_ptr<Workspace> ws_;
};

}  // namespace splam::core
