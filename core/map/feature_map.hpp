#pragma once
// The feature map: a fixed-capacity store of line and curve features in the map frame, with a
// hashed uniform grid over the cells each feature passes through, so that finding the features
// near an observation costs the same with 100 features as with 20 000.
//
// Each feature keeps two shapes: its B-spline (`curve`, for export and for the paper's
// control-point test) and a dense polyline of the same curve (`polyline()`: a line's two ends, a
// curve's vertices every few centimetres) on which the per-point closest-point queries of the
// localizer run: a closest point on a polyline costs a few segment tests and cannot diverge,
// and the chord error at 5 cm spacing is under a millimetre for the radii seen indoors.
//
// Lines are refined by accumulating the first and second moments of every inlier point ever
// assigned to them (the least-squares line of all observations: weighted averaging with weights
// = point counts, capped so the map can still follow); their extent only grows (extension keeps
// the old part). Curves are refined by moving each vertex toward the observation by
// 1/(observations of that vertex + 1), and extended by appending the observed part that runs past an end, up to
// the vertex budget (never by thinning the old vertices); what is left over is the caller's to map
// as a new curve.
//
// Everything is allocated at construction; no member allocates afterwards. A full map (all
// slots, curve blocks or grid nodes in use) refuses new features and counts them.
#include <array>
#include <cmath>
#include <cstddef>
#include <cstdint>
#include <span>
#include <vector>

#include "core/geometry/pose2.hpp"
#include "core/spline/bspline.hpp"

namespace splam::core {

struct MapParams {
  int capacity = 20000;               // features
  double grid_cell_m = 1.0;           // side of a spatial-index cell
  int grid_nodes_per_feature = 24;    // index pool = capacity * this (cell entries)
  int curve_capacity = 4000;          // curves (polyline blocks) among the features
  int curve_vertices = 128;           // vertices per curve polyline (6.35 m at the 5 cm step)
  double curve_vertex_step_m = 0.05;  // target vertex spacing of a curve polyline
  double line_weight_cap = 3000.0;    // accumulated point weight of a line (older data fades)
  double end_mark_tolerance_m = 0.2;  // a wall-end mark stays while the feature ends this close to it
  double end_mark_observations_cap = 50.0;  // a mark averages about this many observations (older fade)
};

enum class MapFeatureKind : std::uint8_t { kLine, kCurve };

/// Moments of the points a line was estimated from (weighted, centred).
struct LineMoments {
  double weight = 0.0;
  Vec2 mean{0.0, 0.0};
  double sxx = 0.0, sxy = 0.0, syy = 0.0;  // centred second moments (sums)
};

/// Where a feature's wall really ends (a corner, a door jamb), averaged over the observations
/// that located it; the pose solve holds observed wall ends to it along the wall.
struct EndMark {
  Vec2 p{0.0, 0.0};      // map frame
  Vec2 out{1.0, 0.0};    // unit: along the wall, away from it
  double weight = 0.0;   // sum of 1/sigma^2 of the observations (0: no mark)
  int observations = 0;
  // The observations' scatter along the wall in their own sigmas: sum of w (a - mean)^2 and the
  // number of observations it covers (both fade with the weight cap). An end seen where it really
  // is scatters by its sigmas; one that moves with the viewpoint (a wall end hidden behind another
  // wall's corner) scatters far more and is trusted that much less.
  double scatter = 0.0;
  double scatter_n = 0.0;
  /// The variance of the mark's position along the wall (m^2): 1 / weight, scaled up by the
  /// scatter where it exceeds what the observations' sigmas explain.
  double variance_m2() const {
    const double dof = scatter_n - 1.0;
    const double f = dof > 0.0 ? std::max(1.0, scatter / dof) : 1.0;
    return weight > 0.0 ? f / weight : 0.0;
  }
};

struct MapFeature {
  std::uint32_t id = 0;  // unique over the map's life (slots are reused, ids are not)
  MapFeatureKind kind = MapFeatureKind::kLine;
  bool alive = false;
  BSpline2 curve;               // map frame; a line is degree 1 with its two ends
  double length_m = 0.0;
  int observations = 0;         // scans that saw it (creation counts as one)
  double uncertainty_m = 0.0;   // rms distance of its points to it / sqrt(observations)
  std::uint64_t first_scan = 0, last_scan = 0;
  int contradictions = 0;       // scans that saw through it
  Vec2 bb_min{0.0, 0.0}, bb_max{0.0, 0.0};

