#include "core/planner/localizability.hpp"

#include <Eigen/Eigenvalues>
#include <algorithm>
#include <cmath>
#include <limits>
#include <numbers>

namespace splam::core {

namespace {
constexpr double kPi = std::numbers::pi;
// A curve's vertices lie 5 cm apart; every fourth is close enough for expected information.
constexpr int kCurveStride = 4;
// An expected observation of a mark has about the beams' gap as its own sigma.
constexpr double kEndObservationSigma_m = 0.02;
Vec2 perp(const Vec2& v) { return {-v.y(), v.x()}; }
}  // namespace

LocalizabilityModel::LocalizabilityModel(const PlannerParams& params, int max_segments, int max_marks)
    : params_(params) {
  segments_.resize(static_cast<std::size_t>(std::max(1, max_segments)));
  marks_.resize(static_cast<std::size_t>(std::max(1, max_marks)));
  range_.resize(static_cast<std::size_t>(std::max(1, params_.score_beams)));
  seg_of_.resize(range_.size());
}

void LocalizabilityModel::gather(const FeatureMap& map, const Vec2& center, double radius_m) {
  n_segments_ = 0;
  n_marks_ = 0;
  const Vec2 lo = center - Vec2(radius_m, radius_m), hi = center + Vec2(radius_m, radius_m);
  auto push = [&](const Vec2& a, const Vec2& b) {
    const Vec2 d = b - a;
    const double len = d.norm();
    if (len < 1e-6) return;
    if (n_segments_ >= static_cast<int>(segments_.size())) {
      ++truncated_;
      return;
    }
    segments_[static_cast<std::size_t>(n_segments_++)] = {a, b, perp(d / len)};
  };
  for (int s = 0; s < map.slot_count(); ++s) {
    const MapFeature& f = map.feature(s);
    if (!f.alive) continue;
    if (f.bb_max.x() < lo.x() || f.bb_min.x() > hi.x() || f.bb_max.y() < lo.y() || f.bb_min.y() > hi.y()) continue;
    const std::span<const Vec2> poly = map.polyline(s);
    const int n = static_cast<int>(poly.size());
    if (n < 2) continue;
    const int stride = f.kind == MapFeatureKind::kCurve ? kCurveStride : 1;
    int prev = 0;
    for (int i = stride; i < n + stride - 1; i += stride) {
      const int j = std::min(i, n - 1);
      push(poly[static_cast<std::size_t>(prev)], poly[static_cast<std::size_t>(j)]);
      prev = j;
      if (j == n - 1) break;
    }
    for (const EndMark& m : f.marks) {
      if (m.weight <= 0.0) continue;
      if (n_marks_ >= static_cast<int>(marks_.size())) {
        ++truncated_;
        continue;
      }
      marks_[static_cast<std::size_t>(n_marks_++)] = {m.p, m.out, m.variance_m2()};
    }
  }
}

double LocalizabilityModel::beam_angle(const Pose2& T_map_base, int k) const {
  const int nb = static_cast<int>(range_.size());
  return T_map_base.th_rad - 0.5 * params_.fov_rad + params_.fov_rad * (k + 0.5) / nb;
}

LocalizabilityEval LocalizabilityModel::evaluate(const Pose2& T_map_base, std::span<float> hit_range_m) const {
  LocalizabilityEval e;
  const int nb = static_cast<int>(range_.size());
  const Vec2 o = T_map_base.translation();
  const double step = params_.fov_rad / nb;
  const double start = T_map_base.th_rad - 0.5 * params_.fov_rad;
  std::fill(range_.begin(), range_.end(), static_cast<float>(kLaserRange_m));
  std::fill(seg_of_.begin(), seg_of_.end(), -1);
  // Each segment is tested only against the beams between its ends' bearings.
  for (int si = 0; si < n_segments_; ++si) {
    const Segment& sg = segments_[static_cast<std::size_t>(si)];
    const Vec2 da = sg.a - o, db = sg.b - o;
    // Quick reject: both ends beyond the range on the same side is not enough; use the distance
    // from o to the segment.
    const Vec2 ab = sg.b - sg.a;
    const double t = std::clamp(-da.dot(ab) / std::max(ab.squaredNorm(), 1e-12), 0.0, 1.0);
    if ((da + t * ab).norm() > kLaserRange_m) continue;
    double ta = wrap_angle(std::atan2(da.y(), da.x()) - start);
    double tb = wrap_angle(std::atan2(db.y(), db.x()) - start);
    if (ta < 0.0) ta += 2.0 * kPi;
    if (tb < 0.0) tb += 2.0 * kPi;
    double a0 = std::min(ta, tb), a1 = std::max(ta, tb);
    int k0, k1;
    if (a1 - a0 > kPi) {  // the bearing interval wraps through `start`
      k0 = static_cast<int>(std::floor(a1 / step - 0.5));
      k1 = static_cast<int>(std::ceil((a0 + 2.0 * kPi) / step - 0.5));
    } else {
      k0 = static_cast<int>(std::floor(a0 / step - 0.5));
      k1 = static_cast<int>(std::ceil(a1 / step - 0.5));
    }
    const int kn = static_cast<int>(std::round(2.0 * kPi / step));
    for (int kk = k0; kk <= k1; ++kk) {
      int k = kk % kn;
      if (k < 0) k += kn;
      if (k >= nb) continue;  // outside the field of view
      const double a = start + (k + 0.5) * step;
      const Vec2 d(std::cos(a), std::sin(a));
      const double den = d.x() * ab.y() - d.y() * ab.x();
      if (std::abs(den) < 1e-12) continue;
      const Vec2 w = sg.a - o;
      const double r = (w.x() * ab.y() - w.y() * ab.x()) / den;
      const double u = (w.x() * d.y() - w.y() * d.x()) / den;
      if (r > 0.02 && u >= 0.0 && u <= 1.0 && r < range_[static_cast<std::size_t>(k)]) {
        range_[static_cast<std::size_t>(k)] = static_cast<float>(r);
        seg_of_[static_cast<std::size_t>(k)] = si;
      }
    }
  }
  const double L = params_.rotation_scale_m;
  const double scale = params_.beam_count_real / nb;  // each cast beam stands for this many
  Eigen::Matrix3d H = Eigen::Matrix3d::Zero();
  for (int k = 0; k < nb; ++k) {
    if (hit_range_m.size() > static_cast<std::size_t>(k)) hit_range_m[static_cast<std::size_t>(k)] = range_[static_cast<std::size_t>(k)];
    const int si = seg_of_[static_cast<std::size_t>(k)];
    if (si < 0) continue;
    const double a = start + (k + 0.5) * step;
    const double r = range_[static_cast<std::size_t>(k)];
    const Vec2 p = o + r * Vec2(std::cos(a), std::sin(a));
    const Vec2& n = segments_[static_cast<std::size_t>(si)].n;
    // Grazing views return few usable points; the localizer drops beyond-gate residuals too.
    const double incidence = std::abs(n.dot(Vec2(std::cos(a), std::sin(a))));
    if (incidence < 0.2) continue;
    const Eigen::Vector3d J(n.x(), n.y(), n.dot(perp(p - o)) / L);
    H.noalias() += scale * J * J.transpose();
    ++e.hits;
  }
  // Wall-end marks in view (the laser reaches them: nothing expected nearer along their bearing).
  const double pts = scale * e.hits;
  const double info_pts = params_.point_sigma_m * params_.point_sigma_m * std::max(1.0, pts / 200.0);
  for (int mi = 0; mi < n_marks_; ++mi) {
    const Mark& m = marks_[static_cast<std::size_t>(mi)];
    const Vec2 d = m.p - o;
    const double dist = d.norm();
    if (dist > kLaserRange_m - 0.1 || dist < 0.1) continue;
    double rel = wrap_angle(std::atan2(d.y(), d.x()) - start);
    if (rel < 0.0) rel += 2.0 * kPi;
    const int k = static_cast<int>(rel / step);
    if (k < 0 || k >= nb) continue;
    if (range_[static_cast<std::size_t>(k)] < dist - 0.15) continue;  // hidden behind a nearer wall
    const double var = m.var_m2 + kEndObservationSigma_m * kEndObservationSigma_m;
    const double w = params_.end_weight / var * info_pts;
    const Eigen::Vector3d J(m.out.x(), m.out.y(), m.out.dot(perp(m.p - o)) / L);
    H.noalias() += w * J * J.transpose();
  }
  e.information = H;
  Eigen::SelfAdjointEigenSolver<Eigen::Matrix3d> es(H, Eigen::EigenvaluesOnly);
  e.weakest = std::max(0.0, es.eigenvalues()(0));
  return e;
}

double LocalizabilityModel::score(const LocalizabilityEval& e) const {
  const double good = std::max(1e-9, params_.loc_good_factor * params_.degenerate_eig);
  return std::clamp(e.weakest / good, 0.0, 1.0);
}

}  // namespace splam::core
