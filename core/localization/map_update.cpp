// Map update (localizer.hpp, step 6) at the pose taken: unmatched features added unless the map
// already holds them, matched ones refined and extended (their wall ends into the end marks), a
// map line seen to be a curve reshaped; seen-once features watched for contradictions.
#include <algorithm>
#include <cmath>

#include "core/localization/localizer_internal.hpp"

namespace splam::core {

using localization::new_line_tolerance;
using localization::perp;
using localization::points_near_line;

namespace {
// RMS distance of points to the line through a and b.
double rms_to_line(std::span<const Vec2> points, const Vec2& a, const Vec2& b) {
  if ((b - a).norm() < 1e-6 || points.empty()) return 0.0;
  const Vec2 nrm = perp((b - a).normalized());
  double sq = 0.0;
  for (const Vec2& p : points) sq += nrm.dot(p - a) * nrm.dot(p - a);
  return std::sqrt(sq / static_cast<double>(points.size()));
}
}  // namespace

void Localizer::update_map(const FeatureSet& fs, const Pose2& T_map_base, LocalizationResult& r) {
  Workspace& w = *ws_;
  const bool refine = r.status != LocStatus::kPredictionOnly;
  const Pose2 T_map_laser = T_map_base * params_.T_base_laser;
  const std::span<int> cand{w.candidates.data(), w.candidates.size()};
  for (int oi = 0; oi < w.obs_count; ++oi) {
    Observation& o = w.obs[static_cast<std::size_t>(oi)];
    if (!o.usable) continue;
    const Feature& f = fs.items[static_cast<std::size_t>(o.feature)];
    int np = 0;
    for (int k = f.first_point; k <= f.last_point; ++k)
      w.map_points[static_cast<std::size_t>(np++)] = T_map_laser.transform(fs.points[static_cast<std::size_t>(k)]);
    const std::span<const Vec2> samples{o.samples.data(), static_cast<std::size_t>(o.sample_count)};

    if (o.assoc_count > 0) {
      if (!refine) continue;
      const int best = primary_association(o);
      const int slot = o.assoc[static_cast<std::size_t>(best)].slot;
      const MapFeature& mf = map_.feature(slot);
      if (!mf.alive) continue;
      const double len_before = mf.length_m;
      if (mf.kind == MapFeatureKind::kLine && f.kind == FeatureKind::kLine) {
        const int m = points_near_line({w.map_points.data(), static_cast<std::size_t>(np)}, mf.ends[0], mf.ends[1],
                                       params_.map_inlier_m, {w.inliers.data(), w.inliers.size()});
        if (m >= 2) map_.update_line(slot, {w.inliers.data(), static_cast<std::size_t>(m)}, scan_count_);
        else map_.touch(slot, scan_count_);
      } else if (mf.kind == MapFeatureKind::kCurve) {
        map_.update_curve(slot, samples, params_.curve_gain_min, scan_count_);
        add_unmapped_ends(o, r);
      } else if (line_is_wrong_shape(mf, f, {w.map_points.data(), static_cast<std::size_t>(np)})) {
        // A column first seen from afar (a few noisy beams: a line) and now seen close as a
        // curve that the line does not fit: the map takes the curve's shape.
        map_.remove(slot);
        const int ns = add_map_curve(samples, r);
        if (ns < 0) continue;
        observe_ends(f, ns, T_map_laser);
        r.reshaped++;
        mark_touched(ns);
        continue;
      } else {
        map_.touch(slot, scan_count_);
      }
      if (map_.feature(slot).length_m > len_before + 0.05) r.extended++;
      observe_ends(f, slot, T_map_laser);
      mark_touched(slot);
      for (int ai = 0; ai < o.assoc_count; ++ai)
        if (ai != best && o.assoc[static_cast<std::size_t>(ai)].points > 0) {
          const int s2 = o.assoc[static_cast<std::size_t>(ai)].slot;
          if (map_.feature(s2).last_scan != scan_count_) map_.touch(s2, scan_count_);
          mark_touched(s2);
        }
      continue;
    }

    // Unmatched: a new feature, unless it lies on what the map already holds.
    if (f.length_m < params_.min_new_feature_length_m || np < params_.min_new_feature_points) continue;
    const int nc = map_.query_points(samples, params_.known_point_m, cand);
    int known = 0;
    const double kp = params_.known_point_m;
    for (int k = 0; k < o.sample_count && 2 * known < o.sample_count; ++k) {
      const Vec2& p = o.samples[static_cast<std::size_t>(k)];
      if (2 * (known + o.sample_count - k) < o.sample_count) break;  // cannot reach half any more
      for (int ci = 0; ci < nc; ++ci) {
        const MapFeature& mf = map_.feature(cand[static_cast<std::size_t>(ci)]);
        if (p.x() < mf.bb_min.x() - kp || p.x() > mf.bb_max.x() + kp || p.y() < mf.bb_min.y() - kp ||
            p.y() > mf.bb_max.y() + kp)
          continue;
        if (map_.closest(cand[static_cast<std::size_t>(ci)], p).distance_m < kp) { ++known; break; }
      }
    }
    if (2 * known >= o.sample_count) continue;
    int slot = -1;
    MapStatus st = MapStatus::kOk;
    if (f.kind == FeatureKind::kLine) {
      // Points near the fitted line only (outliers the fit dropped stay out of the map).
      const int m = points_near_line({w.map_points.data(), static_cast<std::size_t>(np)}, samples.front(),
                                     samples.back(), new_line_tolerance(f), {w.inliers.data(), w.inliers.size()});
      slot = map_.add_line({w.inliers.data(), static_cast<std::size_t>(m)}, scan_count_, &st);
    } else {
      slot = map_.add_curve(samples, scan_count_, &st);
    }
    if (slot < 0) {
      if (st == MapStatus::kFull) r.map_full = true;
      continue;
    }
    r.added++;
    observe_ends(f, slot, T_map_laser);
    mark_touched(slot);
    remember_recent(slot);
  }
  for (int i = 0; i < w.touched_count; ++i) {
    const int slot = w.touched[static_cast<std::size_t>(i)];
    if (map_.feature(slot).alive) merge_around(slot, r);
  }
}

void Localizer::observe_ends(const Feature& f, int slot, const Pose2& T_map_laser) {
  for (int side = 0; side < 2; ++side) {
    if (!(f.end_sigma_m[side] > 0.0f)) continue;
    Vec2 q, t_out;
    feature_end(f, side, q, t_out);
    const Vec2 p_map = T_map_laser.transform(f.end_point[static_cast<std::size_t>(side)]);
    const Vec2 out_map = T_map_laser.transform(t_out) - T_map_laser.translation();
    map_.observe_end(slot, p_map, out_map, f.end_sigma_m[side]);
  }
}

bool Localizer::line_is_wrong_shape(const MapFeature& mf, const Feature& f, std::span<const Vec2> map_points) const {
  if (mf.kind != MapFeatureKind::kLine || f.kind != FeatureKind::kCurve) return false;
  if (mf.length_m > f.length_m + params_.reshape_extra_length_m) return false;  // a long wall seen in part
  // A long wall is no column: a curve over it and a corner is a bad segmentation, not its shape.
  if (mf.length_m > params_.reshape_max_length_m) return false;
  const double off = rms_to_line(map_points, mf.ends[0], mf.ends[1]);
  return off > params_.reshape_rms_m && off > 3.0 * f.residual_rms_m;
}

int Localizer::add_map_curve(std::span<const Vec2> points, LocalizationResult& r) {
  MapStatus st = MapStatus::kOk;
  const int slot = map_.add_curve(points, scan_count_, &st);
  if (slot < 0 && st == MapStatus::kFull) r.map_full = true;  // refused: counted by the map, reported here
  return slot;
}

void Localizer::mark_touched(int slot) {
  Workspace& w = *ws_;
  if (w.touched_count < static_cast<int>(w.touched.size())) w.touched[static_cast<std::size_t>(w.touched_count++)] = slot;
}

void Localizer::add_unmapped_ends(const Observation& o, LocalizationResult& r) {
  // The observed curve's ends that no map feature explains (past a curve that has reached its
  // vertex budget) become new curves, so the map keeps growing along a long wall.
  Workspace& w = *ws_;
  const std::span<int> cand{w.candidates.data(), w.candidates.size()};
  const std::span<const Vec2> samples{o.samples.data(), static_cast<std::size_t>(o.sample_count)};
  const double kp = params_.known_point_m;
  const int nc = map_.query_points(samples, kp, cand);
  auto known = [&](const Vec2& p) {
    for (int ci = 0; ci < nc; ++ci) {
      const MapFeature& mf = map_.feature(cand[static_cast<std::size_t>(ci)]);
      if (!mf.alive || p.x() < mf.bb_min.x() - kp || p.x() > mf.bb_max.x() + kp || p.y() < mf.bb_min.y() - kp ||
          p.y() > mf.bb_max.y() + kp)
        continue;
      if (map_.closest(cand[static_cast<std::size_t>(ci)], p).distance_m < kp) return true;
    }
    return false;
  };
  int lead = 0;
  while (lead < o.sample_count && !known(o.samples[static_cast<std::size_t>(lead)])) ++lead;
  if (lead == o.sample_count) return;  // nothing known: not an extension (left as it is)
  int trail = 0;
  while (trail < o.sample_count - lead && !known(o.samples[static_cast<std::size_t>(o.sample_count - 1 - trail)])) ++trail;
  for (int end = 0; end < 2; ++end) {
    const int count = end == 0 ? lead : trail;
    const std::span<const Vec2> part = end == 0 ? samples.first(static_cast<std::size_t>(count))
                                                : samples.last(static_cast<std::size_t>(count));
    if (count < 3 || polyline_length(part) < params_.min_new_feature_length_m) continue;
    const int slot = add_map_curve(part, r);
    if (slot < 0) continue;
    r.added++;
    mark_touched(slot);
    remember_recent(slot);
  }
}

void Localizer::remember_recent(int slot) {
  Workspace& w = *ws_;
  if (w.recent_count >= params_.recent_capacity) return;  // watch list full: not watched
  w.recent[static_cast<std::size_t>(w.recent_count++)] = {slot, map_.feature(slot).id};
}

}  // namespace splam::core