  // Line model (kind == kLine).
  LineMoments moments;
  std::array<Vec2, 2> ends{Vec2::Zero(), Vec2::Zero()};
  // Curve model (kind == kCurve): vertices in the map's curve pool.
  int block = -1;
  int vertex_count = 0;
  double residual_sum_sq = 0.0;  // of all points assigned to it
  double residual_count = 0.0;
  // At most one mark per end (lines and open curves have two).
  std::array<EndMark, 2> marks{};
};

/// A closest point on a feature's polyline.
struct FeatureClosest {
  Vec2 point{0.0, 0.0};
  Vec2 normal{0.0, 0.0};   // unit, left of the polyline's direction
  double s_m = 0.0;        // arc length from the polyline's start
  double distance_m = 0.0;
  int segment = 0;         // polyline segment (hint for the next query)
  std::int8_t at_end = 0;  // 0 interior, -1 clamped to the start, +1 clamped to the end
};

/// The closest point of a polyline (at least two vertices) to p; segment_hint >= 0 searches
/// locally from that segment (points tracked across iterations), < 0 searches all segments.
FeatureClosest closest_on_polyline(std::span<const Vec2> poly, const Vec2& p, int segment_hint = -1);
/// The point at arc length s along a polyline (clamped).
Vec2 point_at_length(std::span<const Vec2> poly, double s_m);
double polyline_length(std::span<const Vec2> poly);

enum class MapStatus : std::uint8_t { kOk, kFull, kBadInput };

class FeatureMap {
 public:
  explicit FeatureMap(const MapParams& params = {});

  const MapParams& params() const { return params_; }
  void clear();

  /// Features alive, slots (alive or free) for iteration, refusals since construction/clear.
  int size() const { return alive_count_; }
  int slot_count() const { return static_cast<int>(features_.size()); }
  const MapFeature& feature(int slot) const { return features_[static_cast<std::size_t>(slot)]; }
  std::span<const MapFeature> slots() const { return features_; }
  std::uint64_t refused() const { return refused_; }
  bool full() const { return free_count_ == 0; }

  /// [rt] The polyline of a feature (a line's two ends, a curve's vertices).
  std::span<const Vec2> polyline(int slot) const;
  /// [rt] Closest point of the feature to p (see closest_on_polyline).
  FeatureClosest closest(int slot, const Vec2& p, int segment_hint = -1) const {
    return closest_on_polyline(polyline(slot), p, segment_hint);
  }
  /// [rt] The observations behind the part of the feature at its polyline segment `segment` (as
  /// FeatureClosest::segment): for a curve, the fewer of that segment's two vertices' (a curve's
  /// parts are seen, refined and extended apart: its newest tip is as young as a new feature); for
  /// a line, the line's own.
  double observations_at(int slot, int segment) const;

  /// [rt] A new line from map-frame points (least squares, extent of the projections). Returns
  /// the slot, or -1 when refused (full: counted in refused(); fewer than 2 points: kBadInput).
  int add_line(std::span<const Vec2> points, std::uint64_t scan, MapStatus* status = nullptr);
  /// [rt] A new curve from ordered map-frame points (resampled at curve_vertex_step_m).
  int add_curve(std::span<const Vec2> points, std::uint64_t scan, MapStatus* status = nullptr);

  /// [rt] Refines a line with new map-frame points (moments added, extent grown by the points'
  /// projections). The old extent is kept: an observation past an end extends the line.
  MapStatus update_line(int slot, std::span<const Vec2> points, std::uint64_t scan);
  /// [rt] Refines a curve with an ordered observation of it (each vertex moved toward its closest
  /// observed point by 1/(its observations + 1), at least `gain`, in (0, 1]: the running average
  /// of the observations, the old part of a long curve as firm as its age) and extends it with the observed parts past its ends
  /// (as far as curve_vertices allows; the rest of the observation is left unmapped).
  MapStatus update_curve(int slot, std::span<const Vec2> observed, double gain, std::uint64_t scan);
  /// [rt] Counts an observation without changing the shape (e.g. a line observed as a curve).
  void touch(int slot, std::uint64_t scan);
  /// [rt] A located wall end of the feature (map frame; out: along the wall, away from it;
  /// sigma: its standard deviation along the wall) averaged into the mark of that end, or a new
  /// mark when the feature ends within end_mark_tolerance_m of it. False when it fits no end.
  bool observe_end(int slot, const Vec2& p, const Vec2& out, double sigma_m);
  /// [rt] The feature's mark facing `out` (within about 37 deg) within gate_m of p, or -1.
  int find_mark(int slot, const Vec2& p, const Vec2& out, double gate_m) const;
  /// [rt] Records a contradiction (a scan saw through it).
  void contradict(int slot) { features_[static_cast<std::size_t>(slot)].contradictions++; }
  /// [rt] Folds `other` into `keep` (lines: moments and extents; curves: observations only)
  /// and removes `other`.
  void merge(int keep, int other);
  /// [rt] Removes a feature (its slot is reused later).
  void remove(int slot);
  /// [rt] Moves a feature rigidly: T_new_old maps its old map-frame position to the new one (a
  /// pose graph's correction of the node it is anchored to). Shape, moments, marks, box and
  /// index move together; observations and ages are kept.
  void transform(int slot, const Pose2& T_new_old);
  /// [rt] Moves each point of a feature by its own rigid correction: correction_at(p) gives the
  /// Pose2 that maps the old map-frame point p to its new place (a pose graph's correction of
  /// the node that saw that part). A curve's vertices and the marks move point by point; a line
  /// moves rigidly so that its ends go where their corrections take them (as near as a rigid
  /// motion can).
  template <typename CorrectionAt>
  void deform(int slot, CorrectionAt&& correction_at);

