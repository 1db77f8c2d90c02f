// Fitting (paper section 3): each piece a line (LMedS, Rousseeuw; least squares when the piece
// is clean), each run of linked pieces a cubic B-spline with the paper's LMedS correction when
// it fits better than the lines. Features are kept in beam order; a cluster's points no feature
// takes go to refill.cpp on the way.
#include <numbers>

#include "core/features/extractor_internal.hpp"
#include "core/features/line_lmeds.hpp"

namespace splam::core::extraction {

// Lines, and runs as curves: a run with a short piece among two or more (the paper's runs of
// short non-collinear pieces, lambda_min = curve_min_run), or of long pieces that together are
// visibly curved. The curve must then beat the lines (emit_curve).
void ExtractionPass::emit_runs(int npieces) {
  Workspace& w = w_;
  const FeatureParams& P = params_;
  for (int i = 0; i < npieces;) {
    int j = i;
    while (j + 1 < npieces && w.pieces[j].link_next) ++j;
    bool any_short = false;
    for (int q = i; q <= j; ++q) any_short = any_short || !w.pieces[q].is_long;
    const int run = j - i + 1;
    const bool is_curve = !w.pieces[i].straight && ((any_short && run >= P.curve_min_run) ||
                                                    run_curved(w.pieces[i].b, w.pieces[j].e));
    if (!(is_curve && emit_curve(i, j))) {
      for (int q = i; q <= j; ++q) emit_line(w.pieces[q].b, w.pieces[q].e);
    }
    i = j + 1;
  }
}

// Length of the run's path, over centroids of bins of ~10 cm (the noise averages out).
double ExtractionPass::run_path_length(int b, int e) const {
  const Vec2* pts = pts_;
  const int m = e - b + 1;
  const int bins = std::clamp(m / 5, 1, 64);
  double L = 0.0;
  Vec2 prev = Vec2::Zero();
  for (int q = 0; q < bins; ++q) {
    const int k0 = b + q * m / bins, k1 = b + (q + 1) * m / bins;
    Vec2 c = Vec2::Zero();
    for (int k = k0; k < k1; ++k) c += pts[k];
    c /= std::max(1, k1 - k0);
    if (q == 0) L += (c - pts[b]).norm();
    else L += (c - prev).norm();
    prev = c;
  }
  return L + (pts[e] - prev).norm();
}

// Into the FeatureSet, with its beams, end kinds and length.
void ExtractionPass::push_feature(const Feature& f) {
  FeatureSet& out = out_;
  if (out.count >= kMaxFeatures) {
    ++out.dropped;
    status_ = ExtractStatus::kTooManyFeatures;
    return;
  }
  Feature& g = out.items[out.count++];
  g = f;
  g.first_beam = out.point_beam[f.first_point];
  g.last_beam = out.point_beam[f.last_point];
  g.end_kind[0] = end_kind(f.first_point, -1);
  g.end_kind[1] = end_kind(f.last_point, +1);
  g.length_m = g.curve.length();
}

// A line over points b..e into f: least squares, LMedS when an outlier shows. False when it is
// no feature (too few points or inliers, above the cap).
bool ExtractionPass::make_line(int b, int e, Feature& f) {
  Workspace& w = w_;
  const FeatureParams& P = params_;
  const Vec2* pts = pts_;
  const int m = e - b + 1;
  if (m < P.min_points) return false;
  Vec2 c, d;
  double rms = line_of(b, e, &c, &d);
  const Vec2 nrm(-d.y(), d.x());
  bool outlier = false;
  for (int k = b; k <= e && !outlier; ++k)
    outlier = std::abs((pts[k] - c).dot(nrm)) > P.lmeds_trigger_sigmas * sigma_m(range_of(k));
  int first = b, last = e, count = m;
  if (outlier) {
    const LmedsLine l = fit_line_lmeds(std::span<const Vec2>(pts + b, m), P, rng_,
                                       std::span<double>(w.scratch.data(), m),
                                       std::span<std::uint8_t>(w.inlier.data(), m),
                                       mean_sigma(b, e));  // quantized ranges can fake a tiny scale
    if (!l.ok || l.inliers < P.min_points) return false;
    c = l.point;
    d = l.direction;
    rms = l.rms_m;
    count = l.inliers;
    while (first < e && !w.inlier[first - b]) ++first;
    while (last > b && !w.inlier[last - b]) --last;
  }
  if ((pts[e] - pts[b]).dot(d) < 0.0) d = -d;
  if (rms > max_rms(mean_sigma(b, e))) return false;
  f = Feature{};
  f.kind = FeatureKind::kLine;
  // Endpoints: the extreme inliers (along the line) projected onto it, so every inlier's foot
  // lies on the segment.
  double t_lo = 1e300, t_hi = -1e300;
  for (int k = first; k <= last; ++k) {
    if (outlier && !w.inlier[k - b]) continue;
    const double t = (pts[k] - c).dot(d);
    t_lo = std::min(t_lo, t);
    t_hi = std::max(t_hi, t);
  }
  f.curve = BSpline2::line(c + t_lo * d, c + t_hi * d);
  f.first_point = first;
  f.last_point = last;
  f.point_count = count;
  f.residual_rms_m = rms;
  return true;
}

// Keeps a feature of the current cluster: first the leftover points before it, then it.
void ExtractionPass::keep(const Feature& f) {
  if (f.first_point > leftover_from_) refill_leftovers(leftover_from_, f.first_point - 1, cluster_first_, f.last_point);
  push_feature(f);
  leftover_from_ = std::max(leftover_from_, f.last_point + 1);
}

void ExtractionPass::emit_line(int b, int e) {
  Feature f;
  if (make_line(b, e, f)) keep(f);
}

// A curve over points b..e: cubic B-spline, then the LMedS correction. One curve over points
// b..e (within the run of pieces piece_first..piece_last) into f; false when it does not fit
// (the caller falls back to lines). wants_split: it would need more control points than it may
// have. may_split: the caller splits the range when wants_split comes back true, so the rest of
// the work (LMedS passes, residuals over every point) would be thrown away: skipped.
bool ExtractionPass::fit_curve_range(int b, int e, int piece_first, int piece_last, Feature& f, bool& wants_split,
                                     bool may_split) {
  Workspace& w = w_;
  const FeatureParams& P = params_;
  const Vec2* pts = pts_;
  wants_split = false;
  const int m = e - b + 1;
  if (m < std::max(P.min_points, 4 * P.curve_min_points_per_control)) return false;
  const double sig = mean_sigma(b, e);
  BSplineFitParams fp;
  fp.degree = 3;
  // Noisy points: a span may turn 45 deg (bias theta^4 r / 384 is far below the noise).
  fp.max_turn_per_span_rad = std::numbers::pi / 4.0;
  fp.min_points_per_control = P.curve_min_points_per_control;
  // A right curve leaves the noise as its residual: control points are added only while the
  // fit is clearly worse than that (more would follow the noise and cost time).
  fp.target_rms_m = P.curve_target_rms_sigmas * sig;
  fp.parameter_corrections = 1;
  fp.param_smoothing_half_window = 2;
  // Long runs are fitted to every stride-th point (the shape needs far fewer points than a
  // full scan gives; the cost is linear in them); residuals are then taken over all points.
  const int stride = std::max(1, (m + P.curve_fit_max_points - 1) / std::max(1, P.curve_fit_max_points));
  int mf = 0;
  for (int k = 0; k < m; k += stride) w.dec_index[mf++] = k;
  if (w.dec_index[mf - 1] != m - 1) w.dec_index[mf++] = m - 1;
  for (int j = 0; j < mf; ++j) w.dec[j] = pts[b + w.dec_index[j]];
  BSpline2 curve;
  std::span<const Vec2> run(w.dec.data(), mf);
  BSplineFitResult res = fit_bspline(run, fp, w.fit, curve);
  if (!res.ok || curve.degree() != 3) return false;
  const int ctrl_cap = std::min(kMaxControlPoints, mf / std::max(1, P.curve_min_points_per_control));
  if (curve.control_count() >= ctrl_cap && res.rms_m > fp.target_rms_m) wants_split = true;
  if (wants_split && may_split) return false;
  double robust_sigma = sig;
  for (int it = 0; it < P.curve_lmeds_iterations; ++it) {
    for (int k = 0; k < mf; ++k) {
      w.moved[k] = curve.eval(w.fit.u[k]);  // the curve point, for the second loop
      w.scratch[k] = (w.moved[k] - w.dec[k]).squaredNorm();
    }
    std::nth_element(w.scratch.begin(), w.scratch.begin() + mf / 2, w.scratch.begin() + mf);
    robust_sigma = std::max(0.25 * P.range_noise_min_m, 1.4826 * std::sqrt(w.scratch[mf / 2]));
    const double clamp = P.curve_lmeds_clamp_sigmas * robust_sigma;
    int moved = 0;
    for (int k = 0; k < mf; ++k) {
      const Vec2 c = w.moved[k];
      const Vec2 r = w.dec[k] - c;
      const double d = r.norm();
      if (d > clamp) {
        w.moved[k] = c + r * (clamp / d);
        ++moved;
      } else {
        w.moved[k] = w.dec[k];
      }
    }
    if (moved == 0) break;
    BSpline2 refit;
    const BSplineFitResult r2 = fit_bspline_fixed(std::span<const Vec2>(w.moved.data(), mf), curve.degree(),
                                                  curve.control_count(), fp.parameter_corrections, false,
                                                  w.fit, refit);
    if (!r2.ok) break;
    curve = refit;
  }
  // Inliers and their residual against all the measured points (parameters interpolated
  // between the fitted ones, then a Gauss-Newton step).
  const double band = P.lmeds_inlier_sigmas * std::max(robust_sigma, sig);
  int count = 0, first = -1, last = -1;
  double sum2 = 0.0;
  for (int k = 0, j = 0; k < m; ++k) {
    while (j + 1 < mf - 1 && w.dec_index[j + 1] <= k) ++j;
    const int k0 = w.dec_index[j], k1 = w.dec_index[std::min(j + 1, mf - 1)];
    const double t = k1 > k0 ? static_cast<double>(k - k0) / (k1 - k0) : 0.0;
    double u = w.fit.u[j] + t * (w.fit.u[std::min(j + 1, mf - 1)] - w.fit.u[j]);
    u = curve.project_step(pts[b + k], u);
    const double d = (curve.eval(u) - pts[b + k]).norm();
    if (d <= band) {
      ++count;
      sum2 += d * d;
      if (first < 0) first = b + k;
      last = b + k;
    }
  }
  if (count < P.min_points) return false;
  const double rms = std::sqrt(sum2 / count);
  if (rms > P.curve_max_rms_sigmas * sig || rms > max_rms(sig)) return false;
  // Model choice: the curve must fit no worse than the run's line pieces...
  double line_s2 = 0.0;
  int line_n = 0;
  for (int q = piece_first; q <= piece_last; ++q) {
    const int qb = std::max(w.pieces[q].b, b), qe = std::min(w.pieces[q].e, e);
    const int n = qe - qb + 1;
    if (n < 2) continue;
    const double r = line_of(qb, qe, nullptr, nullptr);
    line_s2 += r * r * n;
    line_n += n;
  }
  if (line_n > 0 && rms > P.curve_vs_lines_rms_ratio * std::sqrt(line_s2 / line_n)) return false;
  // ... and must not loop between its points: its length against the path of the run.
  const double path = run_path_length(b, e);
  if (curve.length() > P.curve_max_length_ratio * path + 2.0 * sig) return false;
  f = Feature{};
  f.kind = FeatureKind::kCurve;
  f.curve = curve;
  f.first_point = first;
  f.last_point = last;
  f.point_count = count;
  f.residual_rms_m = rms;
  return true;
}

// A run of pieces as curves: one, or (when it would need more control points than a curve
// holds) halves, split again up to kMaxCurveParts parts. All or nothing.
bool ExtractionPass::emit_curve(int piece_first, int piece_last) {
  Workspace& w = w_;
  const FeatureParams& P = params_;
  constexpr int kMaxCurveParts = 8;
  std::array<std::array<int, 2>, kMaxCurveParts> todo;
  std::array<Feature, kMaxCurveParts>& done = w.curve_parts;
  int n_todo = 0, n_done = 0;
  todo[n_todo++] = {w.pieces[piece_first].b, w.pieces[piece_last].e};
  while (n_todo > 0) {
    const auto [b, e] = todo[--n_todo];
    bool split = false;
    Feature f;
    const int mid = b + (e - b) / 2;
    const bool may_split = n_done + n_todo + 2 <= kMaxCurveParts &&
                           mid - b + 1 >= 4 * P.curve_min_points_per_control &&
                           e - mid >= 4 * P.curve_min_points_per_control;
    const bool ok = fit_curve_range(b, e, piece_first, piece_last, f, split, may_split);
    const bool can_split = split && may_split;
    if (can_split) {
      todo[n_todo++] = {mid + 1, e};  // the later half pops second: parts stay in beam order
      todo[n_todo++] = {b, mid};
      continue;
    }
    if (!ok) return false;
    done[n_done++] = f;
  }
  for (int i = 0; i < n_done; ++i) keep(done[i]);
  return true;
}

}  // namespace splam::core::extraction
