// Ends (paper section 3, and what association needs of them): how each feature's end came about
// (a wall end, an occlusion, the field of view), and where a wall really ends (a corner with
// the neighbouring feature, or an end the next beam sees past), with its uncertainty.
#include "core/features/extractor_internal.hpp"

namespace splam::core {

namespace extraction {

// The nearest beam with a point beyond the end decides.
EndKind ExtractionPass::end_kind(int point_index, int dir) const {
  const Workspace& w = w_;
  const FeatureParams& P = params_;
  const FeatureSet& out = out_;
  const int beam = out.point_beam[point_index];
  const double r_end = range_of(point_index);
  for (int s = 1; s <= P.end_search_beams; ++s) {
    const int j = beam + dir * s;
    if (j < 0 || j >= beam_count_) return EndKind::kFieldOfView;
    const int k = w.beam_point[j];
    if (k < 0) continue;
    return range_of(k) < r_end - P.end_occlusion_margin_m ? EndKind::kOcclusion : EndKind::kWallEnd;
  }
  // Nothing in range beyond the end (no return, out of range, error): the wall may go on
  // where the sensor cannot see, so it is not a known wall end.
  return EndKind::kFieldOfView;
}

}  // namespace extraction

namespace {

inline double cross2(const Vec2& a, const Vec2& b) { return a.x() * b.y() - a.y() * b.x(); }

/// Where the ray from the sensor through p cuts the line q + mu t: mu, and the range along the
/// ray; false when the ray runs within asin(min_sin) of the line's direction.
bool cut_line(const Vec2& p, const Vec2& q, const Vec2& t, double min_sin, double& mu, double& range) {
  const double r = p.norm();
  if (r < 1e-9) return false;
  const Vec2 u = p / r;
  const double den = cross2(u, t);  // |sin| of the angle between ray and line
  if (std::abs(den) < min_sin) return false;
  // lambda u = q + mu t  =>  lambda = cross(q, t) / cross(u, t), mu = cross(q, u) / cross(u, t)
  range = cross2(q, t) / den;
  mu = cross2(q, u) / den;
  return range > 0.0;
}

}  // namespace

void feature_end(const Feature& f, int side, Vec2& q, Vec2& t_out) {
  if (side == 0) {
    q = f.curve.front();
    t_out = -f.curve.derivative(f.curve.u_min());
  } else {
    q = f.curve.back();
    t_out = f.curve.derivative(f.curve.u_max());
  }
  const double n = t_out.norm();
  t_out = n > 1e-12 ? Vec2(t_out / n) : Vec2::UnitX();
}

void FeatureExtractor::locate_wall_ends(FeatureSet& out) {
  Workspace& w = *ws_;
  const FeatureParams& P = params_;
  // Which feature ends at each point (corners: the neighbour's end is the next point beyond).
  std::fill(w.end_owner.begin(), w.end_owner.begin() + out.point_count, -1);
  for (int i = 0; i < out.count; ++i) {
    const Feature& f = out.items[static_cast<std::size_t>(i)];
    w.end_owner[f.first_point] = 2 * i;
    w.end_owner[f.last_point] = 2 * i + 1;
  }
  // How far the wall's fitted end lies off the wall (perpendicular): a line's end is known to
  // 2 sigma / sqrt(n) from n points; a curve's end only from its last few points.
  const auto end_perp_sigma = [&](const Feature& g, int g_side) {
    const int n = g.last_point - g.first_point + 1;
    const int n_eff = g.kind == FeatureKind::kCurve ? std::min(n, P.wall_end_curve_points) : n;
    const Vec2& pe = out.points[static_cast<std::size_t>(g_side == 0 ? g.first_point : g.last_point)];
    return 2.0 * sigma_m(pe.norm()) / std::sqrt(static_cast<double>(std::max(n_eff, 1)));
  };
  for (int i = 0; i < out.count; ++i) {
    Feature& f = out.items[static_cast<std::size_t>(i)];
    f.end_sigma_m = {0.0f, 0.0f};
    if (f.curve.empty() || f.length_m < P.wall_end_min_length_m) continue;
    if (f.kind == FeatureKind::kCurve) {
      // Circumradius of the ends and the middle: R = abc / (4 area).
      const Vec2 a = f.curve.front(), b = f.curve.eval(0.5 * (f.curve.u_min() + f.curve.u_max())), c = f.curve.back();
      const double area2 = std::abs(cross2(b - a, c - a));
      const double abc = (b - a).norm() * (c - b).norm() * (a - c).norm();
      if (area2 > 0.0 && abc / (2.0 * area2) < P.wall_end_min_radius_m) continue;
    }
    for (int side = 0; side < 2; ++side) {
      if (f.end_kind[side] == EndKind::kOcclusion) continue;
      const int k_end = side == 0 ? f.first_point : f.last_point;
      const int dir = side == 0 ? -1 : +1;
      const int beam = out.point_beam[k_end];
      const int j1 = beam + dir;
      if (j1 < 0 || j1 >= w.beam_count) continue;  // the scan's edge
      int k_next = -1;
      for (int s = 1; s <= P.end_search_beams && k_next < 0; ++s) {
        const int j = beam + dir * s;
        if (j < 0 || j >= w.beam_count) break;
        k_next = w.beam_point[j];
      }
      Vec2 q, t;
      feature_end(f, side, q, t);
      // A corner: the neighbour starts at the next point and turns away.
      const int owner = k_next >= 0 ? w.end_owner[k_next] : -1;
      if (owner >= 0 && owner / 2 != i) {
        const Feature& h = out.items[static_cast<std::size_t>(owner / 2)];
        Vec2 qh, th;
        feature_end(h, owner % 2, qh, th);
        const double sn = cross2(t, th);
        if (std::abs(sn) >= std::sin(P.corner_min_angle_rad)) {
          // q + a t = qh + b th
          const double a = cross2(qh - q, th) / sn;
          const double b = cross2(qh - q, t) / sn;
          if (std::abs(a) <= P.corner_max_offset_m && std::abs(b) <= P.corner_max_offset_m) {
            f.end_point[side] = q + a * t;
            // Along this wall, the corner moves with the other wall's offset / sin and this
            // wall's own offset / tan of the angle between them.
            double var = P.wall_end_sigma_floor_m * P.wall_end_sigma_floor_m;
            if (P.wall_end_fit_sigma) {
              const double sh = end_perp_sigma(h, owner % 2), sf = end_perp_sigma(f, side);
              const double cs = t.dot(th);
              var += (sh * sh + sf * sf * cs * cs) / (sn * sn);
            }
            f.end_sigma_m[side] = static_cast<float>(std::sqrt(var));
          }
          continue;
        }
      }
      // Seen past: the first beam beyond hits something beyond where the wall, going on, would
      // be, or nothing at all where the wall would be in range.
      double mu_last = 0.0, r_last = 0.0, mu_next = 0.0, r_next = 0.0;
      if (!cut_line(out.points[static_cast<std::size_t>(k_end)], q, t, P.wall_end_min_sin, mu_last, r_last)) continue;
      const int k1 = w.beam_point[j1];
      if (k1 >= 0) {
        const Vec2& p_next = out.points[static_cast<std::size_t>(k1)];
        if (!cut_line(p_next, q, t, P.wall_end_min_sin, mu_next, r_next)) continue;
        if (p_next.norm() < r_next + std::max(P.wall_end_margin_m, 3.0 * sigma_m(r_next))) continue;
      } else {
        if (!w.have_rays || !w.beam_free[j1]) continue;  // an error code: unknown
        const double a1 = w.angle_min_rad + j1 * w.angle_step_rad;
        if (!cut_line(Vec2(std::cos(a1), std::sin(a1)), q, t, P.wall_end_min_sin, mu_next, r_next)) continue;
        if (r_next > w.free_range_m - std::max(P.wall_end_margin_m, 3.0 * sigma_m(r_next))) continue;
      }
      const double gap = mu_next - mu_last;
      if (gap <= 0.0 || gap > P.wall_end_max_gap_m) continue;
      const double mu = std::max(0.0, 0.5 * (mu_last + mu_next));
      f.end_point[side] = q + mu * t;
      double var = gap * gap / 12.0 + P.wall_end_sigma_floor_m * P.wall_end_sigma_floor_m;
      if (P.wall_end_fit_sigma) {
        // The beams cut the fitted wall: its offset moves the cuts along it by offset / tan of
        // the beam's incidence (a grazing view locates the end poorly).
        const Vec2 u = out.points[static_cast<std::size_t>(k_end)].normalized();
        const double sn = std::abs(cross2(u, t));
        const double cot = std::sqrt(std::max(0.0, 1.0 - sn * sn)) / sn;
        const double sp = end_perp_sigma(f, side) * cot;
        var += sp * sp;
      }
      f.end_sigma_m[side] = static_cast<float>(std::sqrt(var));
    }
  }
}

}  // namespace splam::core
