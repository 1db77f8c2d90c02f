#include "core/relocalization/global_matcher.hpp"

#include <Eigen/Cholesky>
#include <algorithm>
#include <cmath>
#include <numbers>

namespace splam::core {

namespace {
inline double cross(const Vec2& a, const Vec2& b) { return a.x() * b.y() - a.y() * b.x(); }
inline Vec2 perp(const Vec2& v) { return {-v.y(), v.x()}; }

// The localizer's robust kernel (Huber), as a cost.
inline double huber_cost(double d, double k) { return d <= k ? 0.5 * d * d : k * (d - 0.5 * k); }

inline std::uint32_t mix(std::int32_t a, std::int32_t b, std::int32_t c) {
  std::uint32_t h = static_cast<std::uint32_t>(a) * 73856093u ^ static_cast<std::uint32_t>(b) * 19349663u ^
                    static_cast<std::uint32_t>(c) * 83492791u;
  h ^= h >> 15;
  h *= 0x2c1b3c6du;
  h ^= h >> 12;
  return h;
}

// The largest distance of a spline's control points from its chord (the curve lies in their hull).
double control_deviation(const BSpline2& c) {
  const Vec2 a = c.front(), b = c.back();
  const Vec2 d = b - a;
  const double l = d.norm();
  if (l < 1e-9) return 1e9;
  double worst = 0.0;
  for (const Vec2& p : c.control_points()) worst = std::max(worst, std::abs(cross(d, p - a)) / l);
  return worst;
}
}  // namespace

const char* reloc_status_name(RelocStatus s) {
  switch (s) {
    case RelocStatus::kAccepted: return "accepted";
    case RelocStatus::kAmbiguous: return "ambiguous";
    case RelocStatus::kNotFound: return "not_found";
  }
  return "?";
}

GlobalMatcher::GlobalMatcher(const GlobalMatcherParams& params) : params_(params), index_(params.index) {
  int cap = 1;
  while (cap < std::max(params_.vote_capacity, 16)) cap <<= 1;
  params_.vote_capacity = cap;
  lines_.resize(static_cast<std::size_t>(kMaxFeatures));
  ends_.resize(static_cast<std::size_t>(2 * kMaxFeatures));
  points_.resize(static_cast<std::size_t>(std::max(params_.max_points, 1)));
  votes_.resize(static_cast<std::size_t>(cap));
  for (Vote& v : votes_) v.used = false;
  used_.resize(static_cast<std::size_t>(cap));
  candidates_.resize(static_cast<std::size_t>(std::max(params_.max_candidates, 1)));
  refined_.resize(static_cast<std::size_t>(std::max(params_.refine_count, 1)));
}

void GlobalMatcher::collect_lines(const FeatureSet& fs, GlobalMatchResult& r) {
  const Pose2& T = params_.T_base_laser;
  line_count_ = 0;
  end_count_ = 0;
  for (const Feature& f : fs.features()) {
    for (int side = 0; side < 2 && end_count_ < params_.max_observed_ends; ++side) {
      if (!(f.end_sigma_m[static_cast<std::size_t>(side)] > 0.0f) || f.end_kind[side] != EndKind::kWallEnd) continue;
      if (f.length_m < params_.min_observed_length_m) continue;
      Vec2 q, out;
      feature_end(f, side, q, out);
      const Vec2 out_b = T.transform(out) - T.translation();
      ends_[static_cast<std::size_t>(end_count_++)] = {T.transform(f.end_point[static_cast<std::size_t>(side)]),
                                                       std::atan2(out_b.y(), out_b.x()), f.length_m};
    }
    if (f.curve.control_count() < 2) continue;
    if (f.kind == FeatureKind::kCurve && control_deviation(f.curve) > params_.observed_straight_m) continue;
    Vec2 a = f.curve.front(), b = f.curve.back();
    const Vec2 d = (b - a).normalized();
    ObsLine l;
    // A located true wall end replaces the fitted end (the last beam on the wall falls short of it).
    for (int side = 0; side < 2; ++side) {
      if (!(f.end_sigma_m[static_cast<std::size_t>(side)] > 0.0f) || f.end_kind[side] != EndKind::kWallEnd) continue;
      const Vec2 e = f.end_point[static_cast<std::size_t>(side)];
      const Vec2 on = a + d * d.dot(e - a);
      if (side == 0) {
        l.end_a = true;
        a = on;
      } else {
        l.end_b = true;
        b = on;
      }
    }
    l.a = T.transform(a);
    l.b = T.transform(b);
    l.length = (l.b - l.a).norm();
    if (l.length < params_.min_observed_length_m) continue;
    lines_[static_cast<std::size_t>(line_count_++)] = l;
  }
  // The longest lines locate best and are the likeliest to be in the map.
  const int keep = std::min(line_count_, params_.max_observed_lines);
  std::partial_sort(lines_.begin(), lines_.begin() + keep, lines_.begin() + line_count_,
                    [](const ObsLine& x, const ObsLine& y) { return x.length > y.length; });
  line_count_ = keep;
  r.observed_lines = keep;
  r.observed_ends = end_count_;
}

void GlobalMatcher::match_ends(GlobalMatchResult& r) {
  for (int i = 0; i < end_count_; ++i) {
    const ObsEnd& o = ends_[static_cast<std::size_t>(i)];
    for (const EndEntry& m : index_.ends()) {
      if (o.length > m.length_m + params_.extent_tolerance_m || !index_.valid(m)) continue;
      const double th = wrap_angle(m.out_th_rad - o.out_th);
      const double c = std::cos(th), s = std::sin(th);
      ++r.end_matches;
      vote(Pose2{m.p.x() - (c * o.p.x() - s * o.p.y()), m.p.y() - (s * o.p.x() + c * o.p.y()), th},
           params_.end_vote_weight, r);
    }
  }
}

void GlobalMatcher::collect_points(const FeatureSet& fs) {
  const int n = fs.point_count;
  const double stride = std::max(1.0, static_cast<double>(n) / params_.max_points);
  point_count_ = 0;
  laser_origin_ = params_.T_base_laser.translation();
  for (double k = 0.0; k < n && point_count_ < params_.max_points; k += stride)
    points_[static_cast<std::size_t>(point_count_++)] =
        params_.T_base_laser.transform(fs.points[static_cast<std::size_t>(static_cast<int>(k))]);
}

void GlobalMatcher::vote(const Pose2& T, double weight, GlobalMatchResult& r) {
  const auto ix = static_cast<std::int32_t>(std::floor(T.x_m / params_.vote_cell_m));
  const auto iy = static_cast<std::int32_t>(std::floor(T.y_m / params_.vote_cell_m));
  const auto ith = static_cast<std::int32_t>(std::floor(T.th_rad / params_.vote_cell_rad));
  const std::uint32_t mask = static_cast<std::uint32_t>(params_.vote_capacity) - 1u;
  std::uint32_t h = mix(ix, iy, ith) & mask;
  for (int probe = 0; probe < 64; ++probe, h = (h + 1u) & mask) {
    Vote& v = votes_[h];
    if (!v.used) {
      // Past half full the table probes long: the rest of the votes are dropped (counted).
      if (used_count_ * 2 >= params_.vote_capacity) break;
      v = Vote{ix, iy, ith, 0.0f, 0.0f, 0.0f, 0.0f, 0.0f, true};
      used_[static_cast<std::size_t>(used_count_++)] = static_cast<int>(h);
    } else if (v.ix != ix || v.iy != iy || v.ith != ith) {
      continue;
    }
    v.weight += static_cast<float>(weight);
    v.sx += static_cast<float>(weight * (T.x_m - ix * params_.vote_cell_m));
    v.sy += static_cast<float>(weight * (T.y_m - iy * params_.vote_cell_m));
    v.sc += static_cast<float>(weight * std::cos(T.th_rad));
    v.ss += static_cast<float>(weight * std::sin(T.th_rad));
    return;
  }
  ++r.votes_dropped;
}

void GlobalMatcher::match_pair(const ObsLine& l1, const ObsLine& l2, GlobalMatchResult& r) {
  const Vec2 e1 = l1.b - l1.a, e2 = l2.b - l2.a;
  const Vec2 d1 = e1.normalized(), d2 = e2.normalized();
  const double c = cross(d1, d2);
  if (std::abs(c) < std::sin(params_.index.min_pair_angle_rad)) return;
  const Vec2 x = l1.a + d1 * (cross(l2.a - l1.a, d2) / c);
  struct Side {
    Vec2 u;
    double lo, hi;
    bool end_lo, end_hi;
  };
  ++r.observed_pairs;
  const double tol_a = params_.pair_angle_tolerance_rad, tol_e = params_.extent_tolerance_m,
               tol_end = params_.end_tolerance_m;
  // Every direction of each line: the observed part of a wall may lie on either side of the map
  // pair's intersection (a wall running through a T junction).
  for (int sg = 0; sg < 4; ++sg) {
    const double s1 = (sg & 1) ? -1.0 : 1.0, s2 = (sg & 2) ? -1.0 : 1.0;
    auto side = [&](const ObsLine& l, const Vec2& d, double s) {
      const Vec2 u = s * d;
      const double pa = u.dot(l.a - x), pb = u.dot(l.b - x);
      return pa <= pb ? Side{u, pa, pb, l.end_a, l.end_b} : Side{u, pb, pa, l.end_b, l.end_a};
    };
    Side o1 = side(l1, d1, s1), o2 = side(l2, d2, s2);
    double alpha = std::atan2(cross(o1.u, o2.u), o1.u.dot(o2.u));
    if (alpha < 0.0) {
      std::swap(o1, o2);
      alpha = -alpha;
    }
    const double th1 = std::atan2(o1.u.y(), o1.u.x());
    const int b0 = index_.bucket_of(alpha - tol_a), b1 = index_.bucket_of(alpha + tol_a);
    for (int b = b0; b <= b1; ++b) {
      for (const RelocIndex::PairEntry& e : index_.bucket(b)) {
        const LinePair& m = e.pair;
        if (std::abs(m.alpha_rad - alpha) > tol_a) continue;
        // The observed parts inside the map's lines, the located wall ends at the map's ends.
        if (o1.lo < m.lo1 - tol_e || o1.hi > m.hi1 + tol_e || o2.lo < m.lo2 - tol_e || o2.hi > m.hi2 + tol_e) continue;
        if ((o1.end_lo && std::abs(o1.lo - m.lo1) > tol_end) || (o1.end_hi && std::abs(o1.hi - m.hi1) > tol_end) ||
            (o2.end_lo && std::abs(o2.lo - m.lo2) > tol_end) || (o2.end_hi && std::abs(o2.hi - m.hi2) > tol_end))
          continue;
        if (!index_.valid(e)) continue;
        const double th = wrap_angle(m.th1_rad - th1);
        const double ct = std::cos(th), st = std::sin(th);
        const Pose2 T{m.x.x() - (ct * x.x() - st * x.y()), m.x.y() - (st * x.x() + ct * x.y()), th};
        ++r.pair_matches;
        // Pairs whose true ends agree are far less likely by chance.
        const int ends = static_cast<int>(o1.end_lo) + o1.end_hi + o2.end_lo + o2.end_hi;
        vote(T, 1.0 + ends, r);
      }
    }
  }
}

bool GlobalMatcher::distinct(const Pose2& a, const Pose2& b) const {
  return std::hypot(a.x_m - b.x_m, a.y_m - b.y_m) > params_.distinct_m ||
         std::abs(wrap_angle(a.th_rad - b.th_rad)) > params_.distinct_rad;
}

RelocHypothesis GlobalMatcher::score(const Pose2& T, bool all_points) const {
  RelocHypothesis h;
  h.T_map_base = T;
  if (point_count_ == 0) return h;
  const int stride = all_points ? 1 : std::max(1, point_count_ / std::max(params_.score_points, 1));
  const double gate = params_.index.gate_m, k = params_.huber_m;
  const double cost_gate = huber_cost(gate, k);
  const double c = std::cos(T.th_rad), s = std::sin(T.th_rad);
  const bool see_through = all_points && params_.see_through;
  const Vec2 origin = T.transform(laser_origin_);
  double cost = 0.0, ss = 0.0;
  int n = 0, in = 0, support = 0;
  for (int i = 0; i < point_count_; i += stride) {
    const Vec2& p = points_[static_cast<std::size_t>(i)];
    const Vec2 pm(T.x_m + c * p.x() - s * p.y(), T.y_m + s * p.x() + c * p.y());
    const NearestSegment ns = index_.nearest(pm);
    ++n;
    if (!ns.found) {
      cost += 1.0;
      continue;
    }
    if (see_through) {
      const Vec2 ray = pm - origin;
      const double len = ray.norm();
      if (len > params_.see_through_margin_m &&
          index_.blocked(origin, origin + ray * ((len - params_.see_through_margin_m) / len))) {
        cost += 1.0;
        continue;
      }
    }
    cost += huber_cost(ns.distance_m, k) / cost_gate;
    ss += ns.distance_m * ns.distance_m;
    ++in;
    support += ns.distance_m < params_.support_m ? 1 : 0;
  }
  h.fit = 1.0 - cost / n;
  h.support = static_cast<double>(support) / n;
  h.rms_m = in > 0 ? std::sqrt(ss / in) : 0.0;
  return h;
}

Pose2 GlobalMatcher::refine(const Pose2& seed) const {
  Pose2 T = seed;
  double gate = params_.index.gate_m;
  const double k = params_.huber_m;
  for (int it = 0; it < params_.refine_iterations; ++it) {
    Eigen::Matrix3d H = Eigen::Matrix3d::Zero();
    Eigen::Vector3d g = Eigen::Vector3d::Zero();
    double ss = 0.0, wsum = 0.0;
    int n = 0;
    const double c = std::cos(T.th_rad), s = std::sin(T.th_rad);
    const Vec2 t(T.x_m, T.y_m);
    for (int i = 0; i < point_count_; ++i) {
      const Vec2& p = points_[static_cast<std::size_t>(i)];
      const Vec2 pm(t.x() + c * p.x() - s * p.y(), t.y() + s * p.x() + c * p.y());
      const NearestSegment ns = index_.nearest(pm);
      if (!ns.found || ns.at_end) continue;  // past a curve's end: no information (as the localizer)
      const double r = ns.normal.dot(pm - ns.point);
      const double ar = std::abs(r);
      if (ar > gate) continue;
      const double w = ar <= k ? 1.0 : k / ar;
      const Eigen::Vector3d J(ns.normal.x(), ns.normal.y(), ns.normal.dot(perp(pm - t)));
      H.noalias() += w * J * J.transpose();
      g.noalias() += w * r * J;
      ss += w * r * r;
      wsum += w;
      ++n;
    }
    if (n < 6) break;
    // A little damping: along a corridor the points say nothing, and the seed stays there.
    H += (1e-6 * H.trace() + 1e-9) * Eigen::Matrix3d::Identity();
    const Eigen::Vector3d dx = -H.ldlt().solve(g);
    T.x_m += dx(0);
    T.y_m += dx(1);
    T.th_rad = wrap_angle(T.th_rad + dx(2));
    const double rms = std::sqrt(ss / std::max(wsum, 1e-9));
    gate = std::max(params_.gate_min_m, std::min(gate, 4.0 * rms + 0.02));
    if (std::hypot(dx(0), dx(1)) < 1e-4 && std::abs(dx(2)) < 1e-5) break;
  }
  return T;
}

GlobalMatchResult GlobalMatcher::match(const FeatureSet& fs) {
  GlobalMatchResult r;
  refined_count_ = 0;
  collect_lines(fs, r);
  collect_points(fs);
  // 1-2. Pair lookups and votes.
  for (int i = 0; i < used_count_; ++i) votes_[static_cast<std::size_t>(used_[static_cast<std::size_t>(i)])].used = false;
  used_count_ = 0;
  for (int i = 0; i < line_count_; ++i)
    for (int j = i + 1; j < line_count_; ++j)
      match_pair(lines_[static_cast<std::size_t>(i)], lines_[static_cast<std::size_t>(j)], r);
  match_ends(r);
  r.vote_cells = used_count_;
  if (used_count_ == 0 || point_count_ == 0) return r;

  // 3. The best voted cells, scored coarsely.
  const int nc = std::min(used_count_, params_.max_candidates);
  auto by_weight = [&](int a, int b) {
    return votes_[static_cast<std::size_t>(a)].weight > votes_[static_cast<std::size_t>(b)].weight;
  };
  std::partial_sort(used_.begin(), used_.begin() + nc, used_.begin() + used_count_, by_weight);
  for (int i = 0; i < nc; ++i) {
    const Vote& v = votes_[static_cast<std::size_t>(used_[static_cast<std::size_t>(i)])];
    const Pose2 T{v.ix * params_.vote_cell_m + v.sx / v.weight, v.iy * params_.vote_cell_m + v.sy / v.weight,
                  std::atan2(v.ss, v.sc)};
    Candidate& cd = candidates_[static_cast<std::size_t>(i)];
    cd.T = T;
    cd.votes = v.weight;
    cd.h = score(T, false);
    cd.h.votes = v.weight;
  }
  r.candidates = nc;
  std::sort(candidates_.begin(), candidates_.begin() + nc,
            [](const Candidate& a, const Candidate& b) { return a.h.fit > b.h.fit; });

  // The best few distinct places, refined and scored with all points.
  for (int i = 0; i < nc; ++i) candidates_[static_cast<std::size_t>(i)].kept = false;
  for (int i = 0; i < nc && refined_count_ < params_.refine_count; ++i) {
    const Candidate& cd = candidates_[static_cast<std::size_t>(i)];
    bool fresh = true;
    for (int j = 0; j < i && fresh; ++j)
      fresh = !candidates_[static_cast<std::size_t>(j)].kept || distinct(cd.T, candidates_[static_cast<std::size_t>(j)].T);
    candidates_[static_cast<std::size_t>(i)].kept = fresh;
    if (!fresh) continue;
    RelocHypothesis h = score(refine(cd.T), true);
    h.votes = cd.votes;
    refined_[static_cast<std::size_t>(refined_count_++)] = h;
  }
  std::sort(refined_.begin(), refined_.begin() + refined_count_,
            [](const RelocHypothesis& a, const RelocHypothesis& b) { return a.fit > b.fit; });
  // Two candidates refined to the same place are one hypothesis.
  int kept = 0;
  for (int i = 0; i < refined_count_; ++i) {
    bool fresh = true;
    for (int j = 0; j < kept && fresh; ++j)
      fresh = distinct(refined_[static_cast<std::size_t>(i)].T_map_base, refined_[static_cast<std::size_t>(j)].T_map_base);
    if (fresh) refined_[static_cast<std::size_t>(kept++)] = refined_[static_cast<std::size_t>(i)];
  }
  refined_count_ = kept;
  r.hypotheses = kept;

  // 4. The verdict.
  r.best = refined_[0];
  r.has_runner_up = kept > 1;
  if (r.has_runner_up) r.runner_up = refined_[1];
  if (r.best.fit < params_.min_fit) {
    r.status = RelocStatus::kNotFound;
  } else if (r.has_runner_up && r.runner_up.fit >= params_.min_fit &&
             1.0 - r.runner_up.fit < params_.miss_ratio * std::max(1.0 - r.best.fit, params_.miss_floor)) {
    r.status = RelocStatus::kAmbiguous;
  } else {
    // Alone but weak: most of the scan unexplained, the true place likely not among the hypotheses.
    r.status = r.best.fit >= params_.accept_fit ? RelocStatus::kAccepted : RelocStatus::kNotFound;
  }
  return r;
}

}  // namespace splam::core