  /// [rt] Slots of the features with an index cell inside [lo, hi]; each reported once. Returns
  /// how many were written to out (at most out.size()).
  int query_box(const Vec2& lo, const Vec2& hi, std::span<int> out);
  /// [rt] As query_box over the boxes of radius r around each point, each feature once.
  int query_points(std::span<const Vec2> points, double r, std::span<int> out);

 private:
  struct Node {
    std::int32_t cx, cy;
    std::int32_t slot;
    std::int32_t bucket_next, bucket_prev;  // doubly linked per bucket
    std::int32_t feature_next;              // the feature's own list
  };

  int allocate_slot(MapFeatureKind kind);
  void finish_shape(int slot);          // curve, length, bbox, index from the model
  void validate_marks(MapFeature& f, std::span<const Vec2> poly) const;  // drop marks it has grown past
  void index_insert(int slot);
  void index_remove(int slot);
  bool index_cell(int slot, std::int32_t cx, std::int32_t cy);
  std::uint32_t bucket_of(std::int32_t cx, std::int32_t cy) const;
  void begin_query();
  int collect_cell(std::int32_t cx, std::int32_t cy, std::span<int> out, int n);
  Vec2* vertices(int block) { return &curve_pool_[static_cast<std::size_t>(block) * params_.curve_vertices]; }
  float* vertex_weights(int block) {
    return &vertex_weight_[static_cast<std::size_t>(block) * params_.curve_vertices];
  }
  const Vec2* vertices(int block) const {
    return &curve_pool_[static_cast<std::size_t>(block) * params_.curve_vertices];
  }
  void line_from_moments(MapFeature& f) const;
  /// Moves a curve's vertices and every mark of f, each point p by correction_at(p) (transform
  /// and deform; the caller takes the feature out of the index and finishes its shape).
  template <typename CorrectionAt>
  void move_points(MapFeature& f, CorrectionAt&& correction_at);

  MapParams params_;
  std::vector<MapFeature> features_;
  std::vector<int> free_slots_;
  int free_count_ = 0;
  int alive_count_ = 0;
  std::uint32_t next_id_ = 0;
  std::uint64_t refused_ = 0;

  std::vector<Vec2> curve_pool_;
  std::vector<float> vertex_weight_;  // per curve vertex: observations averaged into it
  std::vector<int> free_blocks_;
  int free_block_count_ = 0;
  std::vector<Vec2> scratch_;  // resampling buffer (curve_vertices * 2)
  std::vector<Vec2> scratch2_;
  std::vector<float> scratch_weight_;

  std::vector<Node> nodes_;
  std::vector<std::int32_t> buckets_;
  std::vector<std::int32_t> feature_nodes_;  // head of each slot's node list
  std::vector<std::int32_t> free_nodes_;
  int free_node_count_ = 0;
  std::uint32_t bucket_mask_ = 0;
  std::vector<std::uint32_t> stamp_;
  std::uint32_t query_stamp_ = 0;
};

template <typename CorrectionAt>
void FeatureMap::move_points(MapFeature& f, CorrectionAt&& correction_at) {
  if (f.kind == MapFeatureKind::kCurve && f.block >= 0) {
    Vec2* v = vertices(f.block);
    for (int i = 0; i < f.vertex_count; ++i) v[i] = correction_at(v[i]).transform(v[i]);
  }
  for (EndMark& mk : f.marks) {
    if (mk.weight <= 0.0) continue;
    const Pose2 D = correction_at(mk.p);
    mk.p = D.transform(mk.p);
    mk.out = Pose2{0.0, 0.0, D.th_rad}.transform(mk.out);
  }
}

template <typename CorrectionAt>
void FeatureMap::deform(int slot, CorrectionAt&& correction_at) {
  MapFeature& f = features_[static_cast<std::size_t>(slot)];
  if (!f.alive) return;
  if (f.kind == MapFeatureKind::kLine) {
    const Vec2 a0 = f.ends[0], a1 = f.ends[1];
    const Vec2 b0 = correction_at(a0).transform(a0), b1 = correction_at(a1).transform(a1);
    const Vec2 da = a1 - a0, db = b1 - b0;
    const double th = da.squaredNorm() > 1e-12 && db.squaredNorm() > 1e-12
                          ? std::atan2(da.x() * db.y() - da.y() * db.x(), da.dot(db))
                          : correction_at(a0).th_rad;
    // The rigid motion turning by th that takes the old midpoint to the new one.
    const Vec2 ma = 0.5 * (a0 + a1), mb = 0.5 * (b0 + b1);
    const Vec2 rma = Pose2{0.0, 0.0, th}.transform(ma);
    transform(slot, Pose2{mb.x() - rma.x(), mb.y() - rma.y(), th});
    return;
  }
  index_remove(slot);
  move_points(f, correction_at);
  finish_shape(slot);
}

}  // namespace splam::core
