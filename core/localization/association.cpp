// Association (localizer.hpp, steps 3-4): the observed features placed at a pose and sampled;
// crude association (control points, or observed points, within d_min of a map feature from the
// map's grid), then fine association by the concordance of Fig. 5 and the end check of Fig. 6.
#include <algorithm>
#include <cmath>

#include "core/localization/localizer_internal.hpp"

namespace splam::core {

using localization::kObsSamples;

namespace {
constexpr int kCurveSamples = 32;     // samples of an observed curve
constexpr double kClosedGapM = 0.25;  // a map curve whose ends are this close is closed
}  // namespace

// The primary association: most points matched, else the best score.
int Localizer::primary_association(const Observation& o) {
  int best = 0;
  for (int ai = 1; ai < o.assoc_count; ++ai) {
    const Association& a = o.assoc[static_cast<std::size_t>(ai)];
    const Association& b = o.assoc[static_cast<std::size_t>(best)];
    if (a.points > b.points || (a.points == b.points && a.score_m < b.score_m)) best = ai;
  }
  return best;
}

void Localizer::prepare_observations(const FeatureSet& fs, const Pose2& T_map_base, bool reset_assoc) {
  Workspace& w = *ws_;
  const Pose2 T_map_laser = T_map_base * params_.T_base_laser;
  if (reset_assoc) w.obs_count = std::min(fs.count, kMaxFeatures);
  for (int i = 0; i < w.obs_count; ++i) {
    const Feature& f = fs.items[static_cast<std::size_t>(i)];
    Observation& o = w.obs[static_cast<std::size_t>(i)];
    o.feature = i;
    if (reset_assoc) o.assoc_count = 0;
    if (reset_assoc) {
      // Samples of the observed curve in the sensor frame, about every 10 cm (lines: exact and
      // cheap; curves: equal arc length).
      const double len = f.length_m > 0.0 ? f.length_m : f.curve.length();
      if (f.curve.empty()) {
        o.sample_count = 0;
      } else if (f.curve.degree() == 1 && f.curve.control_count() == 2) {
        const int n = std::clamp(static_cast<int>(std::ceil(len / 0.1)) + 1, 2, kObsSamples);
        const Vec2 a = f.curve.front(), b = f.curve.back();
        for (int k = 0; k < n; ++k)
          o.samples_laser[static_cast<std::size_t>(k)] = a + (b - a) * (static_cast<double>(k) / (n - 1));
        o.sample_count = n;
      } else {
        const double step = std::max(0.08, len / (kCurveSamples - 1));
        o.sample_count = f.curve.sample_equal_arclength(step, {o.samples_laser.data(), static_cast<std::size_t>(kCurveSamples)});
      }
      o.usable = o.sample_count >= 2 && (f.last_point - f.first_point + 1) >= params_.min_observed_points;
    }
    for (int k = 0; k < o.sample_count; ++k)
      o.samples[static_cast<std::size_t>(k)] = T_map_laser.transform(o.samples_laser[static_cast<std::size_t>(k)]);
    o.lo = o.hi = o.samples[0];
    for (int k = 1; k < o.sample_count; ++k) {
      o.lo = o.lo.cwiseMin(o.samples[static_cast<std::size_t>(k)]);
      o.hi = o.hi.cwiseMax(o.samples[static_cast<std::size_t>(k)]);
    }
    const auto cps = f.curve.control_points();
    o.ctrl_count = static_cast<int>(cps.size());
    for (int k = 0; k < o.ctrl_count; ++k)
      o.ctrl[static_cast<std::size_t>(k)] = T_map_laser.transform(cps[static_cast<std::size_t>(k)]);
  }
}

// Fig. 5 and 6 of the paper on the polylines of both curves.
bool Localizer::concordance(Observation& o, int slot, Association& a) {
  const std::span<const Vec2> obs{o.samples.data(), static_cast<std::size_t>(o.sample_count)};
  const std::span<const Vec2> mp = am_->polyline(slot);
  const double len_o = polyline_length(obs);
  const double len_m = polyline_length(mp);
  if (len_o <= 0.0 || len_m <= 0.0) return false;
  constexpr double kEndTol = 0.01;
  // A closed map curve (a column seen all round) has no ends: arc lengths wrap at its seam, and
  // the overlap runs the shorter way round.
  const double gap = (mp.front() - mp.back()).norm();
  const bool closed = len_m > 1.0 && gap < kClosedGapM;
  const double len_c = len_m + gap;  // the closed curve's length, seam included
  auto is_map_end = [&](const FeatureClosest& c) {
    return !closed && (c.at_end != 0 || c.s_m <= kEndTol || c.s_m >= len_m - kEndTol);
  };
  auto map_point = [&](double s_m) {
    if (!closed) return point_at_length(mp, s_m);
    s_m = std::fmod(s_m, len_c);
    if (s_m < 0.0) s_m += len_c;
    if (s_m <= len_m) return point_at_length(mp, s_m);
    const double u = (s_m - len_m) / std::max(gap, 1e-9);  // on the seam
    return Vec2(mp.back() + (mp.front() - mp.back()) * u);
  };
  // a: the observed start; b its closest point on the map curve.
  const FeatureClosest b = closest_on_polyline(mp, obs.front());
  double so0 = 0.0, sm0 = b.s_m;
  if (is_map_end(b)) so0 = closest_on_polyline(obs, b.point).s_m;  // c
  // d: the observed end; e its closest point on the map curve.
  const FeatureClosest e = closest_on_polyline(mp, obs.back());
  double so1 = len_o, sm1 = e.s_m;
  if (is_map_end(e)) so1 = closest_on_polyline(obs, e.point).s_m;  // f
  if (!closed && len_m < len_o && mp.size() > 2) {
    // The map curve wholly inside a longer observation (a room's wall seen all round, mapped in
    // pieces): b and e may both fall on one end of the map curve (the observation's ends are
    // near each other, at the door). Then the overlap runs between the map curve's ends, c and f.
    // (Curves only: a short map line inside a long observed one is as often a cabinet before
    // the wall.)
    const FeatureClosest c0 = closest_on_polyline(obs, mp.front());
    const FeatureClosest c1 = closest_on_polyline(obs, mp.back());
    if (c0.at_end == 0 && c1.at_end == 0 && c0.distance_m < params_.d_min_m && c1.distance_m < params_.d_min_m &&
        std::abs(c1.s_m - c0.s_m) > so1 - so0) {
      so0 = std::min(c0.s_m, c1.s_m);
      so1 = std::max(c0.s_m, c1.s_m);
      sm0 = c0.s_m <= c1.s_m ? 0.0 : len_m;
      sm1 = len_m - sm0;
    }
  }
  if (so1 - so0 < params_.min_overlap_m) return false;
  bool forward = sm1 >= sm0;
  double lm = std::abs(sm1 - sm0);
  if (closed) {
    const double fw = std::fmod(sm1 - sm0 + len_c, len_c);  // going forward from b to e
    forward = fw <= 0.5 * len_c;
    lm = forward ? fw : len_c - fw;
  }
  double lo = so1 - so0;
  if (lm < params_.min_overlap_m) return false;
  // Equal arc lengths: trim the longer at both ends when they differ by more than l_max.
  if (std::abs(lo - lm) > params_.l_max_m) {
    if (lo > lm) {
      const double cut = 0.5 * (lo - lm);
      so0 += cut;
      so1 -= cut;
      lo = lm;
    } else {
      const double cut = 0.5 * (lm - lo);
      if (forward) { sm0 += cut; sm1 -= cut; } else { sm0 -= cut; sm1 += cut; }
      if (closed && forward && sm1 < sm0) sm1 += len_c;  // still the forward way round
      if (closed && !forward && sm1 > sm0) sm1 -= len_c;
      lm = lo;
    }
  }
  // Fig. 6: each end of the (trimmed) observed part close to the matching end of the map part.
  const Vec2 o0 = point_at_length(obs, so0), o1 = point_at_length(obs, so1);
  const Vec2 m0 = map_point(sm0), m1 = map_point(sm1);
  const double d0 = (o0 - m0).norm(), d1 = (o1 - m1).norm();
  if (d0 > params_.end_check_m || d1 > params_.end_check_m) return false;
  // Score: mean distance of the overlapping observed samples to the map curve.
  double sum = 0.0;
  int n = 0;
  double acc = 0.0;
  int hint = -1;
  for (int k = 0; k < o.sample_count; ++k) {
    if (k > 0) acc += (obs[static_cast<std::size_t>(k)] - obs[static_cast<std::size_t>(k - 1)]).norm();
    if (acc < so0 - 1e-9 || acc > so1 + 1e-9) continue;
    const FeatureClosest c = closest_on_polyline(mp, obs[static_cast<std::size_t>(k)], hint);
    hint = closed ? -1 : c.segment;  // a local search cannot step across a closed curve's seam
    sum += c.distance_m;
    ++n;
  }
  if (n == 0) return false;
  a.slot = slot;
  a.score_m = sum / n;
  a.overlap_m = std::min(lo, lm);
  a.points = 0;
  return a.score_m <= params_.d_min_m;
}

void Localizer::associate() {
  Workspace& w = *ws_;
  const double dmin = params_.d_min_m;
  const std::span<int> cand{w.candidates.data(), static_cast<std::size_t>(params_.max_candidates)};
  for (int oi = 0; oi < w.obs_count; ++oi) {
    Observation& o = w.obs[static_cast<std::size_t>(oi)];
    o.assoc_count = 0;
    if (!o.usable) continue;
    const int nc = am_->query_points({o.samples.data(), static_cast<std::size_t>(o.sample_count)}, dmin, cand);
    for (int ci = 0; ci < nc; ++ci) {
      const int slot = cand[static_cast<std::size_t>(ci)];
      const MapFeature& mf = am_->feature(slot);
      if (!mf.alive || mf.first_scan < assoc_first_lo_ || mf.first_scan > assoc_first_hi_) continue;
      if (mf.bb_min.x() > o.hi.x() + dmin || mf.bb_max.x() < o.lo.x() - dmin || mf.bb_min.y() > o.hi.y() + dmin ||
          mf.bb_max.y() < o.lo.y() - dmin)
        continue;
      // Crude: control points closer than d_min (the paper) ...
      bool crude = false;
      const auto mcp = mf.curve.control_points();
      for (int i = 0; i < o.ctrl_count && !crude; ++i)
        for (const Vec2& q : mcp)
          if ((o.ctrl[static_cast<std::size_t>(i)] - q).squaredNorm() < dmin * dmin) { crude = true; break; }
      // ... or, for a long map feature seen in part, observed points within d_min of its curve.
      if (!crude) {
        const std::span<const Vec2> mp = am_->polyline(slot);
        int near = 0;
        const int stride = std::max(1, o.sample_count / 8);
        for (int k = 0; k < o.sample_count && near < 3; k += stride)
          if (closest_on_polyline(mp, o.samples[static_cast<std::size_t>(k)]).distance_m < dmin) ++near;
        crude = near >= 2;
      }
      if (!crude) continue;
      Association a;
      if (!concordance(o, slot, a)) continue;
      // Keep the best max_associations by score.
      if (o.assoc_count < params_.max_associations) {
        o.assoc[static_cast<std::size_t>(o.assoc_count++)] = a;
      } else {
        int worst = 0;
        for (int k = 1; k < o.assoc_count; ++k)
          if (o.assoc[static_cast<std::size_t>(k)].score_m > o.assoc[static_cast<std::size_t>(worst)].score_m) worst = k;
        if (a.score_m < o.assoc[static_cast<std::size_t>(worst)].score_m) o.assoc[static_cast<std::size_t>(worst)] = a;
      }
    }
  }
}

}  // namespace splam::core
