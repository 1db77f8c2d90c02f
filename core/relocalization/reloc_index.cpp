#include "core/relocalization/reloc_index.hpp"

#include <algorithm>
#include <cmath>
#include <limits>
#include <numbers>

namespace splam::core {

namespace {
inline double cross(const Vec2& a, const Vec2& b) { return a.x() * b.y() - a.y() * b.x(); }

double point_segment_distance(const Vec2& p, const Vec2& a, const Vec2& b) {
  const Vec2 d = b - a;
  const double l2 = d.squaredNorm();
  const double t = l2 > 0.0 ? std::clamp((p - a).dot(d) / l2, 0.0, 1.0) : 0.0;
  return (a + t * d - p).norm();
}

double segment_distance(const Vec2& a1, const Vec2& b1, const Vec2& a2, const Vec2& b2) {
  const Vec2 d1 = b1 - a1, d2 = b2 - a2;
  const double c = cross(d1, d2);
  if (std::abs(c) > 1e-12) {  // crossing segments are at distance 0
    const double t = cross(a2 - a1, d2) / c, u = cross(a2 - a1, d1) / c;
    if (t >= 0.0 && t <= 1.0 && u >= 0.0 && u <= 1.0) return 0.0;
  }
  return std::min({point_segment_distance(a1, a2, b2), point_segment_distance(b1, a2, b2),
                   point_segment_distance(a2, a1, b1), point_segment_distance(b2, a1, b1)});
}

// Largest distance of the polyline's vertices from its chord.
double chord_deviation(std::span<const Vec2> poly) {
  const Vec2 a = poly.front(), b = poly.back();
  double worst = 0.0;
  for (const Vec2& p : poly) worst = std::max(worst, point_segment_distance(p, a, b));
  return worst;
}
}  // namespace

bool make_line_pair(const Vec2& a1, const Vec2& b1, const Vec2& a2, const Vec2& b2, double min_angle_rad,
                    double reach_m, LinePair& out) {
  const Vec2 e1 = b1 - a1, e2 = b2 - a2;
  const double l1 = e1.norm(), l2 = e2.norm();
  if (l1 < 1e-6 || l2 < 1e-6) return false;
  Vec2 d1 = e1 / l1, d2 = e2 / l2;
  const double c = cross(d1, d2);
  if (std::abs(c) < std::sin(min_angle_rad)) return false;
  const Vec2 x = a1 + d1 * (cross(a2 - a1, d2) / c);
  double s[4] = {d1.dot(a1 - x), d1.dot(b1 - x), d2.dot(a2 - x), d2.dot(b2 - x)};
  // Directions toward the lines' middles: the frame does not depend on how a line was drawn.
  if (s[0] + s[1] < 0.0) {
    d1 = -d1;
    s[0] = -s[0];
    s[1] = -s[1];
  }
  if (s[2] + s[3] < 0.0) {
    d2 = -d2;
    s[2] = -s[2];
    s[3] = -s[3];
  }
  double lo1 = std::min(s[0], s[1]), hi1 = std::max(s[0], s[1]);
  double lo2 = std::min(s[2], s[3]), hi2 = std::max(s[2], s[3]);
  if (std::max(lo1, 0.0) > reach_m || std::max(lo2, 0.0) > reach_m) return false;
  double alpha = std::atan2(cross(d1, d2), d1.dot(d2));
  if (alpha < 0.0) {  // order the lines so that the angle from the first to the second is positive
    std::swap(d1, d2);
    std::swap(lo1, lo2);
    std::swap(hi1, hi2);
    alpha = -alpha;
  }
  out.x = x;
  out.th1_rad = std::atan2(d1.y(), d1.x());
  out.alpha_rad = alpha;
  out.lo1 = lo1;
  out.hi1 = hi1;
  out.lo2 = lo2;
  out.hi2 = hi2;
  return true;
}

RelocIndex::RelocIndex(const RelocIndexParams& params) : params_(params) {
  const int nb = static_cast<int>(std::ceil(std::numbers::pi / params_.angle_bin_rad));
  buckets_.resize(static_cast<std::size_t>(std::max(nb, 1)));
}

void RelocIndex::clear() {
  slots_.clear();
  seg_cells_.clear();
  line_cells_.clear();
  for (auto& b : buckets_) b.clear();
  ends_.clear();
  ends_at_compact_ = 0;
  stamp_.clear();
  seg_total_ = pair_total_ = line_cell_total_ = 0;
  seg_at_compact_ = pair_at_compact_ = line_at_compact_ = 0;
  live_lines_ = 0;
}

int RelocIndex::bucket_of(double alpha_rad) const {
  const int b = static_cast<int>(std::floor(alpha_rad / params_.angle_bin_rad));
  return std::clamp(b, 0, static_cast<int>(buckets_.size()) - 1);
}

std::span<const RelocIndex::PairEntry> RelocIndex::bucket(int b) const {
  if (b < 0 || b >= static_cast<int>(buckets_.size())) return {};
  return buckets_[static_cast<std::size_t>(b)];
}

bool RelocIndex::changed(const SlotState& s, const MapFeature& f, std::span<const Vec2> poly) const {
  if (s.present != f.alive) return true;
  if (!f.alive) return false;
  if (s.id != f.id || s.vertex_count != static_cast<int>(poly.size())) return true;
  const double tol = params_.reindex_move_m;
  if ((s.first - poly.front()).norm() > tol || (s.last - poly.back()).norm() > tol ||
      (s.mid - poly[poly.size() / 2]).norm() > tol)
    return true;
  for (std::size_t k = 0; k < 2; ++k) {  // a wall end located since, or moved
    const bool has = f.marks[k].weight > 0.0;
    if (has != ((s.marks >> k) & 1u)) return true;
    if (has && (f.marks[k].p - s.mark_p[k]).norm() > tol) return true;
  }
  return false;
}

int RelocIndex::sync(const FeatureMap& map) {
  const int n = map.slot_count();
  if (static_cast<int>(slots_.size()) < n) {
    slots_.resize(static_cast<std::size_t>(n));
    stamp_.resize(static_cast<std::size_t>(n), 0);
  }
  changed_flag_.assign(slots_.size(), 0);
  changed_list_.clear();
  // 1. The new shapes of every feature that changed (geometry first, pairs after, so that a
  //    pair of two changed lines is made once, from both new shapes).
  for (int slot = 0; slot < n; ++slot) {
    const MapFeature& f = map.feature(slot);
    SlotState& s = slots_[static_cast<std::size_t>(slot)];
    const std::span<const Vec2> poly = f.alive ? map.polyline(slot) : std::span<const Vec2>{};
    if (f.alive && poly.size() < 2) continue;
    if (!changed(s, f, poly)) continue;
    if (s.present && s.is_line) --live_lines_;
    ++s.version;  // every entry of the old shape is now stale
    s.present = f.alive;
    s.is_line = false;
    changed_flag_[static_cast<std::size_t>(slot)] = 1;
    changed_list_.push_back(slot);
    if (!f.alive) continue;
    s.id = f.id;
    s.vertex_count = static_cast<int>(poly.size());
    s.first = poly.front();
    s.last = poly.back();
    s.mid = poly[poly.size() / 2];
    const double len = (poly.back() - poly.front()).norm();
    if (len >= params_.min_line_length_m &&
        (f.kind == MapFeatureKind::kLine || chord_deviation(poly) <= params_.straight_tolerance_m)) {
      s.is_line = true;
      s.la = poly.front();
      s.lb = poly.back();
      ++live_lines_;
    }
    index_segments(slot, poly);
    if (s.is_line) index_line_cells(slot);
    s.marks = 0;
    for (std::size_t k = 0; k < 2; ++k) {
      const EndMark& mk = f.marks[k];
      if (!(mk.weight > 0.0)) continue;
      s.marks |= static_cast<std::uint8_t>(1u << k);
      s.mark_p[k] = mk.p;
      ends_.push_back({mk.p, std::atan2(mk.out.y(), mk.out.x()), f.length_m, slot, s.version});
    }
  }
  // 2. Pairs of each changed line with its partners.
  for (const int slot : changed_list_)
    if (slots_[static_cast<std::size_t>(slot)].is_line) pair_line(slot, changed_flag_);
  compact();
  return static_cast<int>(changed_list_.size());
}

void RelocIndex::index_segments(int slot, std::span<const Vec2> poly) {
  const std::uint32_t version = slots_[static_cast<std::size_t>(slot)].version;
  if (poly.size() == 2) {
    add_segment(slot, version, poly[0], poly[1], 3);
    return;
  }
  // Douglas-Peucker: a curve's 5 cm vertices to the few chords that stay within tolerance.
  const int m = static_cast<int>(poly.size());
  keep_.assign(static_cast<std::size_t>(m), 0);
  keep_.front() = keep_.back() = 1;
  dp_stack_.clear();
  dp_stack_.push_back(0);
  dp_stack_.push_back(m - 1);
  while (!dp_stack_.empty()) {
    const int hi = dp_stack_.back();
    dp_stack_.pop_back();
    const int lo = dp_stack_.back();
    dp_stack_.pop_back();
    int worst = -1;
    double wd = params_.simplify_tolerance_m;
    for (int k = lo + 1; k < hi; ++k) {
      const double d = point_segment_distance(poly[static_cast<std::size_t>(k)], poly[static_cast<std::size_t>(lo)],
                                              poly[static_cast<std::size_t>(hi)]);
      if (d > wd) {
        wd = d;
        worst = k;
      }
    }
    if (worst < 0) continue;
    keep_[static_cast<std::size_t>(worst)] = 1;
    dp_stack_.push_back(lo);
    dp_stack_.push_back(worst);
    dp_stack_.push_back(worst);
    dp_stack_.push_back(hi);
  }
  int prev = 0;
  for (int k = 1; k < m; ++k) {
    if (!keep_[static_cast<std::size_t>(k)]) continue;
    const auto ends = static_cast<std::uint8_t>((prev == 0 ? 1 : 0) | (k == m - 1 ? 2 : 0));
    add_segment(slot, version, poly[static_cast<std::size_t>(prev)], poly[static_cast<std::size_t>(k)], ends);
    prev = k;
  }
}

void RelocIndex::add_segment(int slot, std::uint32_t version, const Vec2& a, const Vec2& b, std::uint8_t ends) {
  const double cm = params_.cell_m;
  // Every cell some point of which lies within the gate of the segment (tested from the cell's
  // centre with half its diagonal added: a few cells too many, never one too few).
  const double reach = params_.gate_m + 0.5 * std::sqrt(2.0) * cm;
  const auto x0 = static_cast<std::int32_t>(std::floor((std::min(a.x(), b.x()) - params_.gate_m) / cm));
  const auto x1 = static_cast<std::int32_t>(std::floor((std::max(a.x(), b.x()) + params_.gate_m) / cm));
  const auto y0 = static_cast<std::int32_t>(std::floor((std::min(a.y(), b.y()) - params_.gate_m) / cm));
  const auto y1 = static_cast<std::int32_t>(std::floor((std::max(a.y(), b.y()) + params_.gate_m) / cm));
  const SegEntry e{static_cast<float>(a.x()), static_cast<float>(a.y()), static_cast<float>(b.x()),
                   static_cast<float>(b.y()), slot, version, ends};
  for (std::int32_t cx = x0; cx <= x1; ++cx)
    for (std::int32_t cy = y0; cy <= y1; ++cy) {
      const Vec2 c((cx + 0.5) * cm, (cy + 0.5) * cm);
      if (point_segment_distance(c, a, b) > reach) continue;
      seg_cells_[cell_key(cx, cy)].push_back(e);
      ++seg_total_;
    }
}

void RelocIndex::index_line_cells(int slot) {
  const SlotState& s = slots_[static_cast<std::size_t>(slot)];
  const double cm = params_.line_cell_m;
  const auto x0 = static_cast<std::int32_t>(std::floor(std::min(s.la.x(), s.lb.x()) / cm));
  const auto x1 = static_cast<std::int32_t>(std::floor(std::max(s.la.x(), s.lb.x()) / cm));
  const auto y0 = static_cast<std::int32_t>(std::floor(std::min(s.la.y(), s.lb.y()) / cm));
  const auto y1 = static_cast<std::int32_t>(std::floor(std::max(s.la.y(), s.lb.y()) / cm));
  for (std::int32_t cx = x0; cx <= x1; ++cx)
    for (std::int32_t cy = y0; cy <= y1; ++cy) {
      const Vec2 lo(cx * cm, cy * cm), hi((cx + 1) * cm, (cy + 1) * cm);
      if (point_segment_distance(0.5 * (lo + hi), s.la, s.lb) > 0.75 * cm) continue;  // cell's half diagonal ~0.71
      line_cells_[cell_key(cx, cy)].push_back({slot, s.version});
      ++line_cell_total_;
    }
}

void RelocIndex::pair_line(int slot, std::span<const std::uint8_t> changed_now) {
  const SlotState& s = slots_[static_cast<std::size_t>(slot)];
  // Partners: lines within 2 * reach of this one (both within reach of the intersection).
  const double r = 2.0 * params_.pair_reach_m, cm = params_.line_cell_m;
  const auto x0 = static_cast<std::int32_t>(std::floor((std::min(s.la.x(), s.lb.x()) - r) / cm));
  const auto x1 = static_cast<std::int32_t>(std::floor((std::max(s.la.x(), s.lb.x()) + r) / cm));
  const auto y0 = static_cast<std::int32_t>(std::floor((std::min(s.la.y(), s.lb.y()) - r) / cm));
  const auto y1 = static_cast<std::int32_t>(std::floor((std::max(s.la.y(), s.lb.y()) + r) / cm));
  if (++query_stamp_ == 0) {
    std::fill(stamp_.begin(), stamp_.end(), 0u);
    query_stamp_ = 1;
  }
  stamp_[static_cast<std::size_t>(slot)] = query_stamp_;
  for (std::int32_t cx = x0; cx <= x1; ++cx)
    for (std::int32_t cy = y0; cy <= y1; ++cy) {
      const auto it = line_cells_.find(cell_key(cx, cy));
      if (it == line_cells_.end()) continue;
      for (const LineEntry& le : it->second) {
        const SlotState& p = slots_[static_cast<std::size_t>(le.slot)];
        if (p.version != le.version || !p.is_line) continue;
        if (stamp_[static_cast<std::size_t>(le.slot)] == query_stamp_) continue;
        stamp_[static_cast<std::size_t>(le.slot)] = query_stamp_;
        // Two changed lines: the pair is made once, by the lower slot.
        if (changed_now[static_cast<std::size_t>(le.slot)] && le.slot < slot) continue;
        if (segment_distance(s.la, s.lb, p.la, p.lb) > r) continue;
        PairEntry e;
        if (!make_line_pair(s.la, s.lb, p.la, p.lb, params_.min_pair_angle_rad, params_.pair_reach_m, e.pair)) continue;
        e.slot1 = slot;
        e.version1 = s.version;
        e.slot2 = le.slot;
        e.version2 = p.version;
        buckets_[static_cast<std::size_t>(bucket_of(e.pair.alpha_rad))].push_back(e);
        ++pair_total_;
      }
    }
}

void RelocIndex::compact() {
  // Stale entries are dropped once they could make up half of a structure (amortised O(1)).
  if (pair_total_ > 2 * pair_at_compact_ + 4096) {
    pair_total_ = 0;
    for (auto& b : buckets_) {
      std::erase_if(b, [&](const PairEntry& e) { return !valid(e); });
      pair_total_ += b.size();
    }
    pair_at_compact_ = pair_total_;
  }
  if (seg_total_ > 2 * seg_at_compact_ + 16384) {
    seg_total_ = 0;
    for (auto& [key, cell] : seg_cells_) {
      std::erase_if(cell, [&](const SegEntry& e) { return version_of(e.slot) != e.version; });
      seg_total_ += cell.size();
    }
    seg_at_compact_ = seg_total_;
  }
  if (ends_.size() > 2 * ends_at_compact_ + 1024) {
    std::erase_if(ends_, [&](const EndEntry& e) { return !valid(e); });
    ends_at_compact_ = ends_.size();
  }
  if (line_cell_total_ > 2 * line_at_compact_ + 4096) {
    line_cell_total_ = 0;
    for (auto& [key, cell] : line_cells_) {
      std::erase_if(cell, [&](const LineEntry& e) { return version_of(e.slot) != e.version; });
      line_cell_total_ += cell.size();
    }
    line_at_compact_ = line_cell_total_;
  }
}

bool RelocIndex::blocked(const Vec2& from, const Vec2& to) const {
  // The cells the segment passes (Amanatides-Woo); each lists every map segment that crosses it.
  const double cm = params_.cell_m;
  const Vec2 d = to - from;
  auto cx = static_cast<std::int32_t>(std::floor(from.x() / cm)), cy = static_cast<std::int32_t>(std::floor(from.y() / cm));
  const auto ex = static_cast<std::int32_t>(std::floor(to.x() / cm)), ey = static_cast<std::int32_t>(std::floor(to.y() / cm));
  const int sx = d.x() > 0 ? 1 : -1, sy = d.y() > 0 ? 1 : -1;
  const double inf = std::numeric_limits<double>::infinity();
  const double tdx = d.x() != 0.0 ? cm / std::abs(d.x()) : inf, tdy = d.y() != 0.0 ? cm / std::abs(d.y()) : inf;
  double tx = d.x() != 0.0 ? ((sx > 0 ? (cx + 1) * cm : cx * cm) - from.x()) / d.x() : inf;
  double ty = d.y() != 0.0 ? ((sy > 0 ? (cy + 1) * cm : cy * cm) - from.y()) / d.y() : inf;
  for (int steps = 0; steps < 4096; ++steps) {
    const auto it = seg_cells_.find(cell_key(cx, cy));
    if (it != seg_cells_.end()) {
      for (const SegEntry& e : it->second) {
        if (version_of(e.slot) != e.version) continue;
        const Vec2 a(e.ax, e.ay), b(e.bx, e.by);
        const Vec2 f = b - a;
        const double den = cross(d, f);
        if (std::abs(den) < 1e-12) continue;
        const double t = cross(a - from, f) / den, u = cross(a - from, d) / den;
        if (t > 0.0 && t < 1.0 && u >= 0.0 && u <= 1.0) return true;
      }
    }
    if (cx == ex && cy == ey) break;
    if (tx < ty) {
      if (tx > 1.0) break;
      tx += tdx;
      cx += sx;
    } else {
      if (ty > 1.0) break;
      ty += tdy;
      cy += sy;
    }
  }
  return false;
}

NearestSegment RelocIndex::nearest(const Vec2& p) const {
  NearestSegment best;
  const double cm = params_.cell_m;
  const auto it = seg_cells_.find(
      cell_key(static_cast<std::int32_t>(std::floor(p.x() / cm)), static_cast<std::int32_t>(std::floor(p.y() / cm))));
  if (it == seg_cells_.end()) return best;
  double bd2 = params_.gate_m * params_.gate_m;
  for (const SegEntry& e : it->second) {
    if (version_of(e.slot) != e.version) continue;
    const Vec2 a(e.ax, e.ay), b(e.bx, e.by);
    const Vec2 d = b - a;
    const double l2 = d.squaredNorm();
    const double t_raw = l2 > 0.0 ? (p - a).dot(d) / l2 : 0.0;
    const double t = std::clamp(t_raw, 0.0, 1.0);
    const Vec2 q = a + t * d;
    const double d2 = (q - p).squaredNorm();
    if (d2 >= bd2) continue;
    bd2 = d2;
    best.found = true;
    best.point = q;
    // Clamped past a curve's own end: nothing is known beyond it (a vertex inside is no end).
    best.at_end = (t_raw < 0.0 && (e.ends & 1)) || (t_raw > 1.0 && (e.ends & 2));
    best.normal = l2 > 0.0 ? Vec2(-d.y(), d.x()) / std::sqrt(l2) : Vec2(1.0, 0.0);
  }
  if (best.found) best.distance_m = std::sqrt(bd2);
  return best;
}

}  // namespace splam::core
