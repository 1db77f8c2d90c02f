#pragma once
// How well the localizer will hold the robot's pose at a place it has not been: the expected
// information of the pose solve there (paper: "integrated exploration"). Beams are cast (thinned)
// from the pose against the current feature map; every expected hit adds the point-to-curve
// normal matrix the localizer builds (x, y and the heading scaled by rotation_scale_m), every
// wall-end mark in view adds its along-the-wall information; the weakest eigenvalue, in the
// localizer's effective points, says how weak the weakest direction will be against its
// degenerate_eig.
//
// Allocated at construction; gather() and evaluate() do not allocate (a map larger than the
// buffers is cut, counted in truncated()).
#include <Eigen/Core>
#include <cstdint>
#include <span>
#include <vector>

#include "core/geometry/pose2.hpp"
#include "core/map/feature_map.hpp"
#include "core/planner/planner_params.hpp"

namespace splam::core {

struct LocalizabilityEval {
  double weakest = 0.0;        // smallest eigenvalue of the expected normal matrix (effective points)
  int hits = 0;                // cast beams with an expected hit
  Eigen::Matrix3d information = Eigen::Matrix3d::Zero();
};

class LocalizabilityModel {
 public:
  explicit LocalizabilityModel(const PlannerParams& params, int max_segments = 20000, int max_marks = 2000);

  /// Collects the map's segments and wall-end marks within radius_m of center (a neighbourhood
  /// the poses evaluated next lie in, plus the laser's range).
  void gather(const FeatureMap& map, const Vec2& center, double radius_m);
  /// The expected information at T_map_base, the laser's field of view round its heading.
  /// hit_range_m (optional, score_beams long) receives each beam's expected range (laser_range_m
  /// where nothing is hit); beam k points at heading - fov/2 + fov (k + 0.5) / score_beams.
  LocalizabilityEval evaluate(const Pose2& T_map_base, std::span<float> hit_range_m = {}) const;
  /// The score in [0, 1] of an evaluation: 1 when the weakest direction holds loc_good_factor times
  /// degenerate_eig, falling linearly to 0.
  double score(const LocalizabilityEval& e) const;
  double beam_angle(const Pose2& T_map_base, int k) const;

  int segment_count() const { return n_segments_; }
  std::uint64_t truncated() const { return truncated_; }
  static constexpr double kLaserRange_m = 5.6;

 private:
  struct Segment {
    Vec2 a, b, n;  // ends and unit normal
  };
  struct Mark {
    Vec2 p, out;
    double var_m2;
  };
  PlannerParams params_;
  std::vector<Segment> segments_;
  std::vector<Mark> marks_;
  int n_segments_ = 0, n_marks_ = 0;
  std::uint64_t truncated_ = 0;
  mutable std::vector<float> range_;   // per beam, nearest hit
  mutable std::vector<std::int32_t> seg_of_;  // per beam, the segment hit
};

}  // namespace splam::core
