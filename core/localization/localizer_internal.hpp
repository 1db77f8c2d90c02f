#pragma once
// Inside Localizer (not for callers): the per-scan workspace, the observations and their
// associations, and the helpers more than one step uses. The steps of localizer.hpp's list:
//   localizer.cpp             the per-scan sequence (run), set-up, records, the accessors
//   prediction.cpp            2. the odometry prediction, its noise; scan-to-scan prediction
//   odometry_calibration.cpp  the odometry's systematic errors learnt from localized scans
//   association.cpp           3-4. crude and fine association (Fig. 5, 6)
//   pose_solve.cpp            5. the robust point-to-curve pose solve, re-association, checks
//   quality.cpp               5. the accepted pose's covariance and quality, the fallback's
//   map_update.cpp            6. features added, refined, extended, reshaped
//   map_merge_prune.cpp       6. duplicates merged, features seen through pruned
#include <algorithm>
#include <array>
#include <cmath>
#include <cstdint>
#include <span>
#include <vector>

#include "core/localization/localizer.hpp"

namespace splam::core {

namespace localization {

inline constexpr int kObsSamples = 64;  // samples of an observed line (map frame)
inline constexpr int kMaxAssoc = 4;

inline Vec2 perp(const Vec2& v) { return {-v.y(), v.x()}; }

// Copies the points within tol of the line through a and b into out; returns how many.
inline int points_near_line(std::span<const Vec2> points, const Vec2& a, const Vec2& b, double tol,
                            std::span<Vec2> out) {
  if ((b - a).norm() < 1e-6) return 0;
  const Vec2 nrm = perp((b - a).normalized());
  int m = 0;
  for (const Vec2& p : points)
    if (std::abs(nrm.dot(p - a)) < tol && static_cast<std::size_t>(m) < out.size()) out[static_cast<std::size_t>(m++)] = p;
  return m;
}

// A new map line keeps the points near its fit (outliers the fit dropped stay out of the map).
inline double new_line_tolerance(const Feature& f) { return std::max(3.0 * f.residual_rms_m, 0.03); }

}  // namespace localization

struct Localizer::Association {
  int slot = -1;
  double score_m = 0.0;  // mean distance of the overlapping observed samples to the map curve
  double overlap_m = 0.0;
  int points = 0;        // points matched to it in the last solve
};

struct Localizer::Observation {
  int feature = 0;
  bool usable = false;
  int sample_count = 0;
  std::array<Vec2, localization::kObsSamples> samples_laser;
  std::array<Vec2, localization::kObsSamples> samples;  // map frame at the current pose
  std::array<Vec2, kMaxControlPoints> ctrl;  // map frame
  int ctrl_count = 0;
  Vec2 lo{0.0, 0.0}, hi{0.0, 0.0};  // bounding box of the samples
  int assoc_count = 0;
  std::array<Association, localization::kMaxAssoc> assoc;
};

struct Localizer::Workspace {
  std::vector<Observation> obs;  // kMaxFeatures
  int obs_count = 0;
  std::vector<int> candidates;
  struct SolverPoint {
    Vec2 p_base;
    double w_range = 1.0;  // sampling-density weight (range_weight_ref_m)
    int obs;
    std::array<int, localization::kMaxAssoc> seg;
    int assoc = -1;  // which association it matched last
  };
  std::vector<SolverPoint> points;
  int point_count = 0;
  struct SolverEnd {  // a located wall end of an associated observation
    Vec2 p_base;
    Vec2 out_base;  // unit, along the wall away from it
    double var_m2;  // its variance along the wall
    int obs;
  };
  std::vector<SolverEnd> ends;  // 2 * kMaxFeatures
  int end_count = 0;
  std::vector<Vec2> map_points;  // scratch: points of one feature in the map frame
  std::vector<Vec2> inliers;
  std::vector<float> beam_range;  // per beam, -1 unknown
  struct Recent {
    int slot;
    std::uint32_t id;
  };
  std::vector<Recent> recent;
  int recent_count = 0;
  std::vector<int> touched;  // slots updated or added this scan
  int touched_count = 0;
  std::vector<ScanRecord> records;
  int record_head = 0, record_count = 0;
  ScanGeometry geometry;
  const LaserScan* scan = nullptr;  // during process() only
  bool have_geometry = false;
  std::uint32_t beam_count = 0;
};

}  // namespace splam::core
