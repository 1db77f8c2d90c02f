#include "core/features/feature_extractor.hpp"

#include <algorithm>
#include <cmath>

#include "core/features/line_lmeds.hpp"
#include "core/spline/bspline_fit.hpp"

// Where this departs from the paper's text (section 3), and why:
// - Clustering uses the exact distance |Pa Pb| and C1 from the actual angle between the two
//   beams (invalid beams between them widen it), not the paper's simplification r_ab ~ |ra - rb|,
//   which would join points at equal range far apart across a gap.
// - Split-and-merge thresholds grow with the range noise (sigma(r)); the paper gives no values.
// - "Runs of short non-collinear pieces are curves" is kept (lambda_min = curve_min_run), and a
//   long piece with a significant, visible curvature is a curve too: a circle of 3 m radius
//   splits into pieces longer than any useful D_min, which the paper's rule would call lines.
// - LMedS on lines runs only when the least-squares line shows an outlier (a residual above
//   lmeds_trigger_sigmas * sigma): on clean pieces both give the same line and this saves time.
// - The paper's correction of curves ("move the points with larger residuals, a distance
//   heuristically selected, toward the B-spline") is taken as: residuals beyond
//   curve_lmeds_clamp_sigmas robust sigmas (from the median of squared residuals) are pulled in
//   to that distance, and the fit is repeated (curve_lmeds_iterations times).
// - Points of a cluster that no feature took (refill_leftovers, refill_max_rms_sigmas > 0) are
//   segmented again, optimally rather than at the farthest point: on clutter seen with 1 deg beams
//   the paper's split leaves runs of 1-2 point pieces where 3 or more points do lie on a line.


