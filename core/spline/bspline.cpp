#include "core/spline/bspline.hpp"

#include <algorithm>
#include <cmath>

namespace splam::core {
namespace {

// 5-point Gauss-Legendre on [-1, 1], applied to kGlParts pieces of each knot span: |C'| is the
// root of a quartic, so this is not exact, but good to ~1e-9 relative on the curves used here.
constexpr std::array<double, 5> kGlNode = {0.0, -0.5384693101056831, 0.5384693101056831,
                                           -0.9061798459386640, 0.9061798459386640};
constexpr std::array<double, 5> kGlWeight = {0.5688888888888889, 0.4786286704993665,
                                             0.4786286704993665, 0.2369268850561891,
                                             0.2369268850561891};
constexpr int kGlParts = 4;  // quadrature pieces per span
constexpr int kClosestSamplesPerSpan = 8;
constexpr int kNewtonMaxIterations = 40;

/// The parameter u in [a, b] where length_from(u) = target_m: Newton on the length (its
/// derivative is the speed |C'(u)|), bisecting whenever a step would leave the bracket.
template <class LengthFrom, class Speed>
double solve_length(double a, double b, double u, double target_m, const LengthFrom& length_from, const Speed& speed) {
  for (int it = 0; it < kNewtonMaxIterations; ++it) {
    const double f = length_from(u) - target_m;
    if (std::abs(f) < 1e-10) break;
    if (f > 0.0) b = u; else a = u;
    const double v = speed(u);
    double next = v > 0.0 ? u - f / v : 0.5 * (a + b);
    if (!(next > a && next < b)) next = 0.5 * (a + b);
    u = next;
    if (b - a < 1e-14) break;
  }
  return u;
}

}  // namespace

bool BSpline2::assign(int degree, std::span<const Vec2> control_points, std::span<const double> knots) {
  n_ = 0;
  const int n = static_cast<int>(control_points.size());
  if (degree < 1 || degree > kMaxDegree || n < degree + 1 || n > kMaxControlPoints) return false;
  if (static_cast<int>(knots.size()) != n + degree + 1) return false;
  for (std::size_t i = 1; i < knots.size(); ++i) {
    if (!(knots[i] >= knots[i - 1])) return false;  // also rejects NaN
  }
  for (int i = 1; i <= degree; ++i) {
    if (knots[i] != knots[0] || knots[n + i] != knots[n]) return false;
  }
  if (!(knots[degree] < knots[n])) return false;
  // Interior multiplicity above the degree would break the curve apart.
  int mult = 1;
  for (int i = degree + 2; i < n; ++i) {
    mult = (knots[i] == knots[i - 1]) ? mult + 1 : 1;
    if (mult > degree) return false;
  }
  degree_ = degree;
  std::copy(control_points.begin(), control_points.end(), ctrl_.begin());
  std::copy(knots.begin(), knots.end(), knots_.begin());
  n_ = n;
  return true;
}

bool BSpline2::assign_uniform(int degree, std::span<const Vec2> control_points) {
  const int n = static_cast<int>(control_points.size());
  if (degree < 1 || degree > kMaxDegree || n < degree + 1 || n > kMaxControlPoints) {
    n_ = 0;
    return false;
  }
  std::array<double, kMaxKnots> k{};
  const int spans = n - degree;
  for (int i = 0; i <= degree; ++i) {
    k[i] = 0.0;
    k[n + i] = 1.0;
  }
  for (int i = 1; i < spans; ++i) k[degree + i] = static_cast<double>(i) / spans;
  return assign(degree, control_points, std::span<const double>(k.data(), n + degree + 1));
}

BSpline2 BSpline2::line(Vec2 a, Vec2 b) {
  BSpline2 c;
  c.degree_ = 1;
  c.n_ = 2;
  c.ctrl_[0] = a;
  c.ctrl_[1] = b;
  c.knots_[0] = c.knots_[1] = 0.0;
  c.knots_[2] = c.knots_[3] = 1.0;
  return c;
}

int BSpline2::find_span(double u) const {
  const int p = degree_;
  if (u >= knots_[n_]) return n_ - 1;
  if (u <= knots_[p]) {
    // Skip empty spans at the start (cannot happen for a valid clamped curve, kept for safety).
    int s = p;
    while (s < n_ - 1 && knots_[s + 1] <= knots_[p]) ++s;
    return s;
  }
  int lo = p, hi = n_;
  while (hi - lo > 1) {
    const int mid = (lo + hi) / 2;
    if (u < knots_[mid]) hi = mid; else lo = mid;
  }
  return lo;
}

void BSpline2::basis(int span, double u, double* N) const {
  const int p = degree_;
  double left[kMaxDegree + 1];
  double right[kMaxDegree + 1];
  N[0] = 1.0;
  for (int j = 1; j <= p; ++j) {
    left[j] = u - knots_[span + 1 - j];
    right[j] = knots_[span + j] - u;
    double saved = 0.0;
    for (int r = 0; r < j; ++r) {
      const double den = right[r + 1] + left[j - r];
      const double t = den != 0.0 ? N[r] / den : 0.0;
      N[r] = saved + right[r + 1] * t;
      saved = left[j - r] * t;
    }
    N[j] = saved;
  }
}

Vec2 BSpline2::eval(double u) const {
  if (n_ == 0) return Vec2::Zero();
  u = std::clamp(u, u_min(), u_max());
  const int s = find_span(u);
  double N[kMaxDegree + 1];
  basis(s, u, N);
  Vec2 c = Vec2::Zero();
  for (int j = 0; j <= degree_; ++j) c += N[j] * ctrl_[s - degree_ + j];
  return c;
}

Vec2 BSpline2::derivative_in_span(int s, double u, int order) const {
  const int p = degree_;
  Vec2 d[kMaxDegree + 1];
  for (int j = 0; j <= p; ++j) d[j] = ctrl_[s - p + j];
  // Control points of the order-th derivative curve that act on span s (differences of the
  // control polygon scaled by degree / knot spacing), then de Boor at degree p - order.
  for (int r = 1; r <= order; ++r) {
    const int q = p - r + 1;
    for (int j = p; j >= r; --j) {
      const double den = knots_[s - p + j + q] - knots_[s - p + j];
      d[j] = den > 0.0 ? Vec2(q * (d[j] - d[j - 1]) / den) : Vec2(Vec2::Zero());
    }
  }
  const int q = p - order;
  Vec2* e = d + order;
  for (int r = 1; r <= q; ++r) {
    for (int j = q; j >= r; --j) {
      const double a = knots_[s - p + j + order];
      const double b = knots_[s + 1 + j - r];
      const double alpha = b > a ? (u - a) / (b - a) : 0.0;
      e[j] = (1.0 - alpha) * e[j - 1] + alpha * e[j];
    }
  }
  return e[q];
}

Vec2 BSpline2::derivative(double u, int order) const {
  if (n_ == 0 || order > degree_) return Vec2::Zero();
  if (order <= 0) return eval(u);
  u = std::clamp(u, u_min(), u_max());
  return derivative_in_span(find_span(u), u, order);
}

double BSpline2::span_length(int s) const {
  return length_between(knots_[s], knots_[s + 1]);
}

double BSpline2::length_between(double u0, double u1) const {
  if (n_ == 0) return 0.0;
  double sign = 1.0;
  if (u1 < u0) {
    std::swap(u0, u1);
    sign = -1.0;
  }
  u0 = std::clamp(u0, u_min(), u_max());
  u1 = std::clamp(u1, u_min(), u_max());
  if (!(u1 > u0)) return 0.0;
  double total = 0.0;
  for (int s = find_span(u0); s < n_; ++s) {
    const double a = std::max(u0, knots_[s]);
    const double b = std::min(u1, knots_[s + 1]);
    if (b > a) {
      if (degree_ == 1) {
        total += (b - a) * derivative_in_span(s, 0.5 * (a + b), 1).norm();
      } else {
        for (int part = 0; part < kGlParts; ++part)
          add_part_length(s, a + part * (b - a) / kGlParts, 0.5 * (b - a) / kGlParts, total);
      }
    }
    if (knots_[s + 1] >= u1) break;
  }
  return sign * total;
}

void BSpline2::add_part_length(int s, double lo, double hw, double& total) const {
  const double mid = lo + hw;
  for (int k = 0; k < 5; ++k) total += kGlWeight[k] * hw * derivative_in_span(s, mid + hw * kGlNode[k], 1).norm();
}

double BSpline2::length() const { return length_between(u_min(), u_max()); }

double BSpline2::solve_length_in_span(int s, double target_m, double u_guess) const {
  return solve_length(
      knots_[s], knots_[s + 1], u_guess, target_m, [&](double u) { return length_between(knots_[s], u); },
      [&](double u) { return derivative_in_span(s, u, 1).norm(); });
}

double BSpline2::param_at_length(double s_m) const {
  if (n_ == 0) return 0.0;
  if (s_m <= 0.0) return u_min();
  double acc = 0.0;
  for (int s = degree_; s < n_; ++s) {
    if (!(knots_[s + 1] > knots_[s])) continue;
    const double len = span_length(s);
    if (acc + len >= s_m || s == n_ - 1) {
      const double target = s_m - acc;
      if (target >= len) return knots_[s + 1];
      const double a = knots_[s], b = knots_[s + 1];
      return solve_length_in_span(s, target, a + (b - a) * (len > 0.0 ? target / len : 0.0));
    }
    acc += len;
  }
  return u_max();
}

double BSpline2::project_step(const Vec2& p, double u) const {
  if (n_ == 0) return 0.0;
  u = std::clamp(u, u_min(), u_max());
  const int s = find_span(u);
  double N[kMaxDegree + 1];
  basis(s, u, N);
  Vec2 c = Vec2::Zero();
  for (int j = 0; j <= degree_; ++j) c += N[j] * ctrl_[s - degree_ + j];
  const Vec2 d1 = derivative_in_span(s, u, 1);
  const double g = d1.squaredNorm();
  if (!(g > 0.0)) return u;
  return std::clamp(u + (p - c).dot(d1) / g, u_min(), u_max());
}

BSpline2::Closest BSpline2::closest_point_near(const Vec2& p, double u) const {
  if (n_ == 0) return {0.0, Vec2::Zero(), p.norm()};
  const double lo = u_min(), hi = u_max();
  u = std::clamp(u, lo, hi);
  Vec2 c = eval(u);
  double d2 = (c - p).squaredNorm();
  for (int it = 0; it < 8; ++it) {
    const int s = find_span(u);
    const Vec2 d1 = derivative_in_span(s, u, 1);
    const Vec2 dd = degree_ >= 2 ? derivative_in_span(s, u, 2) : Vec2(Vec2::Zero());
    const Vec2 r = c - p;
    const double f = d1.dot(r);
    double fp = dd.dot(r) + d1.squaredNorm();
    if (fp <= 0.0) fp = d1.squaredNorm();
    if (fp <= 0.0) break;
    double step = -f / fp;
    // Damped: accept only steps that reduce the distance, so a poor guess cannot diverge.
    bool improved = false;
    for (int h = 0; h < 6; ++h) {
      const double un = std::clamp(u + step, lo, hi);
      const Vec2 cn = eval(un);
      const double dn2 = (cn - p).squaredNorm();
      if (dn2 <= d2) {
        improved = std::abs(un - u) > 0.0;
        const double moved = (cn - c).norm();
        u = un;
        c = cn;
        d2 = dn2;
        if (moved < 1e-9) improved = false;
        break;
      }
      step *= 0.5;
    }
    if (!improved) break;
  }
  return {u, c, std::sqrt(d2)};
}

BSpline2::Closest BSpline2::closest_point(const Vec2& p) const {
  if (n_ == 0) return {0.0, Vec2::Zero(), p.norm()};
  if (degree_ == 1 && n_ == 2) {
    const Vec2 ab = ctrl_[1] - ctrl_[0];
    const double L2 = ab.squaredNorm();
    const double t = L2 > 0.0 ? std::clamp((p - ctrl_[0]).dot(ab) / L2, 0.0, 1.0) : 0.0;
    const double u = u_min() + t * (u_max() - u_min());
    const Vec2 c = ctrl_[0] + t * ab;
    return {u, c, (c - p).norm()};
  }
  // Coarse sampling, then a bracketed Newton refinement from each of the best few local minima
  // of the samples (a far point can have two basins of nearly equal depth).
  constexpr int kMaxSamples = kMaxControlPoints * kClosestSamplesPerSpan + 1;
  std::array<double, kMaxSamples> su, sd2;
  int ns = 0;
  su[ns] = u_min();
  sd2[ns++] = (eval(u_min()) - p).squaredNorm();
  for (int s = degree_; s < n_; ++s) {
    const double a = knots_[s], b = knots_[s + 1];
    if (!(b > a)) continue;
    for (int k = 1; k <= kClosestSamplesPerSpan; ++k) {
      su[ns] = a + (b - a) * k / kClosestSamplesPerSpan;
      sd2[ns] = (eval(su[ns]) - p).squaredNorm();
      ++ns;
    }
  }
  constexpr int kRefine = 3;
  int cand[kRefine];
  int nc = 0;
  for (int i = 0; i < ns; ++i) {
    const bool local_min = (i == 0 || sd2[i] <= sd2[i - 1]) && (i == ns - 1 || sd2[i] <= sd2[i + 1]);
    if (!local_min) continue;
    if (nc < kRefine) {
      cand[nc++] = i;
    } else {
      int worst = 0;
      for (int c = 1; c < kRefine; ++c) worst = sd2[cand[c]] > sd2[cand[worst]] ? c : worst;
      if (sd2[i] < sd2[cand[worst]]) cand[worst] = i;
    }
  }
  // f(u) = C'(u).(C(u) - p) is the derivative of half the squared distance: the minimum is
  // where f changes sign from - to +, on the side of the sample that f points to.
  auto f_of = [&](double u, double* fp) {
    const int s = find_span(u);
    const Vec2 r = eval(u) - p;
    const Vec2 d1 = derivative_in_span(s, u, 1);
    if (fp) *fp = (degree_ >= 2 ? derivative_in_span(s, u, 2).dot(r) : 0.0) + d1.squaredNorm();
    return d1.dot(r);
  };
  Closest out{su[0], eval(su[0]), std::sqrt(sd2[0])};
  for (int c = 0; c < nc; ++c) {
    const int i = cand[c];
    const double best_u = su[i];
    if (sd2[i] < out.distance_m * out.distance_m) out = {best_u, eval(best_u), std::sqrt(sd2[i])};
    const double f_best = f_of(best_u, nullptr);
    double a = best_u, b = best_u;
    if (f_best > 0.0 && i > 0) a = su[i - 1];
    if (f_best < 0.0 && i + 1 < ns) b = su[i + 1];
    if (!(b > a)) continue;  // the minimum is at a clamped end: the sample itself
    const double fa = f_of(a, nullptr), fb = f_of(b, nullptr);
    if (!(fa < 0.0 && fb > 0.0)) continue;
    double u = best_u;
    for (int it = 0; it < kNewtonMaxIterations; ++it) {
      double fp = 0.0;
      const double f = f_of(u, &fp);
      if (f == 0.0) break;
      if (f < 0.0) a = u; else b = u;
      double next = fp > 0.0 ? u - f / fp : 0.5 * (a + b);
      if (!(next > a && next < b)) next = 0.5 * (a + b);
      const double du = std::abs(next - u);
      u = next;
      if (du * derivative(u, 1).norm() < 1e-12 || b - a < 1e-15) break;
    }
    const Vec2 cpt = eval(u);
    const double d = (cpt - p).norm();
    if (d < out.distance_m) out = {u, cpt, d};
  }
  return out;
}

void BSpline2::transform(const Pose2& T) {
  for (int i = 0; i < n_; ++i) ctrl_[i] = T.transform(ctrl_[i]);
}

void BSpline2::reverse() {
  if (n_ == 0) return;
  std::reverse(ctrl_.begin(), ctrl_.begin() + n_);
  const int m = n_ + degree_ + 1;
  const double sum = u_min() + u_max();
  std::array<double, kMaxKnots> k{};
  for (int i = 0; i < m; ++i) k[i] = sum - knots_[m - 1 - i];
  knots_ = k;
}

bool BSpline2::insert_knot(double u) {
  if (n_ == 0 || n_ >= kMaxControlPoints) return false;
  if (!(u > u_min() && u < u_max())) return false;
  const int p = degree_;
  const int k = find_span(u);
  int mult = 0;
  for (int i = 0; i < n_ + p + 1; ++i) mult += knots_[i] == u ? 1 : 0;
  if (mult + 1 > p) return false;
  std::array<Vec2, kMaxControlPoints> q;
  for (int i = 0; i <= k - p; ++i) q[i] = ctrl_[i];
  for (int i = k - p + 1; i <= k - mult; ++i) {
    const double den = knots_[i + p] - knots_[i];
    const double a = den > 0.0 ? (u - knots_[i]) / den : 0.0;
    q[i] = (1.0 - a) * ctrl_[i - 1] + a * ctrl_[i];
  }
  for (int i = k - mult + 1; i <= n_; ++i) q[i] = ctrl_[i - 1];
  const int m = n_ + p + 1;
  for (int i = m; i > k + 1; --i) knots_[i] = knots_[i - 1];
  knots_[k + 1] = u;
  ++n_;
  for (int i = 0; i < n_; ++i) ctrl_[i] = q[i];
  return true;
}

bool BSpline2::split(double u, BSpline2& second) {
  if (n_ == 0 || !(u > u_min() && u < u_max())) return false;
  const int p = degree_;
  int mult = 0;
  for (int i = 0; i < n_ + p + 1; ++i) mult += knots_[i] == u ? 1 : 0;
  if (n_ + (p - mult) > kMaxControlPoints) return false;
  BSpline2 work = *this;
  for (int i = mult; i < p; ++i) {
    if (!work.insert_knot(u)) return false;
  }
  int r = 0;
  while (work.knots_[r] != u) ++r;  // first of the p knots equal to u
  std::array<double, kMaxKnots> k1{}, k2{};
  for (int i = 0; i < r; ++i) k1[i] = work.knots_[i];
  for (int i = 0; i <= p; ++i) k1[r + i] = u;
  const int n1 = r;
  const int n2 = work.n_ - r + 1;
  for (int i = 0; i <= p; ++i) k2[i] = u;
  for (int i = r + p; i <= work.n_ + p; ++i) k2[p + 1 + i - (r + p)] = work.knots_[i];
  BSpline2 first;
  if (!first.assign(p, std::span<const Vec2>(work.ctrl_.data(), n1), std::span<const double>(k1.data(), n1 + p + 1)))
    return false;
  BSpline2 tail;
  if (!tail.assign(p, std::span<const Vec2>(work.ctrl_.data() + r - 1, n2),
                   std::span<const double>(k2.data(), n2 + p + 1)))
    return false;
  *this = first;
  second = tail;
  return true;
}

int BSpline2::sample_equal_arclength(double step_m, std::span<Vec2> out) const {
  if (n_ == 0 || out.empty() || !(step_m > 0.0)) return 0;
  // The length of every quadrature part of every span, once (the same rule as length_between):
  // a sample then costs one 5-point rule over the start of its part per Newton step, not the
  // whole span's rule again (that was a fifth of the per-scan time).
  auto gl5 = [&](int s, double lo, double hi) {
    double l = 0.0;
    add_part_length(s, lo, 0.5 * (hi - lo), l);
    return l;
  };
  std::array<double, static_cast<std::size_t>(kMaxControlPoints) * kGlParts> part_len{};
  double total = 0.0;
  for (int s = degree_; s < n_; ++s) {
    if (!(knots_[s + 1] > knots_[s])) continue;
    const double h = (knots_[s + 1] - knots_[s]) / kGlParts;
    for (int q = 0; q < kGlParts; ++q) {
      const double l = gl5(s, knots_[s] + q * h, knots_[s] + (q + 1) * h);
      part_len[static_cast<std::size_t>(s * kGlParts + q)] = l;
      total += l;
    }
  }
  const int cap = static_cast<int>(out.size());
  const int parts = n_ * kGlParts;
  int count = 0;
  int pi = degree_ * kGlParts;  // current part (span pi / kGlParts)
  double acc = 0.0;             // length before part pi
  for (int i = 0;; ++i) {
    const double target = i * step_m;
    if (count == cap) break;
    if (target >= total - 1e-12) {
      out[count++] = eval(u_max());
      break;
    }
    while (pi < parts - 1 && acc + part_len[static_cast<std::size_t>(pi)] < target)
      acc += part_len[static_cast<std::size_t>(pi++)];
    const int s = pi / kGlParts, q = pi % kGlParts;
    const double h = (knots_[s + 1] - knots_[s]) / kGlParts;
    const double lo = knots_[s] + q * h, hi = lo + h;
    const double len = part_len[static_cast<std::size_t>(pi)];
    const double rem = std::clamp(target - acc, 0.0, len);
    // The part's length from its start, solved inside the part.
    const double u = solve_length(
        lo, hi, len > 0.0 ? lo + h * (rem / len) : lo, rem, [&](double x) { return gl5(s, lo, x); },
        [&](double x) { return derivative_in_span(s, x, 1).norm(); });
    out[count++] = eval(u);
  }
  return count;
}

}  // namespace splam::core
