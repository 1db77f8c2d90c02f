#pragma once
// Inside FeatureExtractor (not for callers): the workspace and one extraction pass over a scan's
// points. extract_from_points() runs the pass's steps in the paper's order, each in its own file:
//   clustering.cpp   first segmentation, Dietmayer clusters
//   split_merge.cpp  second segmentation, split-and-merge and small pieces joined
//   curve_runs.cpp   which pieces bend, and which junctions can lie inside one curve
//   fitting.cpp      LMedS lines and cubic B-spline curves over the runs of pieces
//   refill.cpp       a cluster's points no feature took, covered anew by lines
//   ends.cpp         end kinds and located wall ends
// A pass lives on the stack for one call and holds only references and counters: the buffers
// are the Workspace's, allocated once by the extractor's constructor.
#include <algorithm>
#include <array>
#include <cmath>
#include <cstdint>

#include "core/features/feature_extractor.hpp"
#include "core/spline/bspline_fit.hpp"

namespace splam::core {

namespace extraction {

inline constexpr int kMaxPieces = static_cast<int>(kMaxBeams);

struct Piece {
  int b = 0;  // first and last point index (inclusive)
  int e = 0;
  bool is_long = false;      // chord at least D_min
  bool link_next = false;    // the junction to the next piece can be inside a curve
  bool straight = false;     // long and measurably straight
  bool bent = false;         // long and (weakly) significantly curved
  Vec2 dir = Vec2::UnitX();  // least-squares direction, from b towards e
};

struct Moments {  // prefix sums for O(1) least-squares lines over any point range
  double n = 0, x = 0, y = 0, xx = 0, yy = 0, xy = 0;
  double s2 = 0;  // sum of sigma(range)^2
};

struct Refill {  // best cover of the first k points of a leftover run (refill_leftovers)
  int covered = 0;
  int lines = 0;
  int from = -1;  // start (from the run's first point) of the line ending before k; -1: point k - 1 left out
};

/// The bending of a run of points: a parabola in its line frame; its sagitta over the run and
/// the standard error of that sagitta.
struct Bend {
  double sagitta_m = 0.0;
  double se_m = 1e9;
};

/// Expected range noise at range r (FeatureParams::range_noise_*); FeatureExtractor::sigma_m.
inline double range_sigma(const FeatureParams& p, double range_m) {
  return std::max(p.range_noise_min_m, p.range_noise_fraction * range_m);
}

}  // namespace extraction

struct FeatureExtractor::Workspace {
  std::array<extraction::Moments, kMaxBeams + 1> prefix{};
  std::array<int, kMaxBeams> beam_point{};  // point index of each beam, -1 when none
  std::array<std::uint8_t, kMaxBeams> beam_known{};  // 1 when the beam had a point
  std::array<std::array<int, 2>, kMaxBeams> clusters{};  // first and last point of each cluster
  std::array<extraction::Piece, extraction::kMaxPieces> pieces{};
  std::array<std::array<int, 2>, extraction::kMaxPieces> stack{};
  std::array<double, kMaxBeams> scratch{};
  std::array<std::uint8_t, kMaxBeams> inlier{};
  std::array<Vec2, kMaxBeams> moved{};  // curve points after the LMedS correction
  std::array<Vec2, kMaxBeams> dec{};    // the points a curve is fitted to (every stride-th)
  std::array<int, kMaxBeams> dec_index{};
  std::array<Feature, 8> curve_parts{};  // the parts of a split curve before they are kept
  std::array<extraction::Refill, kMaxBeams + 1> refill{};
  std::array<std::array<int, 2>, kMaxBeams> refill_lines{};
  BSplineFitWorkspace fit;
  std::array<int, kMaxBeams> end_owner{};  // 2 * feature + side of the feature ending at a point
  // Set by extract() for locate_wall_ends (extract_from_points alone has no beam geometry):
  std::array<std::uint8_t, kMaxBeams> beam_free{};  // 1: the beam saw nothing within free_range_m
  bool have_rays = false;
  double angle_min_rad = 0.0, angle_step_rad = 0.0, free_range_m = 0.0;
  int beam_count = 0;
};

namespace extraction {

/// One extract_from_points() call: the steps, and the state they share (the random stream of
/// LMedS, the status, where the current cluster's leftover points start).
class ExtractionPass {
 public:
  using Workspace = FeatureExtractor::Workspace;