namespace splam::core {

namespace {

constexpr int kMaxPieces = static_cast<int>(kMaxBeams);

struct Piece {
  int b = 0;  // first and last point index (inclusive)
  int e = 0;
  bool is_long = false;      // chord at least D_min
  bool link_next = false;    // the junction to the next piece can be inside a curve
  bool straight = false;     // long and measurably straight
  bool bent = false;         // long and (weakly) significantly curved
  Vec2 dir = Vec2::UnitX();  // least-squares direction, from b towards e
};

struct Moments {  // prefix sums for O(1) least-squares lines over any point range
  double n = 0, x = 0, y = 0, xx = 0, yy = 0, xy = 0;
  double s2 = 0;  // sum of sigma(range)^2
};

struct Refill {  // best cover of the first k points of a leftover run (refill_leftovers)
  int covered = 0;
  int lines = 0;
  int from = -1;  // start (from the run's first point) of the line ending before k; -1: point k - 1 left out
};

}  // namespace

struct FeatureExtractor::Workspace {
  std::array<Moments, kMaxBeams + 1> prefix{};
  std::array<int, kMaxBeams> beam_point{};  // point index of each beam, -1 when none
  std::array<std::uint8_t, kMaxBeams> beam_known{};  // 1 when the beam had a point
  std::array<Piece, kMaxPieces> pieces{};
  std::array<std::array<int, 2>, kMaxPieces> stack{};
  std::array<double, kMaxBeams> scratch{};
  std::array<std::uint8_t, kMaxBeams> inlier{};
  std::array<Vec2, kMaxBeams> moved{};  // curve points after the LMedS correction
  std::array<Vec2, kMaxBeams> dec{};    // the points a curve is fitted to (every stride-th)
  std::array<int, kMaxBeams> dec_index{};
  std::array<Feature, 8> curve_parts{};  // the parts of a split curve before they are kept
  std::array<Refill, kMaxBeams + 1> refill{};
  std::array<std::array<int, 2>, kMaxBeams> refill_lines{};
  BSplineFitWorkspace fit;
  std::array<int, kMaxBeams> end_owner{};  // 2 * feature + side of the feature ending at a point
  // Set by extract() for locate_wall_ends (extract_from_points alone has no beam geometry):
  std::array<std::uint8_t, kMaxBeams> beam_free{};  // 1: the beam saw nothing within free_range_m
  bool have_rays = false;
  double angle_min_rad = 0.0, angle_step_rad = 0.0, free_range_m = 0.0;
  int beam_count = 0;
};

FeatureExtractor::FeatureExtractor(const FeatureParams& params)
    : params_(params), ws_(std::make_unique<Workspace>()) {}
FeatureExtractor::~FeatureExtractor() = default;

double FeatureExtractor::sigma_m(double range_m) const {
  return std::max(params_.range_noise_min_m, params_.range_noise_fraction * range_m);
}

ExtractStatus FeatureExtractor::extract(const LaserScan& scan, FeatureSet& out) {
  return extract(scan, Pose2{}, out);
}

ExtractStatus FeatureExtractor::extract(const LaserScan& scan, const Pose2& motion, FeatureSet& out) {
  return extract(scan, motion, Pose2{}, out);
}

ExtractStatus FeatureExtractor::extract(const LaserScan& scan, const Pose2& motion, const Pose2& odd_sweep,
                                        FeatureSet& out) {
  out.count = 0;
  out.point_count = 0;
  out.dropped = 0;
  out.stamp_ns = scan.stamp_ns;
  const int nb = static_cast<int>(scan.beam_count);
  if (nb <= 0 || nb > static_cast<int>(kMaxBeams) || scan.geometry.angle_step_rad == 0.0 ||
      !std::isfinite(scan.geometry.angle_step_rad) || !std::isfinite(scan.geometry.angle_min_rad))
    return ExtractStatus::kBadGeometry;
  const double r_lo = std::max(params_.min_range_m, scan.geometry.range_min_m);
  const double r_hi = scan.geometry.range_max_m > 0.0 ? std::min(params_.max_range_m, scan.geometry.range_max_m)
                                                      : params_.max_range_m;
  const bool skew = motion.x_m != 0.0 || motion.y_m != 0.0 || motion.th_rad != 0.0;
  // Interlaced sweeps: the frame halfway, H with H * H = odd_sweep (first order); even beams go
  // through inv(H), odd ones through H. Unchanged mean pose, so the scan's time still applies.
  const bool interlaced = odd_sweep.x_m != 0.0 || odd_sweep.y_m != 0.0 || odd_sweep.th_rad != 0.0;
  const Pose2 half = interpolate(Pose2{}, odd_sweep, 0.5);
  const Pose2 half_inv = half.inverse();
  int np = 0;
  Workspace& w = *ws_;
  for (int i = 0; i < nb; ++i) {
    const double r = scan.range_m[i];
    // Free: nothing hit, or a return past the range used (the URG codes one past dmax kBeamOutOfRange).
    w.beam_free[i] = scan.code[i] == kBeamNoReturn ||
                     ((scan.code[i] == kBeamValid || scan.code[i] == kBeamOutOfRange) && r > r_hi);
    if (scan.code[i] != kBeamValid) continue;
    if (!(r >= r_lo && r <= r_hi)) continue;
    const double a = scan.geometry.angle(static_cast<std::size_t>(i));
    Vec2 p(r * std::cos(a), r * std::sin(a));
    if (skew) {
      // The sensor moved while it swept: beam i was taken at the pose interpolated at its time.
      const double s = nb > 1 ? static_cast<double>(i) / (nb - 1) : 0.0;
      p = interpolate(Pose2{}, motion, s).transform(p);
    }
    if (interlaced) p = (i % 2 != 0 ? half : half_inv).transform(p);
    out.points[np] = p;
    out.point_beam[np] = static_cast<std::int16_t>(i);
    out.point_range_m[np] = static_cast<float>(r);
    ++np;
  }
  out.point_count = np;
  w.have_rays = true;
  w.angle_min_rad = scan.geometry.angle_min_rad;
  w.angle_step_rad = scan.geometry.angle_step_rad;
  w.free_range_m = r_hi;
  const ExtractStatus st = extract_from_points(nb, scan.sequence, out);
  w.have_rays = false;
  return st;
}

ExtractStatus FeatureExtractor::extract_from_points(int beam_count, std::uint64_t sequence, FeatureSet& out) {
  Workspace& w = *ws_;
  const FeatureParams& P = params_;
  out.count = 0;
  out.dropped = 0;
  const int np = out.point_count;
  if (beam_count <= 0 || beam_count > static_cast<int>(kMaxBeams) || np > beam_count)
    return ExtractStatus::kBadGeometry;
  w.beam_count = beam_count;
  std::fill(w.beam_point.begin(), w.beam_point.begin() + beam_count, -1);
  for (int k = 0; k < np; ++k) w.beam_point[out.point_beam[k]] = k;
  const Vec2* pts = out.points.data();
  auto range_of = [&](int k) { return static_cast<double>(out.point_range_m[k]); };

  w.prefix[0] = Moments{};
  for (int k = 0; k < np; ++k) {
    Moments m = w.prefix[k];
    const double x = pts[k].x(), y = pts[k].y();
    const double sg = sigma_m(range_of(k));
    m.n += 1; m.x += x; m.y += y; m.xx += x * x; m.yy += y * y; m.xy += x * y; m.s2 += sg * sg;
    w.prefix[k + 1] = m;
  }
  // Least-squares (total) line of points b..e from the prefix sums: rms, centroid, direction.
  auto line_of = [&](int b, int e, Vec2* c_out, Vec2* d_out) {
    const Moments& A = w.prefix[e + 1];
    const Moments& B = w.prefix[b];
    const double n = A.n - B.n;
    const double cx = (A.x - B.x) / n, cy = (A.y - B.y) / n;
    const double sxx = (A.xx - B.xx) - n * cx * cx;
    const double syy = (A.yy - B.yy) - n * cy * cy;
    const double sxy = (A.xy - B.xy) - n * cx * cy;
    const double half = 0.5 * (sxx + syy);
    const double rad = std::sqrt(0.25 * (sxx - syy) * (sxx - syy) + sxy * sxy);
    if (c_out) *c_out = Vec2(cx, cy);
    if (d_out) {
      const double th = 0.5 * std::atan2(2.0 * sxy, sxx - syy);
      *d_out = Vec2(std::cos(th), std::sin(th));
    }
    return std::sqrt(std::max(0.0, half - rad) / n);
  };
  auto mean_sigma = [&](int b, int e) {
    return std::sqrt(std::max(0.0, w.prefix[e + 1].s2 - w.prefix[b].s2) / (e - b + 1));
  };

  // Length of the run's path, over centroids of bins of ~10 cm (the noise averages out).
  auto run_path_length = [&](int b, int e) {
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
  };

  auto max_rms = [&](double sig) { return std::max(P.feature_max_rms_m, P.feature_max_rms_sigmas * sig); };

  std::uint64_t rng = P.lmeds_seed ^ (sequence * 0x9E3779B97F4A7C15ULL + 0x632BE59BD9B4E019ULL);
  ExtractStatus status = ExtractStatus::kOk;

  // ---- end kinds: the nearest beam with a point beyond the end decides.
  auto end_kind = [&](int point_index, int dir) {
    const int beam = out.point_beam[point_index];
    const double r_end = range_of(point_index);
    for (int s = 1; s <= P.end_search_beams; ++s) {
      const int j = beam + dir * s;
      if (j < 0 || j >= beam_count) return EndKind::kFieldOfView;
      const int k = w.beam_point[j];
      if (k < 0) continue;
      return range_of(k) < r_end - P.end_occlusion_margin_m ? EndKind::kOcclusion : EndKind::kWallEnd;
    }
    // Nothing in range beyond the end (no return, out of range, error): the wall may go on
    // where the sensor cannot see, so it is not a known wall end.
    return EndKind::kFieldOfView;
  };

  auto push_feature = [&](const Feature& f) {
    if (out.count >= kMaxFeatures) {
      ++out.dropped;
      status = ExtractStatus::kTooManyFeatures;
      return;
    }
    Feature& g = out.items[out.count++];
    g = f;
    g.first_beam = out.point_beam[f.first_point];
    g.last_beam = out.point_beam[f.last_point];
    g.end_kind[0] = end_kind(f.first_point, -1);
    g.end_kind[1] = end_kind(f.last_point, +1);
    g.length_m = g.curve.length();
  };

  // ---- a line over points b..e into f: least squares, LMedS when an outlier shows. False when
  // it is no feature (too few points or inliers, above the cap).
  auto make_line = [&](int b, int e, Feature& f) {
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
      const LmedsLine l = fit_line_lmeds(std::span<const Vec2>(pts + b, m), P, rng,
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
  };

  // ---- points of a cluster that no feature took (pieces too small, over the cap or without
  // enough LMedS inliers): covered anew by lines of min_points or more, each within RMS
  // min(cap, refill_max_rms_sigmas * sigma), found by dynamic programming over the run: the most
  // points covered, then the fewest lines. Split-and-merge splits at the farthest point, which
  // on clutter (1 deg beams over furniture) leaves runs of 1-2 point pieces although some 3 or
  // more consecutive points lie on a line. Not in the paper. Lines are up to refill_max_points
  // long (the cost is linear in that); the leftover points of a cluster are few.
  auto refill_leftovers = [&](int b, int e, int lo, int hi) {
    if (P.refill_max_rms_sigmas <= 0.0 || e < b) return;
    // Lines may take up to min_points - 1 points of the features beside the run (lo..b-1 and
    // e+1..hi; a corner beam lies on both walls) but gain only the run's points.
    lo = std::max(lo, b - (P.min_points - 1));
    hi = std::min(hi, e + (P.min_points - 1));
    const int n = hi - lo + 1;
    if (n < P.min_points) return;
    Refill* best = w.refill.data();
    for (int k = 0; k <= n; ++k) best[k] = Refill{0, 0, -1};
    auto relax = [](Refill& to, int covered, int lines, int from) {
      if (covered > to.covered || (covered == to.covered && lines < to.lines)) to = Refill{covered, lines, from};
    };
    const int len_cap = std::max(P.min_points, P.refill_max_points);
    for (int k = 0; k < n; ++k) {  // best[k] is final here: every way into it starts before k
      relax(best[k + 1], best[k].covered, best[k].lines, -1);  // point k left out
      const int qb = lo + k;
      for (int len = P.min_points; len <= std::min(n - k, len_cap); ++len) {
        const int qe = qb + len - 1;
        const int gain = std::min(qe, e) - std::max(qb, b) + 1;
        if (gain <= 0) continue;
        const double sig = mean_sigma(qb, qe);
        if (line_of(qb, qe, nullptr, nullptr) <= std::min(max_rms(sig), P.refill_max_rms_sigmas * sig))
          relax(best[k + len], best[k].covered + gain, best[k].lines + 1, k);
      }
    }
    int nseg = 0;
    for (int k = n; k > 0;) {
      if (best[k].from < 0) {
        --k;
        continue;
      }
      w.refill_lines[nseg++] = {lo + best[k].from, lo + k - 1};
      k = best[k].from;
    }
    Feature f;
    for (int i = nseg - 1; i >= 0; --i)
      if (make_line(w.refill_lines[i][0], w.refill_lines[i][1], f)) push_feature(f);
  };
  // Keeps a feature of the current cluster: first the leftover points before it, then it.
  int leftover_from = 0, cluster_first = 0;
  auto keep = [&](const Feature& f) {
    if (f.first_point > leftover_from) refill_leftovers(leftover_from, f.first_point - 1, cluster_first, f.last_point);
    push_feature(f);
    leftover_from = std::max(leftover_from, f.last_point + 1);
  };
  auto emit_line = [&](int b, int e) {
    Feature f;
    if (make_line(b, e, f)) keep(f);
  };

  // ---- a curve over points b..e: cubic B-spline, then the LMedS correction. False when the
  // curve does not fit (the caller falls back to lines).
  // One curve over points b..e (within the run of pieces piece_first..piece_last) into f; false
  // when it does not fit. wants_split: it would need more control points than it may have.
  // may_split: the caller splits the range when wants_split comes back true, so the rest of the
  // work (LMedS passes, residuals over every point) would be thrown away: skipped.
  auto fit_curve_range = [&](int b, int e, int piece_first, int piece_last, Feature& f, bool& wants_split,
                             bool may_split) {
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
  };

  // ---- a run of pieces as curves: one, or (when it would need more control points than a
  // curve holds) halves, split again up to kMaxCurveParts parts. All or nothing.
  auto emit_curve = [&](int piece_first, int piece_last) {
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
  };

  // ---- the bending of a run of points: a parabola in its line frame; its sagitta over the run
  // and the standard error of that sagitta.
  struct Bend {
    double sagitta_m = 0.0;
    double se_m = 1e9;
  };
  auto run_bend = [&](int b, int e) {
    Bend out_bend;
    const int m = e - b + 1;
    if (m < 8) return out_bend;
    Vec2 c, d;
    line_of(b, e, &c, &d);
    const Vec2 nrm(-d.y(), d.x());
    double S[5] = {0, 0, 0, 0, 0}, T[3] = {0, 0, 0}, syy = 0.0;
    double xmin = 1e300, xmax = -1e300;
    for (int k = b; k <= e; ++k) {
      const double x = (pts[k] - c).dot(d), y = (pts[k] - c).dot(nrm);
      const double x2 = x * x;
      S[0] += 1; S[1] += x; S[2] += x2; S[3] += x2 * x; S[4] += x2 * x2;
      T[0] += y; T[1] += x * y; T[2] += x2 * y;
      syy += y * y;
      xmin = std::min(xmin, x);
      xmax = std::max(xmax, x);
    }
    // Normal matrix of y = q0 + q1 x + q2 x^2; its inverse by cofactors (3x3, symmetric).
    const double a00 = S[0], a01 = S[1], a02 = S[2], a11 = S[2], a12 = S[3], a22 = S[4];
    const double c00 = a11 * a22 - a12 * a12, c01 = a02 * a12 - a01 * a22, c02 = a01 * a12 - a02 * a11;
    const double c11 = a00 * a22 - a02 * a02, c12 = a01 * a02 - a00 * a12, c22 = a00 * a11 - a01 * a01;
    const double det = a00 * c00 + a01 * c01 + a02 * c02;
    if (!(std::abs(det) > 1e-300)) return out_bend;
    const double q0 = (c00 * T[0] + c01 * T[1] + c02 * T[2]) / det;
    const double q1 = (c01 * T[0] + c11 * T[1] + c12 * T[2]) / det;
    const double q2 = (c02 * T[0] + c12 * T[1] + c22 * T[2]) / det;
    const double sse = std::max(0.0, syy - (q0 * T[0] + q1 * T[1] + q2 * T[2]));
    const double s2 = sse / std::max(1, m - 3);
    const double var_q2 = s2 * c22 / det;
    const double half = 0.5 * (xmax - xmin);
    out_bend.sagitta_m = std::abs(q2) * half * half;
    out_bend.se_m = std::sqrt(std::max(0.0, var_q2)) * half * half;
    return out_bend;
  };
  auto run_curved = [&](int b, int e) {
    const Bend bd = run_bend(b, e);
    return bd.sagitta_m >= P.curve_min_sagitta_m && bd.sagitta_m >= P.curve_t_min * bd.se_m;
  };
  auto run_bent = [&](int b, int e) {
    const Bend bd = run_bend(b, e);
    return bd.sagitta_m >= P.curve_min_sagitta_weak_m && bd.sagitta_m >= P.curve_t_weak * bd.se_m;
  };
  // A long piece known to be straight (small sagitta, well measured) is never part of a curve.
  auto run_straight = [&](int b, int e) {
    const Bend bd = run_bend(b, e);
    return bd.sagitta_m < P.curve_min_sagitta_m && bd.se_m < 0.5 * P.curve_min_sagitta_m;
  };

  // ---- first segmentation: Dietmayer clusters.
  int cb = 0;
  for (int k = 1; k <= np; ++k) {
    bool cut = k == np;
    if (!cut) {
      const Vec2& a = pts[k - 1];
      const Vec2& bpt = pts[k];
      // C1 from the actual angle between the two points (invalid beams between them widen it).
      const double cos_dphi = std::clamp(a.dot(bpt) / (a.norm() * bpt.norm()), -1.0, 1.0);
      const double c1 = std::sqrt(2.0 * (1.0 - cos_dphi));
      cut = (bpt - a).norm() > P.cluster_c0_m + c1 * std::min(range_of(k - 1), range_of(k)) ||
            out.point_beam[k] - out.point_beam[k - 1] > P.cluster_max_gap_beams + 1;
    }
    if (!cut) continue;
    const int ce = k - 1;
    const int cluster_b = cb;
    cb = k;
    if (ce - cluster_b + 1 < P.min_points) continue;
    leftover_from = cluster_first = cluster_b;

    // ---- second segmentation: split (explicit stack, pieces come out in order) ...
    int npieces = 0, top = 0;
    w.stack[top++] = {cluster_b, ce};
    while (top > 0) {
      const auto [b, e] = w.stack[--top];
      int split_at = -1;
      if (e - b >= 3) {
        const Vec2 a = pts[b];
        const Vec2 ch = pts[e] - a;
        const double len = ch.norm();
        double worst = 0.0;
        for (int j = b + 1; j < e; ++j) {
          const Vec2 r = pts[j] - a;
          const double dist = len > 0.0 ? std::abs(ch.x() * r.y() - ch.y() * r.x()) / len : r.norm();
          const double excess = dist - (P.split_threshold_m + P.split_noise_sigmas * sigma_m(range_of(j)));
          if (excess > worst) {
            worst = excess;
            split_at = j;
          }
        }
      }
      if (split_at > 0 && top + 2 <= kMaxPieces) {
        // The split point starts the second piece; right half pushed first so the left pops first.
        w.stack[top++] = {split_at, e};
        w.stack[top++] = {b, split_at - 1};
      } else {
        w.pieces[npieces++] = Piece{b, e, false, false};
      }
    }
    // ... and merge adjacent nearly collinear pieces (the union's line fits at noise level).
    int merged = 0;
    for (int i = 0; i < npieces; ++i) {
      if (merged > 0) {
        Piece& prev = w.pieces[merged - 1];
        const Piece& cur = w.pieces[i];
        const double rms = line_of(prev.b, cur.e, nullptr, nullptr);
        const double mid_range = 0.5 * (range_of(prev.b) + range_of(cur.e));
        if (rms <= P.merge_threshold_m + P.merge_noise_sigmas * sigma_m(mid_range)) {
          prev.e = cur.e;
          continue;
        }
      }
      w.pieces[merged++] = w.pieces[i];
    }
    npieces = merged;
    // ... and a piece too small to be a feature (a beam at a corner or between two splits,
    // common with 1 deg beams) joins the neighbour whose union's line fits best, when it fits
    // within small_piece_max_rms_sigmas * sigma and the feature cap. Not in the paper, whose
    // dense scans rarely leave such pieces; off (0) by default.
    if (P.small_piece_max_rms_sigmas > 0.0) {
      bool changed = true;
      while (changed && npieces > 1) {
        changed = false;
        for (int i = 0; i < npieces; ++i) {
          const Piece& cur = w.pieces[i];
          if (cur.e - cur.b + 1 >= P.min_points) continue;
          double best = 1e300;
          int with = -1;
          for (int q : {i - 1, i + 1}) {
            if (q < 0 || q >= npieces) continue;
            const int b = std::min(cur.b, w.pieces[q].b), e = std::max(cur.e, w.pieces[q].e);
            const double rms = line_of(b, e, nullptr, nullptr);
            const double sig = mean_sigma(b, e);
            if (rms <= std::min(max_rms(sig), P.small_piece_max_rms_sigmas * sig) && rms < best) {
              best = rms;
              with = q;
            }
          }
          if (with < 0) continue;
          Piece& tgt = w.pieces[with];
          tgt.b = std::min(tgt.b, cur.b);
          tgt.e = std::max(tgt.e, cur.e);
          for (int q = i; q + 1 < npieces; ++q) w.pieces[q] = w.pieces[q + 1];
          --npieces;
          changed = true;
          break;
        }
      }
    }
    for (int i = 0; i < npieces; ++i) {
      Piece& pc = w.pieces[i];
      pc.is_long = (pts[pc.e] - pts[pc.b]).norm() >= P.curve_min_segment_m;
      pc.straight = pc.is_long && run_straight(pc.b, pc.e);
      pc.bent = pc.is_long && !pc.straight && run_bent(pc.b, pc.e);
      if (pc.e > pc.b) {
        line_of(pc.b, pc.e, nullptr, &pc.dir);
        if ((pts[pc.e] - pts[pc.b]).dot(pc.dir) < 0.0) pc.dir = -pc.dir;
      }
    }
    for (int i = 0; i + 1 < npieces; ++i) {
      Piece& a = w.pieces[i];
      const Piece& b = w.pieces[i + 1];
      // A jump: against the noise and against the spacing of the points on either side.
      const double jump = (pts[b.b] - pts[a.e]).norm();
      const double spacing = std::max(a.e > a.b ? (pts[a.e] - pts[a.e - 1]).norm() : 0.0,
                                      b.e > b.b ? (pts[b.b + 1] - pts[b.b]).norm() : 0.0);
      const double jump_max = std::max({P.curve_max_jump_m, P.curve_max_jump_sigmas * sigma_m(range_of(a.e)),
                                        P.curve_max_jump_spacings * spacing});
      const double turn = std::abs(std::atan2(a.dir.x() * b.dir.y() - a.dir.y() * b.dir.x(), a.dir.dot(b.dir)));
      // Short pieces join each other (the paper's rule); a long piece joins only when it bends
      // itself, and two long pieces only at a gentle turn.
      bool link = false;
      if (!a.is_long && !b.is_long) link = true;
      else if (!a.is_long) link = b.bent;
      else if (!b.is_long) link = a.bent;
      else link = !a.straight && !b.straight &&
                  ((a.bent && b.bent) ||
                   (turn < P.curve_max_junction_turn_rad && (a.bent || b.bent || run_bent(a.b, b.e))));
      a.link_next = jump <= jump_max && link;
    }
    // ---- lines, and runs as curves: a run with a short piece among two or more (the paper's
    // runs of short non-collinear pieces, lambda_min = curve_min_run), or of long pieces that
    // together are visibly curved. The curve must then beat the lines (emit_curve).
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
    refill_leftovers(leftover_from, ce, cluster_b, ce);
  }
  locate_wall_ends(out);
  return status;
}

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
