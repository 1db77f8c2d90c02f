#include "core/spline/bspline_fit.hpp"

#include <algorithm>
#include <cmath>

namespace splam::core {
namespace {

constexpr int kN = kMaxControlPoints;

// Cholesky solve of the n x n normal equations A X = B (B has two columns, x and y) in place.
// A tiny ridge keeps spans without points from making A singular.
bool cholesky_solve(std::array<double, kN * kN>& A, std::array<Vec2, kN>& B, int n) {
  double max_diag = 0.0;
  for (int i = 0; i < n; ++i) max_diag = std::max(max_diag, A[i * kN + i]);
  if (!(max_diag > 0.0)) return false;
  for (int i = 0; i < n; ++i) A[i * kN + i] += 1e-12 * max_diag;
  for (int j = 0; j < n; ++j) {
    double d = A[j * kN + j];
    for (int k = 0; k < j; ++k) d -= A[j * kN + k] * A[j * kN + k];
    if (!(d > 0.0)) return false;
    const double l = std::sqrt(d);
    A[j * kN + j] = l;
    for (int i = j + 1; i < n; ++i) {
      double s = A[i * kN + j];
      for (int k = 0; k < j; ++k) s -= A[i * kN + k] * A[j * kN + k];
      A[i * kN + j] = s / l;
    }
  }
  for (int i = 0; i < n; ++i) {  // L y = b
    Vec2 s = B[i];
    for (int k = 0; k < i; ++k) s -= A[i * kN + k] * B[k];
    B[i] = s / A[i * kN + i];
  }
  for (int i = n - 1; i >= 0; --i) {  // L^T x = y
    Vec2 s = B[i];
    for (int k = i + 1; k < n; ++k) s -= A[k * kN + i] * B[k];
    B[i] = s / A[i * kN + i];
  }
  return true;
}

double weight_at(std::span<const double> w, std::size_t k) { return w.empty() ? 1.0 : w[k]; }

}  // namespace

void chord_length_params(std::span<const Vec2> pts, std::span<double> u, int half_window) {
  const int m = static_cast<int>(pts.size());
  const int h = std::max(0, half_window);
  auto smoothed = [&](int k) {
    if (h == 0) return pts[k];
    const int a = std::max(0, k - h), b = std::min(m - 1, k + h);
    Vec2 c = Vec2::Zero();
    for (int i = a; i <= b; ++i) c += pts[i];
    return Vec2(c / (b - a + 1));
  };
  u[0] = 0.0;
  Vec2 prev = smoothed(0);
  for (int k = 1; k < m; ++k) {
    const Vec2 cur = smoothed(k);
    // A floor keeps the parameters strictly increasing where (smoothed) points coincide.
    u[k] = u[k - 1] + std::max((cur - prev).norm(), 1e-12);
    prev = cur;
  }
  const double total = u[m - 1];
  for (int k = 1; k < m; ++k) u[k] /= total;
  u[m - 1] = 1.0;
}

LineFit fit_line_tls(std::span<const Vec2> points, std::span<const double> weights) {
  LineFit out;
  if (points.size() < 2) return out;
  double W = 0.0;
  Vec2 c = Vec2::Zero();
  for (std::size_t k = 0; k < points.size(); ++k) {
    const double w = weight_at(weights, k);
    W += w;
    c += w * points[k];
  }
  if (!(W > 0.0)) return out;
  c /= W;
  double sxx = 0.0, syy = 0.0, sxy = 0.0;
  for (std::size_t k = 0; k < points.size(); ++k) {
    const double w = weight_at(weights, k);
    const Vec2 d = points[k] - c;
    sxx += w * d.x() * d.x();
    syy += w * d.y() * d.y();
    sxy += w * d.x() * d.y();
  }
  const double th = 0.5 * std::atan2(2.0 * sxy, sxx - syy);
  const double half = 0.5 * (sxx + syy);
  const double rad = std::sqrt(0.25 * (sxx - syy) * (sxx - syy) + sxy * sxy);
  out.centroid = c;
  out.direction = Vec2(std::cos(th), std::sin(th));
  out.rms_m = std::sqrt(std::max(0.0, half - rad) / W);
  out.ok = true;
  return out;
}

double run_bending_rad(std::span<const Vec2> points, const BSplineFitParams& params) {
  const int m = static_cast<int>(points.size());
  if (m < 3) return 0.0;
  double L = 0.0;
  for (int k = 1; k < m; ++k) L += (points[k] - points[k - 1]).norm();
  // Centroids of consecutive bins of points (the noise averages out), then the turning of the
  // chords between them.
  const int bins = std::clamp(static_cast<int>(L / std::max(params.bend_chord_min_m, 1e-3)), 2, 17);
  const int bins_used = std::min(bins, m);
  std::array<Vec2, 17> cen;
  for (int b = 0; b < bins_used; ++b) {
    const int k0 = b * m / bins_used, k1 = (b + 1) * m / bins_used;
    Vec2 s = Vec2::Zero();
    for (int k = k0; k < k1; ++k) s += points[k];
    cen[b] = s / std::max(1, k1 - k0);
  }
  double turn = 0.0;
  for (int b = 2; b < bins_used; ++b) {
    const Vec2 d0 = cen[b - 1] - cen[b - 2], d1 = cen[b] - cen[b - 1];
    turn += std::abs(std::atan2(d0.x() * d1.y() - d0.y() * d1.x(), d0.dot(d1)));
  }
  return turn;
}

BSplineFitResult fit_bspline_fixed(std::span<const Vec2> points, int degree, int control_count,
                                   int parameter_corrections, bool init_params,
                                   BSplineFitWorkspace& ws, BSpline2& out,
                                   std::span<const double> weights, bool knots_uniform) {
  BSplineFitResult res;
  const int m = static_cast<int>(points.size());
  const int p = degree, n = control_count;
  if (p < 1 || p > kMaxDegree || n < p + 1 || n > kMaxControlPoints || m < n || m > kMaxFitPoints)
    return res;
  std::span<double> u(ws.u.data(), m);
  if (init_params) chord_length_params(points, u, 0);

  // Knots by averaging the parameters (Piegl and Tiller eq. 9.69): every span gets points.
  std::array<double, kMaxKnots> knots{};
  for (int i = 0; i <= p; ++i) {
    knots[i] = 0.0;
    knots[n + i] = 1.0;
  }
  const double d = static_cast<double>(m) / (n - p);
  for (int j = 1; j < n - p; ++j) {
    const int i = static_cast<int>(j * d);
    const double alpha = j * d - i;
    double k = knots_uniform ? static_cast<double>(j) / (n - p)
                             : (1.0 - alpha) * u[std::max(0, i - 1)] + alpha * u[std::min(i, m - 1)];
    k = std::clamp(k, knots[p + j - 1] + 1e-9, 1.0 - 1e-9 * (n - p - j));
    knots[p + j] = k;
  }
  std::array<Vec2, kMaxControlPoints> ctrl;
  for (int i = 0; i < n; ++i) ctrl[i] = Vec2::Zero();
  if (!out.assign(p, std::span<const Vec2>(ctrl.data(), n), std::span<const double>(knots.data(), n + p + 1)))
    return res;

  std::array<double, kN * kN> A;
  std::array<Vec2, kN> B;
  for (int pass = 0; pass <= parameter_corrections; ++pass) {
    if (pass > 0) {
      // Parameter correction (Hoschek): each interior point's parameter moves towards its foot
      // on the current curve by one Gauss-Newton step.
      for (int k = 1; k < m - 1; ++k) u[k] = out.project_step(points[k], u[k]);
    }
    std::fill(A.begin(), A.end(), 0.0);
    for (int i = 0; i < n; ++i) B[i] = Vec2::Zero();
    double N[kMaxDegree + 1];
    for (int k = 0; k < m; ++k) {
      const double w = weight_at(weights, k);
      const int s = out.find_span(u[k]);
      out.basis(s, u[k], N);
      for (int a = 0; a <= p; ++a) {
        const int ia = s - p + a;
        B[ia] += w * N[a] * points[k];
        for (int b = 0; b <= p; ++b) A[ia * kN + (s - p + b)] += w * N[a] * N[b];
      }
    }
    if (!cholesky_solve(A, B, n)) return res;
    for (int i = 0; i < n; ++i) out.control_point(i) = B[i];
  }
  double sum2 = 0.0, mx = 0.0;
  for (int k = 0; k < m; ++k) {
    // A Gauss-Newton step from the fit's (corrected) parameter: the foot point to well under
    // the noise.
    u[k] = out.project_step(points[k], u[k]);
    const double d = (out.eval(u[k]) - points[k]).norm();
    sum2 += d * d;
    mx = std::max(mx, d);
  }
  res.ok = true;
  res.rms_m = std::sqrt(sum2 / m);
  res.max_m = mx;
  return res;
}

BSplineFitResult fit_bspline(std::span<const Vec2> points, const BSplineFitParams& params,
                             BSplineFitWorkspace& ws, BSpline2& out, std::span<const double> weights) {
  BSplineFitResult res;
  const int m = static_cast<int>(points.size());
  if (m < 2 || m > kMaxFitPoints) return res;
  if (params.straight_rms_m > 0.0 || m < 2 * (params.degree + 1)) {
    const LineFit lf = fit_line_tls(points, weights);
    if (lf.ok && (lf.rms_m <= params.straight_rms_m || m < 2 * (params.degree + 1))) {
      const double t0 = (points.front() - lf.centroid).dot(lf.direction);
      const double t1 = (points.back() - lf.centroid).dot(lf.direction);
      out = BSpline2::line(lf.centroid + t0 * lf.direction, lf.centroid + t1 * lf.direction);
      res.ok = true;
      res.rms_m = lf.rms_m;
      double mx = 0.0;
      const Vec2 nrm(-lf.direction.y(), lf.direction.x());
      for (const Vec2& q : points) mx = std::max(mx, std::abs((q - lf.centroid).dot(nrm)));
      res.max_m = mx;
      return res;
    }
  }
  int p = params.degree;
  const int cap = std::min({params.max_control_points, kMaxControlPoints,
                            m / std::max(1, params.min_points_per_control)});
  if (cap < p + 1) p = std::max(1, cap - 1);
  if (cap < 2) return res;
  const double turn = run_bending_rad(points, params);
  int n = p + 1 + static_cast<int>(turn / std::max(params.max_turn_per_span_rad, 1e-3));
  n = std::clamp(n, p + 1, std::max(p + 1, cap));
  chord_length_params(points, std::span<double>(ws.u.data(), m), params.param_smoothing_half_window);
  res = fit_bspline_fixed(points, p, n, params.parameter_corrections, false, ws, out, weights);
  while (res.ok && params.target_rms_m > 0.0 && res.rms_m > params.target_rms_m && n < cap) {
    n = std::min(cap, n + std::max(1, (n - p) / 2));
    BSpline2 trial;
    // Each trial starts from the parameters the last one left (already corrected).
    const BSplineFitResult r2 =
        fit_bspline_fixed(points, p, n, params.parameter_corrections, false, ws, trial, weights);
    if (!r2.ok) break;
    // Always take it: ws.u now holds the trial's parameters, which callers read.
    res = r2;
    out = trial;
  }
  return res;
}

bool BSpline2::extend(std::span<const Vec2> new_points, bool at_end, const BSplineFitParams& params,
                      BSplineFitWorkspace& ws) {
  if (n_ == 0 || new_points.empty()) return false;
  const int extra_points = static_cast<int>(new_points.size());
  const double L_old = length();
  if (!(L_old > 0.0) || extra_points + 2 >= kMaxFitPoints) return false;
  const int room = kMaxFitPoints - extra_points;
  const double step = std::max(params.extend_sample_step_m, L_old / (room - 2));
  int old_count = sample_equal_arclength(step, std::span<Vec2>(ws.points.data(), room));
  if (old_count < 2) return false;
  const int m = old_count + extra_points;
  double L_new = 0.0;
  if (at_end) {
    Vec2 prev = ws.points[old_count - 1];
    for (int k = 0; k < extra_points; ++k) {
      ws.points[old_count + k] = new_points[k];
      L_new += (new_points[k] - prev).norm();
      prev = new_points[k];
    }
    for (int k = 0; k < m; ++k) ws.weight[k] = k < old_count ? params.extend_old_weight : 1.0;
  } else {
    // New points continue away from the start: they come first, reversed.
    std::copy_backward(ws.points.begin(), ws.points.begin() + old_count, ws.points.begin() + m);
    Vec2 prev = ws.points[extra_points];
    for (int k = 0; k < extra_points; ++k) {
      ws.points[extra_points - 1 - k] = new_points[k];
      L_new += (new_points[k] - prev).norm();
      prev = new_points[k];
    }
    for (int k = 0; k < m; ++k) ws.weight[k] = k >= extra_points ? params.extend_old_weight : 1.0;
  }
  int n = n_;
  if (!(degree_ == 1 && n_ == 2)) {  // a line stays a line
    const int old_spans = n_ - degree_;
    n = n_ + std::max(1, static_cast<int>(std::ceil(old_spans * L_new / L_old)));
    n = std::min(n, kMaxControlPoints);
    if (n == n_ && n_ == kMaxControlPoints) return false;
  }
  BSpline2 grown;
  const BSplineFitResult r =
      fit_bspline_fixed(std::span<const Vec2>(ws.points.data(), m), degree_, n,
                        params.parameter_corrections, true, ws, grown,
                        std::span<const double>(ws.weight.data(), m), true);
  if (!r.ok) return false;
  *this = grown;
  return true;
}

}  // namespace splam::core
