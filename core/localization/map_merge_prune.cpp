// Map upkeep (localizer.hpp, step 6): overlapping duplicates merged around the features this
// scan touched, and features seen once that later scans see through pruned.
#include <algorithm>
#include <cmath>
#include <numbers>

#include "core/localization/localizer_internal.hpp"

namespace splam::core {

void Localizer::merge_around(int slot, LocalizationResult& r) {
  Workspace& w = *ws_;
  const std::span<int> cand{w.candidates.data(), w.candidates.size()};
  const double pad = params_.merge_gap_m + params_.merge_offset_m;
  const MapFeature& a0 = map_.feature(slot);
  const int nc = map_.query_box(a0.bb_min - Vec2(pad, pad), a0.bb_max + Vec2(pad, pad), cand);
  for (int ci = 0; ci < nc; ++ci) {
    const int other = cand[static_cast<std::size_t>(ci)];
    if (other == slot) continue;
    const MapFeature& a = map_.feature(slot);
    const MapFeature& b = map_.feature(other);
    if (!a.alive || !b.alive) continue;
    bool dup = false;
    if (a.kind == MapFeatureKind::kLine && b.kind == MapFeatureKind::kLine) {
      const Vec2 da = (a.ends[1] - a.ends[0]).normalized(), db = (b.ends[1] - b.ends[0]).normalized();
      if (std::abs(da.x() * db.y() - da.y() * db.x()) > std::sin(params_.merge_angle_rad)) continue;
      const Vec2 na(-da.y(), da.x()), nb(-db.y(), db.x());
      const double off = std::max({std::abs(na.dot(b.ends[0] - a.ends[0])), std::abs(na.dot(b.ends[1] - a.ends[0])),
                                   std::abs(nb.dot(a.ends[0] - b.ends[0])), std::abs(nb.dot(a.ends[1] - b.ends[0]))});
      if (off > params_.merge_offset_m) continue;
      const double la = a.length_m;
      const double t0 = da.dot(b.ends[0] - a.ends[0]), t1 = da.dot(b.ends[1] - a.ends[0]);
      const double gap = std::max(std::min(t0, t1) - la, -std::max(t0, t1));
      dup = gap <= params_.merge_gap_m;
    } else {
      // Curves (or a curve and a line): the shorter lies along the longer for most of its length.
      const int shorter = a.length_m <= b.length_m ? slot : other;
      const int longer = shorter == slot ? other : slot;
      const double near_m = 1.5 * params_.merge_offset_m;
      // Boxes apart by more than near_m: no probe can be near (most candidates of the query).
      const MapFeature& sf = map_.feature(shorter);
      const MapFeature& lf = map_.feature(longer);
      if ((sf.bb_min.array() > lf.bb_max.array() + near_m).any() || (sf.bb_max.array() < lf.bb_min.array() - near_m).any())
        continue;
      const std::span<const Vec2> sp = map_.polyline(shorter);
      const double ls = sf.length_m;
      int near = 0, missed = 0;
      constexpr int kProbe = 10, kNeed = 8;
      for (int k = 0; k < kProbe && missed <= kProbe - kNeed; ++k) {
        const Vec2 p = point_at_length(sp, ls * (k + 0.5) / kProbe);
        const FeatureClosest c = map_.closest(longer, p);
        if (c.at_end == 0 && c.distance_m < near_m) ++near; else ++missed;
      }
      dup = near >= kNeed;
      if (dup) {
        map_.merge(longer, shorter);
        r.merged++;
        if (shorter == slot) return;
        continue;
      }
    }
    if (!dup) continue;
    const bool keep_a = a.observations >= b.observations;
    const int keep = keep_a ? slot : other, drop = keep_a ? other : slot;
    map_.merge(keep, drop);
    r.merged++;
    if (drop == slot) return;  // this feature is gone; the kept one is checked when next touched
  }
}

void Localizer::check_contradictions(const FeatureSet& fs, const Pose2& T_map_base, LocalizationResult& r) {
  Workspace& w = *ws_;
  if (w.recent_count == 0 || fs.point_count < 2) return;
  // Beam geometry: from the scan, or recovered from two points' bearings.
  double a_min, a_step;
  int beams;
  if (w.have_geometry) {
    a_min = w.geometry.angle_min_rad;
    a_step = w.geometry.angle_step_rad;
    beams = static_cast<int>(w.beam_count);
  } else {
    // The step from the first two points with different beams; the bearing of the first.
    int i1 = 1;
    while (i1 < fs.point_count && fs.point_beam[static_cast<std::size_t>(i1)] == fs.point_beam[0]) ++i1;
    if (i1 >= fs.point_count) return;
    const int b0 = fs.point_beam[0], b1 = fs.point_beam[static_cast<std::size_t>(i1)];
    const double p0 = std::atan2(fs.points[0].y(), fs.points[0].x());
    const double p1 = std::atan2(fs.points[static_cast<std::size_t>(i1)].y(), fs.points[static_cast<std::size_t>(i1)].x());
    a_step = wrap_angle(p1 - p0) / (b1 - b0);
    a_min = p0 - b0 * a_step;
    const int bl = fs.point_beam[static_cast<std::size_t>(fs.point_count - 1)];
    beams = bl + 1;
  }
  if (a_step == 0.0 || beams <= 0) return;
  beams = std::min(beams, static_cast<int>(kMaxBeams));
  std::fill(w.beam_range.begin(), w.beam_range.begin() + beams, -1.0f);
  if (w.scan != nullptr) {
    // Nothing hit within range: the beam passed through whatever the map holds in front.
    const float far = static_cast<float>(w.geometry.range_max_m > 0.0 ? w.geometry.range_max_m : 1e3);
    for (int b = 0; b < beams; ++b)
      if (w.scan->code[static_cast<std::size_t>(b)] == kBeamNoReturn) w.beam_range[static_cast<std::size_t>(b)] = far;
  }
  for (int k = 0; k < fs.point_count; ++k) {
    const int b = fs.point_beam[static_cast<std::size_t>(k)];
    if (b >= 0 && b < beams) w.beam_range[static_cast<std::size_t>(b)] = fs.point_range_m[static_cast<std::size_t>(k)];
  }
  const Pose2 T_laser_map = (T_map_base * params_.T_base_laser).inverse();
  int i = 0;
  while (i < w.recent_count) {
    const Workspace::Recent rec = w.recent[static_cast<std::size_t>(i)];
    const MapFeature& mf = map_.feature(rec.slot);
    const bool drop = !mf.alive || mf.id != rec.id || mf.observations > 1 ||
                      scan_count_ - mf.first_scan > params_.recent_scans;
    if (drop) {
      w.recent[static_cast<std::size_t>(i)] = w.recent[static_cast<std::size_t>(--w.recent_count)];
      continue;
    }
    if (mf.first_scan == scan_count_) { ++i; continue; }
    const std::span<const Vec2> poly = map_.polyline(rec.slot);
    int through = 0;
    constexpr int kProbe = 5;
    for (int k = 0; k < kProbe; ++k) {
      const Vec2 q = T_laser_map.transform(point_at_length(poly, mf.length_m * (k + 0.5) / kProbe));
      const double rho = q.norm();
      // Bearing from beam 0 in the direction of the steps, in [0, 2 pi): fields of view over 180 deg.
      double rel = wrap_angle(std::atan2(q.y(), q.x()) - a_min) * (a_step > 0.0 ? 1.0 : -1.0);
      if (rel < 0.0) rel += 2.0 * std::numbers::pi;
      const int b = static_cast<int>(std::lround(rel / std::abs(a_step)));
      if (b < 0 || b >= beams) continue;
      const float rr = w.beam_range[static_cast<std::size_t>(b)];
      if (rr >= 0.0f && rr > rho + params_.see_through_m) ++through;
    }
    if (through >= 3) {
      map_.contradict(rec.slot);
      if (map_.feature(rec.slot).contradictions >= params_.prune_contradictions) {
        map_.remove(rec.slot);
        r.pruned++;
        w.recent[static_cast<std::size_t>(i)] = w.recent[static_cast<std::size_t>(--w.recent_count)];
        continue;
      }
    }
    ++i;
  }
}

}  // namespace splam::core
