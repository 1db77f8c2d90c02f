#include "core/map/feature_map.hpp"

#include <algorithm>
#include <cmath>
#include <limits>

namespace splam::core {

namespace {

LineMoments moments_of(std::span<const Vec2> pts) {
  LineMoments m;
  if (pts.empty()) return m;
  Vec2 sum = Vec2::Zero();
  for (const Vec2& p : pts) sum += p;
  m.weight = static_cast<double>(pts.size());
  m.mean = sum / m.weight;
  for (const Vec2& p : pts) {
    const Vec2 d = p - m.mean;
    m.sxx += d.x() * d.x();
    m.sxy += d.x() * d.y();
    m.syy += d.y() * d.y();
  }
  return m;
}

// Combines two sets of moments (parallel-axis theorem).
LineMoments combine(const LineMoments& a, const LineMoments& b) {
  if (a.weight <= 0.0) return b;
  if (b.weight <= 0.0) return a;
  LineMoments m;
  m.weight = a.weight + b.weight;
  m.mean = (a.weight * a.mean + b.weight * b.mean) / m.weight;
  const Vec2 d = a.mean - b.mean;
  const double k = a.weight * b.weight / m.weight;
  m.sxx = a.sxx + b.sxx + k * d.x() * d.x();
  m.sxy = a.sxy + b.sxy + k * d.x() * d.y();
  m.syy = a.syy + b.syy + k * d.y() * d.y();
  return m;
}

LineMoments scaled(const LineMoments& a, double k) {
  LineMoments m = a;
  m.weight *= k;
  m.sxx *= k;
  m.sxy *= k;
  m.syy *= k;
  return m;
}

Vec2 principal_direction(const LineMoments& m) {
  const double th = 0.5 * std::atan2(2.0 * m.sxy, m.sxx - m.syy);
  return {std::cos(th), std::sin(th)};
}

// Resamples an ordered point chain at arc-length steps of about step_m into out (first and last
// point kept); returns the count (at most out.size(), the step grows to fit).
int resample(std::span<const Vec2> pts, double step_m, std::span<Vec2> out) {
  if (pts.size() < 2 || out.size() < 2) return 0;
  const double total = polyline_length(pts);
  if (total <= 0.0) return 0;
  int n_seg = std::max(1, static_cast<int>(std::ceil(total / step_m)));
  n_seg = std::min(n_seg, static_cast<int>(out.size()) - 1);
  const double step = total / n_seg;
  out[0] = pts.front();
  int k = 1;
  double acc = 0.0;  // arc length at pts[i]
  std::size_t i = 0;
  for (int j = 1; j < n_seg; ++j) {
    const double s = j * step;
    while (i + 1 < pts.size()) {
      const double seg = (pts[i + 1] - pts[i]).norm();
      if (acc + seg >= s) {
        const double t = seg > 0.0 ? (s - acc) / seg : 0.0;
        out[static_cast<std::size_t>(k++)] = pts[i] + t * (pts[i + 1] - pts[i]);
        break;
      }
      acc += seg;
      ++i;
    }
  }
  out[static_cast<std::size_t>(k++)] = pts.back();
  return k;
}

inline std::int32_t cell_of(double v, double cell_m) {
  return static_cast<std::int32_t>(std::floor(v / cell_m));
}

}  // namespace

double polyline_length(std::span<const Vec2> poly) {
  double len = 0.0;
  for (std::size_t i = 1; i < poly.size(); ++i) len += (poly[i] - poly[i - 1]).norm();
  return len;
}

Vec2 point_at_length(std::span<const Vec2> poly, double s_m) {
  if (poly.empty()) return Vec2::Zero();
  if (s_m <= 0.0) return poly.front();
  double acc = 0.0;
  for (std::size_t i = 1; i < poly.size(); ++i) {
    const double seg = (poly[i] - poly[i - 1]).norm();
    if (acc + seg >= s_m) {
      const double t = seg > 0.0 ? (s_m - acc) / seg : 0.0;
      return poly[i - 1] + t * (poly[i] - poly[i - 1]);
    }
    acc += seg;
  }
  return poly.back();
}

namespace {
struct SegTest {
  double d2;
  double t;  // unclamped
  double tc;  // clamped
};
inline SegTest seg_test(const Vec2& a, const Vec2& b, const Vec2& p) {
  const Vec2 d = b - a;
  const double l2 = d.squaredNorm();
  const double t = l2 > 0.0 ? (p - a).dot(d) / l2 : 0.0;
  const double tc = std::clamp(t, 0.0, 1.0);
  return {(a + tc * d - p).squaredNorm(), t, tc};
}
}  // namespace

FeatureClosest closest_on_polyline(std::span<const Vec2> poly, const Vec2& p, int segment_hint) {
  FeatureClosest c;
  const int n_seg = static_cast<int>(poly.size()) - 1;
  if (n_seg < 1) {
    if (!poly.empty()) {
      c.point = poly[0];
      c.distance_m = (p - poly[0]).norm();
    }
    return c;
  }
  int best = 0;
  SegTest bt{std::numeric_limits<double>::infinity(), 0.0, 0.0};
  if (segment_hint < 0 || n_seg <= 3) {
    for (int i = 0; i < n_seg; ++i) {
      const SegTest t = seg_test(poly[i], poly[i + 1], p);
      if (t.d2 < bt.d2) {
        bt = t;
        best = i;
      }
    }
    // The arc length to the closest point, summed only up to it (a square root per segment
    // passed was a third of the search).
    double acc = 0.0;
    for (int i = 0; i < best; ++i) acc += (poly[i + 1] - poly[i]).norm();
    c.s_m = acc + bt.tc * (poly[best + 1] - poly[best]).norm();
  } else {
    best = std::min(segment_hint, n_seg - 1);
    bt = seg_test(poly[best], poly[best + 1], p);
    // Walk downhill along the chain.
    for (int dir : {-1, 1}) {
      int i = best + dir;
      while (i >= 0 && i < n_seg) {
        const SegTest t = seg_test(poly[i], poly[i + 1], p);
        if (t.d2 >= bt.d2) break;
        bt = t;
        best = i;
        i += dir;
      }
    }
    c.s_m = -1.0;  // not computed on the local search
  }
  const Vec2 a = poly[best], b = poly[best + 1];
  const Vec2 d = b - a;
  const double l = d.norm();
  c.point = a + bt.tc * d;
  c.normal = l > 0.0 ? Vec2(-d.y() / l, d.x() / l) : Vec2(0.0, 1.0);
  c.distance_m = std::sqrt(bt.d2);
  c.segment = best;
  if (best == 0 && bt.t < 0.0) c.at_end = -1;
  if (best == n_seg - 1 && bt.t > 1.0) c.at_end = 1;
  return c;
}

FeatureMap::FeatureMap(const MapParams& params) : params_(params) {
  params_.capacity = std::max(params_.capacity, 1);
  params_.curve_vertices = std::max(params_.curve_vertices, 4);
  params_.curve_capacity = std::clamp(params_.curve_capacity, 0, params_.capacity);
  params_.grid_nodes_per_feature = std::max(params_.grid_nodes_per_feature, 4);
  if (!(params_.grid_cell_m > 0.0)) params_.grid_cell_m = 1.0;
  if (!(params_.curve_vertex_step_m > 0.0)) params_.curve_vertex_step_m = 0.05;
  const auto cap = static_cast<std::size_t>(params_.capacity);
  features_.resize(cap);
  free_slots_.resize(cap);
  curve_pool_.resize(static_cast<std::size_t>(params_.curve_capacity) * params_.curve_vertices);
  free_blocks_.resize(static_cast<std::size_t>(params_.curve_capacity));
  scratch_.resize(static_cast<std::size_t>(params_.curve_vertices) * 4);
  scratch2_.resize(static_cast<std::size_t>(params_.curve_vertices) * 4);
  scratch_weight_.resize(scratch_.size());
  vertex_weight_.resize(curve_pool_.size());
  const std::size_t node_count = cap * static_cast<std::size_t>(params_.grid_nodes_per_feature);
  nodes_.resize(node_count);
  free_nodes_.resize(node_count);
  std::size_t buckets = 1024;
  while (buckets < cap * 4) buckets <<= 1;
  buckets_.resize(buckets);
  bucket_mask_ = static_cast<std::uint32_t>(buckets - 1);
  feature_nodes_.resize(cap);
  stamp_.resize(cap);
  clear();
}

void FeatureMap::clear() {
  const int cap = params_.capacity;
  for (int i = 0; i < cap; ++i) {
    features_[static_cast<std::size_t>(i)] = MapFeature{};
    free_slots_[static_cast<std::size_t>(i)] = cap - 1 - i;  // pop from the back: slot 0 first
    feature_nodes_[static_cast<std::size_t>(i)] = -1;
  }
  free_count_ = cap;
  alive_count_ = 0;
  next_id_ = 0;
  refused_ = 0;
  for (int i = 0; i < params_.curve_capacity; ++i)
    free_blocks_[static_cast<std::size_t>(i)] = params_.curve_capacity - 1 - i;
  free_block_count_ = params_.curve_capacity;
  const int nn = static_cast<int>(nodes_.size());
  for (int i = 0; i < nn; ++i) free_nodes_[static_cast<std::size_t>(i)] = nn - 1 - i;
  free_node_count_ = nn;
  std::fill(buckets_.begin(), buckets_.end(), -1);
  std::fill(stamp_.begin(), stamp_.end(), 0u);
  query_stamp_ = 0;
}

std::span<const Vec2> FeatureMap::polyline(int slot) const {
  const MapFeature& f = features_[static_cast<std::size_t>(slot)];
  if (f.kind == MapFeatureKind::kLine) return {f.ends.data(), 2};
  return {vertices(f.block), static_cast<std::size_t>(f.vertex_count)};
}

int FeatureMap::allocate_slot(MapFeatureKind kind) {
  // Keep a margin of index nodes so a new feature can always be indexed.
  const bool nodes_ok = free_node_count_ >= std::min<int>(4 * params_.grid_nodes_per_feature,
                                                          static_cast<int>(nodes_.size()) / 2);
  const bool block_ok = kind == MapFeatureKind::kLine || free_block_count_ > 0;
  if (free_count_ == 0 || !nodes_ok || !block_ok) {
    ++refused_;
    return -1;
  }
  const int slot = free_slots_[static_cast<std::size_t>(--free_count_)];
  MapFeature& f = features_[static_cast<std::size_t>(slot)];
  f = MapFeature{};
  f.id = next_id_++;
  f.kind = kind;
  f.alive = true;
  if (kind == MapFeatureKind::kCurve) f.block = free_blocks_[static_cast<std::size_t>(--free_block_count_)];
  ++alive_count_;
  return slot;
}

void FeatureMap::line_from_moments(MapFeature& f) const {
  Vec2 dir = principal_direction(f.moments);
  const Vec2 old_dir = f.ends[1] - f.ends[0];
  if (old_dir.dot(dir) < 0.0) dir = -dir;
  f.ends[0] = f.moments.mean + (f.ends[0] - f.moments.mean).dot(dir) * dir;
  f.ends[1] = f.moments.mean + (f.ends[1] - f.moments.mean).dot(dir) * dir;
}

int FeatureMap::add_line(std::span<const Vec2> points, std::uint64_t scan, MapStatus* status) {
  if (points.size() < 2) {
    if (status) *status = MapStatus::kBadInput;
    return -1;
  }
  const int slot = allocate_slot(MapFeatureKind::kLine);
  if (slot < 0) {
    if (status) *status = MapStatus::kFull;
    return -1;
  }
  MapFeature& f = features_[static_cast<std::size_t>(slot)];
  f.moments = moments_of(points);
  Vec2 dir = principal_direction(f.moments);
  if ((points.back() - points.front()).dot(dir) < 0.0) dir = -dir;
  double t0 = std::numeric_limits<double>::infinity(), t1 = -t0;
  double ss = 0.0;
  const Vec2 nrm(-dir.y(), dir.x());
  for (const Vec2& p : points) {
    const double t = (p - f.moments.mean).dot(dir);
    t0 = std::min(t0, t);
    t1 = std::max(t1, t);
    const double r = (p - f.moments.mean).dot(nrm);
    ss += r * r;
  }
  f.ends[0] = f.moments.mean + t0 * dir;
  f.ends[1] = f.moments.mean + t1 * dir;
  f.residual_sum_sq = ss;
  f.residual_count = static_cast<double>(points.size());
  f.observations = 1;
  f.first_scan = f.last_scan = scan;
  finish_shape(slot);
  if (status) *status = MapStatus::kOk;
  return slot;
}

int FeatureMap::add_curve(std::span<const Vec2> points, std::uint64_t scan, MapStatus* status) {
  if (points.size() < 2 || polyline_length(points) <= 0.0) {
    if (status) *status = MapStatus::kBadInput;
    return -1;
  }
  const int slot = allocate_slot(MapFeatureKind::kCurve);
  if (slot < 0) {
    if (status) *status = MapStatus::kFull;
    return -1;
  }
  MapFeature& f = features_[static_cast<std::size_t>(slot)];
  f.vertex_count = resample(points, params_.curve_vertex_step_m,
                            {vertices(f.block), static_cast<std::size_t>(params_.curve_vertices)});
  std::fill_n(vertex_weights(f.block), f.vertex_count, 1.0f);
  f.observations = 1;
  f.first_scan = f.last_scan = scan;
  f.residual_count = 0.0;
  finish_shape(slot);
  if (status) *status = MapStatus::kOk;
  return slot;
}

MapStatus FeatureMap::update_line(int slot, std::span<const Vec2> points, std::uint64_t scan) {
  MapFeature& f = features_[static_cast<std::size_t>(slot)];
  if (!f.alive || f.kind != MapFeatureKind::kLine) return MapStatus::kBadInput;
  if (points.empty()) {
    touch(slot, scan);
    return MapStatus::kOk;
  }
  const LineMoments add = moments_of(points);
  LineMoments old = f.moments;
  if (old.weight + add.weight > params_.line_weight_cap && old.weight > 0.0) {
    const double keep = std::max(params_.line_weight_cap - add.weight, 0.5 * params_.line_weight_cap);
    if (keep < old.weight) old = scaled(old, keep / old.weight);
  }
  f.moments = combine(old, add);
  line_from_moments(f);
  // Grow the extent with the new points' projections (never shrink: the old part stays).
  const Vec2 dir = (f.ends[1] - f.ends[0]).normalized();
  const Vec2 nrm(-dir.y(), dir.x());
  double t0 = (f.ends[0] - f.moments.mean).dot(dir), t1 = (f.ends[1] - f.moments.mean).dot(dir);
  double ss = 0.0;
  for (const Vec2& p : points) {
    const double t = (p - f.moments.mean).dot(dir);
    t0 = std::min(t0, t);
    t1 = std::max(t1, t);
    const double r = (p - f.moments.mean).dot(nrm);
    ss += r * r;
  }
  f.ends[0] = f.moments.mean + t0 * dir;
  f.ends[1] = f.moments.mean + t1 * dir;
  f.residual_sum_sq += ss;
  f.residual_count += static_cast<double>(points.size());
  f.observations++;
  f.last_scan = scan;
  index_remove(slot);
  finish_shape(slot);
  return MapStatus::kOk;
}

double FeatureMap::observations_at(int slot, int segment) const {
  const MapFeature& f = features_[static_cast<std::size_t>(slot)];
  if (f.kind != MapFeatureKind::kCurve || f.block < 0 || f.vertex_count < 2) return f.observations;
  const float* w = &vertex_weight_[static_cast<std::size_t>(f.block) * params_.curve_vertices];
  const int k = std::clamp(segment, 0, f.vertex_count - 2);
  return std::min(w[k], w[k + 1]);
}

MapStatus FeatureMap::update_curve(int slot, std::span<const Vec2> observed, double gain, std::uint64_t scan) {
  MapFeature& f = features_[static_cast<std::size_t>(slot)];
  if (!f.alive || f.kind != MapFeatureKind::kCurve || observed.size() < 2) return MapStatus::kBadInput;
  gain = std::clamp(gain, 0.0, 1.0);
  Vec2* v = vertices(f.block);
  float* wv = vertex_weights(f.block);
  const int n = f.vertex_count;
  const double gate = 4.0 * params_.curve_vertex_step_m + 0.1;
  // Refinement: vertices facing the observation move toward it, each by its own running-average
  // gain (a gain per feature gave the old part of a long curve the gain of its newest vertices,
  // and a floor of a few percent let the curve follow the last scans' pose errors).
  double ss = 0.0, cnt = 0.0;
  for (int i = 0; i < n; ++i) {
    const FeatureClosest c = closest_on_polyline(observed, v[i]);
    if (c.at_end != 0 || c.distance_m > gate) continue;
    ss += c.distance_m * c.distance_m;
    cnt += 1.0;
    const double g = std::max(1.0 / (static_cast<double>(wv[i]) + 1.0), gain);
    v[i] += g * (c.point - v[i]);
    wv[i] += 1.0f;
  }
  f.residual_sum_sq += ss;
  f.residual_count += cnt;
  // Extension: the observed parts that run past either end.
  const FeatureClosest c0 = closest_on_polyline(observed, v[0]);
  const FeatureClosest c1 = closest_on_polyline(observed, v[n - 1]);
  const double step = params_.curve_vertex_step_m;
  const double obs_len = polyline_length(observed);
  int m = 0;  // assemble in scratch_: [before start] + old vertices + [after end]
  const std::size_t cap = scratch_.size();
  auto push = [&](const Vec2& p, float weight) {
    if (static_cast<std::size_t>(m) >= cap) return;
    scratch_weight_[static_cast<std::size_t>(m)] = weight;
    scratch_[static_cast<std::size_t>(m++)] = p;
  };
  // The observation's direction at each map end, from its own tangent there: comparing where the
  // two map ends fall on the observation fails on a curve that bends back toward itself (a round
  // room seen nearly all round), and folded the overlap back onto the curve.
  auto obs_tangent = [&](const FeatureClosest& c) {
    const std::size_t k = static_cast<std::size_t>(std::clamp(c.segment, 0, static_cast<int>(observed.size()) - 2));
    return Vec2(observed[k + 1] - observed[k]);
  };
  const bool same0 = n >= 2 && obs_tangent(c0).dot(v[1] - v[0]) >= 0.0;
  const bool same1 = n >= 2 && obs_tangent(c1).dot(v[n - 1] - v[n - 2]) >= 0.0;
  const double before_len = same0 ? c0.s_m : obs_len - c0.s_m;  // observed beyond the start
  const double after_len = same1 ? obs_len - c1.s_m : c1.s_m;   // ... and beyond the end
  int k0 = c0.distance_m < gate && before_len > step ? static_cast<int>(std::floor(before_len / step)) : 0;
  int k1 = c1.distance_m < gate && after_len > step ? static_cast<int>(std::floor(after_len / step)) : 0;
  const double h0 = k0 > 0 ? before_len / k0 : 0.0, h1 = k1 > 0 ? after_len / k1 : 0.0;
  const std::span<const Vec2> old_poly{v, static_cast<std::size_t>(n)};
  auto ext0 = [&](int j) { return point_at_length(observed, c0.s_m + (same0 ? -1.0 : 1.0) * j * h0); };
  auto ext1 = [&](int j) { return point_at_length(observed, c1.s_m + (same1 ? 1.0 : -1.0) * j * h1); };
  // An extension point must lie past an end, not alongside the curve nor at its other end (a
  // curve closing on itself).
  auto past_end = [&](const Vec2& p, int own_end) {
    const FeatureClosest c = closest_on_polyline(old_poly, p);
    return c.at_end == own_end || (c.at_end == -own_end && c.distance_m > gate);
  };
  for (int j = 1; j <= k0; ++j)
    if (!past_end(ext0(j), -1)) { k0 = j - 1; break; }
  for (int j = 1; j <= k1; ++j)
    if (!past_end(ext1(j), 1)) { k1 = j - 1; break; }
  // The vertex budget is never exceeded by thinning the curve (thinning cut the chords of a bend
  // by centimetres and moved the old part): the extension stops at the budget, nearest part first,
  // and the caller maps what is left as a new curve.
  const int room = std::max(params_.curve_vertices - n, 0);
  if (k0 + k1 > room) {
    const int k0_fit = std::min(k0, room - std::min(k1, room / 2));
    k1 = std::min(k1, room - k0_fit);
    k0 = k0_fit;
  }
  if (k0 > 0) {
    // Observed points from the far end of the extension toward the map's start.
    for (int j = k0; j >= 1; --j) push(ext0(j), 1.0f);
  }
  for (int i = 0; i < n; ++i) push(v[i], wv[i]);
  for (int j = 1; j <= k1; ++j) push(ext1(j), 1.0f);
  if (k0 > 0 || k1 > 0) {
    std::copy(scratch_.begin(), scratch_.begin() + m, v);
    std::copy(scratch_weight_.begin(), scratch_weight_.begin() + m, wv);
    f.vertex_count = m;
  }
  f.observations++;
  f.last_scan = scan;
  index_remove(slot);
  finish_shape(slot);
  return MapStatus::kOk;
}

void FeatureMap::touch(int slot, std::uint64_t scan) {
  MapFeature& f = features_[static_cast<std::size_t>(slot)];
  f.observations++;
  f.last_scan = scan;
}

namespace {

/// Arc length from the nearer end of the polyline to p's closest point (0 when p is past an end).
double inside_by(std::span<const Vec2> poly, const Vec2& p) {
  const FeatureClosest c = closest_on_polyline(poly, p);
  if (c.at_end != 0) return 0.0;
  const double len = polyline_length(poly);
  return std::min(c.s_m, len - c.s_m);
}

}  // namespace

void FeatureMap::merge(int keep, int other) {
  if (keep == other) return;
  MapFeature& a = features_[static_cast<std::size_t>(keep)];
  const MapFeature& b = features_[static_cast<std::size_t>(other)];
  if (!a.alive || !b.alive) return;
  if (a.kind == MapFeatureKind::kLine && b.kind == MapFeatureKind::kLine) {
    const std::array<Vec2, 4> ends{a.ends[0], a.ends[1], b.ends[0], b.ends[1]};
    a.moments = combine(a.moments, b.moments);
    if (a.moments.weight > params_.line_weight_cap)
      a.moments = scaled(a.moments, params_.line_weight_cap / a.moments.weight);
    line_from_moments(a);
    const Vec2 dir = (a.ends[1] - a.ends[0]).normalized();
    double t0 = std::numeric_limits<double>::infinity(), t1 = -t0;
    for (const Vec2& e : ends) {
      const double t = (e - a.moments.mean).dot(dir);
      t0 = std::min(t0, t);
      t1 = std::max(t1, t);
    }
    a.ends[0] = a.moments.mean + t0 * dir;
    a.ends[1] = a.moments.mean + t1 * dir;
    a.residual_sum_sq += b.residual_sum_sq;
    a.residual_count += b.residual_count;
  }
  // Marks: the merged feature's ends are among the four. Those now inside (the jambs between two
  // merged pieces) go first, or they would hold both slots and the outer marks of b be lost.
  const std::span<const Vec2> merged = polyline(keep);
  validate_marks(a, merged);
  for (const EndMark& m : b.marks) {
    if (m.weight <= 0.0 || merged.size() < 2 || inside_by(merged, m.p) > params_.end_mark_tolerance_m) continue;
    EndMark* dst = nullptr;
    for (EndMark& k : a.marks)
      if (k.weight > 0.0 && k.out.dot(m.out) > 0.8 && (k.p - m.p).norm() < params_.end_mark_tolerance_m) dst = &k;
    if (!dst)
      for (EndMark& k : a.marks)
        if (k.weight <= 0.0 && !dst) dst = &k;
    if (!dst) continue;
    if (dst->weight > 0.0) {
      const double wsum = dst->weight + m.weight;
      const double d = dst->out.dot(m.p - dst->p);
      dst->scatter += m.scatter + dst->weight * m.weight / wsum * d * d;
      dst->scatter_n += m.scatter_n;
      dst->p = (dst->weight * dst->p + m.weight * m.p) / wsum;
      dst->weight = wsum;
      dst->observations += m.observations;
    } else {
      *dst = m;
    }
  }
  a.observations += b.observations;
  a.first_scan = std::min(a.first_scan, b.first_scan);
  a.last_scan = std::max(a.last_scan, b.last_scan);
  remove(other);
  index_remove(keep);
  finish_shape(keep);
}

void FeatureMap::remove(int slot) {
  MapFeature& f = features_[static_cast<std::size_t>(slot)];
  if (!f.alive) return;
  index_remove(slot);
  if (f.kind == MapFeatureKind::kCurve && f.block >= 0) free_blocks_[static_cast<std::size_t>(free_block_count_++)] = f.block;
  f.alive = false;
  f.block = -1;
  free_slots_[static_cast<std::size_t>(free_count_++)] = slot;
  --alive_count_;
}

void FeatureMap::transform(int slot, const Pose2& T_new_old) {
  MapFeature& f = features_[static_cast<std::size_t>(slot)];
  if (!f.alive) return;
  index_remove(slot);
  if (f.kind == MapFeatureKind::kLine) {
    for (Vec2& e : f.ends) e = T_new_old.transform(e);
    LineMoments& m = f.moments;
    m.mean = T_new_old.transform(m.mean);
    // Second moments turn as R S R^T.
    const double c = std::cos(T_new_old.th_rad), s = std::sin(T_new_old.th_rad);
    const double xx = m.sxx, xy = m.sxy, yy = m.syy;
    m.sxx = c * c * xx - 2.0 * c * s * xy + s * s * yy;
    m.syy = s * s * xx + 2.0 * c * s * xy + c * c * yy;
    m.sxy = c * s * (xx - yy) + (c * c - s * s) * xy;
  }
  move_points(f, [&T_new_old](const Vec2&) { return T_new_old; });
  finish_shape(slot);
}

void FeatureMap::finish_shape(int slot) {
  MapFeature& f = features_[static_cast<std::size_t>(slot)];
  const std::span<const Vec2> poly = polyline(slot);
  if (f.kind == MapFeatureKind::kLine) {
    f.curve = BSpline2::line(f.ends[0], f.ends[1]);
  } else {
    // Export/control-point shape: a cubic with control points taken along the polyline.
    std::array<Vec2, kMaxControlPoints> cp;
    const int nv = static_cast<int>(poly.size());
    const int nc = std::clamp(nv, 2, kMaxControlPoints);
    for (int i = 0; i < nc; ++i) {
      const int k = static_cast<int>(std::lround(static_cast<double>(i) * (nv - 1) / (nc - 1)));
      cp[static_cast<std::size_t>(i)] = poly[static_cast<std::size_t>(k)];
    }
    f.curve.assign_uniform(std::min(3, nc - 1), {cp.data(), static_cast<std::size_t>(nc)});
  }
  f.length_m = polyline_length(poly);
  Vec2 lo = poly[0], hi = poly[0];
  for (const Vec2& p : poly) {
    lo = lo.cwiseMin(p);
    hi = hi.cwiseMax(p);
  }
  f.bb_min = lo;
  f.bb_max = hi;
  validate_marks(f, poly);
  const double rms = f.residual_count > 0.0 ? std::sqrt(f.residual_sum_sq / f.residual_count) : 0.05;
  f.uncertainty_m = rms / std::sqrt(static_cast<double>(std::max(f.observations, 1)));
  index_insert(slot);
}

void FeatureMap::validate_marks(MapFeature& f, std::span<const Vec2> poly) const {
  for (EndMark& m : f.marks)
    if (m.weight > 0.0 && (poly.size() < 2 || inside_by(poly, m.p) > params_.end_mark_tolerance_m)) m = EndMark{};
}

bool FeatureMap::observe_end(int slot, const Vec2& p, const Vec2& out, double sigma_m) {
  MapFeature& f = features_[static_cast<std::size_t>(slot)];
  if (!f.alive || !(sigma_m > 0.0)) return false;
  const double w_new = 1.0 / (sigma_m * sigma_m);
  const int k = find_mark(slot, p, out, params_.end_mark_tolerance_m);
  if (k >= 0) {
    EndMark& m = f.marks[static_cast<std::size_t>(k)];
    const double capped = std::min(m.weight, params_.end_mark_observations_cap * w_new);
    if (capped < m.weight) {  // older observations fade: their scatter with them
      const double fade = capped / m.weight;
      m.scatter *= fade;
      m.scatter_n *= fade;
      m.weight = capped;
    }
    const double wsum = m.weight + w_new;
    const double d = m.out.dot(p - m.p);  // along the wall, from the running mean
    m.scatter += m.weight * w_new / wsum * d * d;
    m.scatter_n += 1.0;
    m.p = (m.weight * m.p + w_new * p) / wsum;
    const Vec2 o = m.weight * m.out + w_new * out;
    if (o.norm() > 1e-9) m.out = o.normalized();
    m.weight = wsum;
    m.observations++;
    return true;
  }
  // A new mark: the feature must end there, and that end must not hold one already.
  const std::span<const Vec2> poly = polyline(slot);
  if (poly.size() < 2) return false;
  const FeatureClosest c = closest_on_polyline(poly, p);
  const double len = polyline_length(poly);
  if (c.distance_m > params_.end_mark_tolerance_m || std::min(c.s_m, len - c.s_m) > params_.end_mark_tolerance_m)
    return false;
  for (const EndMark& m : f.marks)
    if (m.weight > 0.0 && m.out.dot(out) > 0.0) return false;
  for (EndMark& m : f.marks)
    if (m.weight <= 0.0) {
      m.p = p;
      m.out = out.normalized();
      m.weight = w_new;
      m.observations = 1;
      m.scatter = 0.0;
      m.scatter_n = 1.0;
      return true;
    }
  return false;
}

int FeatureMap::find_mark(int slot, const Vec2& p, const Vec2& out, double gate_m) const {
  const MapFeature& f = features_[static_cast<std::size_t>(slot)];
  int best = -1;
  double best_d = gate_m;
  for (int k = 0; k < 2; ++k) {
    const EndMark& m = f.marks[static_cast<std::size_t>(k)];
    if (m.weight <= 0.0 || m.out.dot(out) < 0.8) continue;
    const double d = (m.p - p).norm();
    if (d <= best_d) {
      best_d = d;
      best = k;
    }
  }
  return best;
}

std::uint32_t FeatureMap::bucket_of(std::int32_t cx, std::int32_t cy) const {
  const std::uint32_t h = static_cast<std::uint32_t>(cx) * 73856093u ^ static_cast<std::uint32_t>(cy) * 19349663u;
  return (h ^ (h >> 15)) & bucket_mask_;
}

bool FeatureMap::index_cell(int slot, std::int32_t cx, std::int32_t cy) {
  // Already holding this cell? (a feature's list is short)
  for (std::int32_t k = feature_nodes_[static_cast<std::size_t>(slot)]; k >= 0; k = nodes_[static_cast<std::size_t>(k)].feature_next)
    if (nodes_[static_cast<std::size_t>(k)].cx == cx && nodes_[static_cast<std::size_t>(k)].cy == cy) return true;
  if (free_node_count_ == 0) return false;
  const std::int32_t k = free_nodes_[static_cast<std::size_t>(--free_node_count_)];
  Node& nd = nodes_[static_cast<std::size_t>(k)];
  const std::uint32_t b = bucket_of(cx, cy);
  nd.cx = cx;
  nd.cy = cy;
  nd.slot = slot;
  nd.bucket_prev = -1;
  nd.bucket_next = buckets_[b];
  if (nd.bucket_next >= 0) nodes_[static_cast<std::size_t>(nd.bucket_next)].bucket_prev = k;
  buckets_[b] = k;
  nd.feature_next = feature_nodes_[static_cast<std::size_t>(slot)];
  feature_nodes_[static_cast<std::size_t>(slot)] = k;
  return true;
}

void FeatureMap::index_insert(int slot) {
  const std::span<const Vec2> poly = polyline(slot);
  const double cell = params_.grid_cell_m;
  const double step = 0.5 * cell;
  for (std::size_t i = 0; i + 1 < poly.size(); ++i) {
    const Vec2 a = poly[i], b = poly[i + 1];
    const int k = std::max(1, static_cast<int>(std::ceil((b - a).norm() / step)));
    for (int j = 0; j <= k; ++j) {
      const Vec2 p = a + (b - a) * (static_cast<double>(j) / k);
      if (!index_cell(slot, cell_of(p.x(), cell), cell_of(p.y(), cell))) return;  // pool exhausted
    }
  }
}

void FeatureMap::index_remove(int slot) {
  std::int32_t k = feature_nodes_[static_cast<std::size_t>(slot)];
  while (k >= 0) {
    Node& nd = nodes_[static_cast<std::size_t>(k)];
    if (nd.bucket_prev >= 0) nodes_[static_cast<std::size_t>(nd.bucket_prev)].bucket_next = nd.bucket_next;
    else buckets_[bucket_of(nd.cx, nd.cy)] = nd.bucket_next;
    if (nd.bucket_next >= 0) nodes_[static_cast<std::size_t>(nd.bucket_next)].bucket_prev = nd.bucket_prev;
    const std::int32_t next = nd.feature_next;
    free_nodes_[static_cast<std::size_t>(free_node_count_++)] = k;
    k = next;
  }
  feature_nodes_[static_cast<std::size_t>(slot)] = -1;
}

void FeatureMap::begin_query() {
  if (++query_stamp_ == 0) {  // wrapped: forget every old stamp
    std::fill(stamp_.begin(), stamp_.end(), 0u);
    query_stamp_ = 1;
  }
}

int FeatureMap::collect_cell(std::int32_t cx, std::int32_t cy, std::span<int> out, int n) {
  for (std::int32_t k = buckets_[bucket_of(cx, cy)]; k >= 0; k = nodes_[static_cast<std::size_t>(k)].bucket_next) {
    const Node& nd = nodes_[static_cast<std::size_t>(k)];
    if (nd.cx != cx || nd.cy != cy) continue;
    std::uint32_t& st = stamp_[static_cast<std::size_t>(nd.slot)];
    if (st == query_stamp_) continue;
    st = query_stamp_;
    if (static_cast<std::size_t>(n) < out.size()) out[static_cast<std::size_t>(n++)] = nd.slot;
  }
  return n;
}

int FeatureMap::query_box(const Vec2& lo, const Vec2& hi, std::span<int> out) {
  begin_query();
  const double cell = params_.grid_cell_m;
  const std::int32_t x0 = cell_of(lo.x(), cell), x1 = cell_of(hi.x(), cell);
  const std::int32_t y0 = cell_of(lo.y(), cell), y1 = cell_of(hi.y(), cell);
  int n = 0;
  for (std::int32_t cx = x0; cx <= x1; ++cx)
    for (std::int32_t cy = y0; cy <= y1; ++cy) n = collect_cell(cx, cy, out, n);
  return n;
}

int FeatureMap::query_points(std::span<const Vec2> points, double r, std::span<int> out) {
  begin_query();
  const double cell = params_.grid_cell_m;
  int n = 0;
  // Cells already visited in this query are skipped cheaply by remembering the last box.
  std::int32_t px0 = 1, px1 = 0, py0 = 1, py1 = 0;
  for (const Vec2& p : points) {
    const std::int32_t x0 = cell_of(p.x() - r, cell), x1 = cell_of(p.x() + r, cell);
    const std::int32_t y0 = cell_of(p.y() - r, cell), y1 = cell_of(p.y() + r, cell);
    for (std::int32_t cx = x0; cx <= x1; ++cx)
      for (std::int32_t cy = y0; cy <= y1; ++cy) {
        if (cx >= px0 && cx <= px1 && cy >= py0 && cy <= py1) continue;
        n = collect_cell(cx, cy, out, n);
      }
    px0 = x0;
    px1 = x1;
    py0 = y0;
    py1 = y1;
  }
  return n;
}

}  // namespace splam::core