  ExtractionPass(const FeatureParams& params, Workspace& w, FeatureSet& out, int beam_count, std::uint64_t sequence)
      : params_(params),
        w_(w),
        out_(out),
        pts_(out.points.data()),
        beam_count_(beam_count),
        rng_(params.lmeds_seed ^ (sequence * 0x9E3779B97F4A7C15ULL + 0x632BE59BD9B4E019ULL)) {}

  ExtractStatus status() const { return status_; }

  // feature_extractor.cpp
  /// Each beam's point, and the prefix sums line_of() and mean_sigma() read.
  void index_points();
  // clustering.cpp
  /// The Dietmayer clusters of min_points or more into w.clusters; returns how many.
  int find_clusters();
  // split_merge.cpp
  /// Split cluster b..e at the farthest points into w.pieces, in order; returns how many.
  int split(int b, int e);
  /// Adjacent nearly collinear pieces merged; returns how many pieces are left.
  int merge(int npieces);
  /// Pieces below min_points joined to the neighbour that fits best; returns how many are left.
  int absorb_small_pieces(int npieces);
  // curve_runs.cpp
  /// Each piece's length class, straightness, bending and direction.
  void classify_pieces(int npieces);
  /// Piece::link_next: which junctions can lie inside one curve.
  void link_pieces(int npieces);
  // fitting.cpp
  /// The current cluster starts at point b (its leftover points are tracked from there).
  void begin_cluster(int b) { leftover_from_ = cluster_first_ = b; }
  /// Lines, and runs of linked pieces as curves, kept in beam order.
  void emit_runs(int npieces);
  /// The cluster b..e ends: its last leftover points are covered anew.
  void end_cluster(int b, int e) { refill_leftovers(leftover_from_, e, b, e); }

 private:
  double range_of(int k) const { return static_cast<double>(out_.point_range_m[k]); }
  double sigma_m(double range_m) const { return range_sigma(params_, range_m); }
  // Least-squares (total) line of points b..e from the prefix sums: rms, centroid, direction.
  double line_of(int b, int e, Vec2* c_out, Vec2* d_out) const {
    const Moments& A = w_.prefix[e + 1];
    const Moments& B = w_.prefix[b];
    const double n = A.n - B.n;
    const double cx = (A.x - B.x) / n, cy = (A.y - B.y) / n;
    const double sxx = (A.xx - B.xx) - n * cx * cx;
    const double syy = (A.yy - B.yy) - n * cy * cy;
    const double sxy = (A.xy - B.xy) - n * cx * cy;
    const double half = 0.5 * (sxx + syy);
    const double rad = std::sqrt(0.25 * (sxx - syy) * (sxx - syy) + sxy * sxy);
    if (c_out) *c_out = Vec2(cx, cy);
    if (d_out) {
      const double th = 0.5 * std::atan2(2.0 * sxy, sxx - syy);
      *d_out = Vec2(std::cos(th), std::sin(th));
    }
    return std::sqrt(std::max(0.0, half - rad) / n);
  }
  double mean_sigma(int b, int e) const {
    return std::sqrt(std::max(0.0, w_.prefix[e + 1].s2 - w_.prefix[b].s2) / (e - b + 1));
  }
  double max_rms(double sig) const {
    return std::max(params_.feature_max_rms_m, params_.feature_max_rms_sigmas * sig);
  }

  // curve_runs.cpp
  Bend run_bend(int b, int e) const;
  bool run_curved(int b, int e) const;
  bool run_bent(int b, int e) const;
  bool run_straight(int b, int e) const;
  // fitting.cpp
  double run_path_length(int b, int e) const;
  void push_feature(const Feature& f);
  bool make_line(int b, int e, Feature& f);
  void keep(const Feature& f);
  void emit_line(int b, int e);
  bool fit_curve_range(int b, int e, int piece_first, int piece_last, Feature& f, bool& wants_split, bool may_split);
  bool emit_curve(int piece_first, int piece_last);
  // refill.cpp
  void refill_leftovers(int b, int e, int lo, int hi);
  // ends.cpp
  EndKind end_kind(int point_index, int dir) const;

  const FeatureParams& params_;
  Workspace& w_;
  FeatureSet& out_;
  const Vec2* pts_;
  int beam_count_;
  std::uint64_t rng_;
  ExtractStatus status_ = ExtractStatus::kOk;
  int leftover_from_ = 0, cluster_first_ = 0;  // the current cluster's first untaken point, first point
};

}  // namespace extraction

}  // namespace splam::core
