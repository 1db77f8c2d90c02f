#include <catch2/catch.hpp>

#include <cmath>
#include <numbers>
#include <random>
#include <vector>

#include "core/spline/bspline.hpp"
#include "core/spline/bspline_fit.hpp"
#include "rt/alloc_counter.hpp"

using splam::core::BSpline2;
using splam::core::BSplineFitParams;
using splam::core::BSplineFitWorkspace;
using splam::core::Pose2;
using splam::core::Vec2;
constexpr double kPi = std::numbers::pi;

namespace {

// The paper's Cox-de Boor recursion (eq. 1-3), written naively, as the reference.
double cox_de_boor(const std::vector<double>& U, int i, int p, double u, bool last_span) {
  if (p == 0) {
    if (last_span) return (u >= U[i] && u <= U[i + 1] && U[i] < U[i + 1] && U[i + 1] == U.back()) ? 1.0
                          : (u >= U[i] && u < U[i + 1]) ? 1.0 : 0.0;
    return (u >= U[i] && u < U[i + 1]) ? 1.0 : 0.0;
  }
  double a = 0.0, b = 0.0;
  if (U[i + p] > U[i]) a = (u - U[i]) / (U[i + p] - U[i]) * cox_de_boor(U, i, p - 1, u, last_span);
  if (U[i + p + 1] > U[i + 1])
    b = (U[i + p + 1] - u) / (U[i + p + 1] - U[i + 1]) * cox_de_boor(U, i + 1, p - 1, u, last_span);
  return a + b;
}

BSpline2 sample_curve() {
  const std::vector<Vec2> P = {{0, 0}, {1, 2}, {2, -1}, {3, 3}, {4.5, 0.5}, {5, 2}, {6, 1}};
  const std::vector<double> U = {0, 0, 0, 0, 0.2, 0.45, 0.7, 1, 1, 1, 1};
  BSpline2 c;
  REQUIRE(c.assign(3, P, U));
  return c;
}

std::vector<Vec2> arc_points(Vec2 c, double r, double a0, double a1, int n) {
  std::vector<Vec2> out;
  for (int k = 0; k < n; ++k) {
    const double a = a0 + (a1 - a0) * k / (n - 1);
    out.emplace_back(c.x() + r * std::cos(a), c.y() + r * std::sin(a));
  }
  return out;
}

double max_dev_from_circle(const BSpline2& s, Vec2 c, double r) {
  double mx = 0.0;
  for (int k = 0; k <= 2000; ++k) {
    const double u = s.u_min() + (s.u_max() - s.u_min()) * k / 2000.0;
    mx = std::max(mx, std::abs((s.eval(u) - c).norm() - r));
  }
  return mx;
}

}  // namespace

TEST_CASE("evaluation agrees with the Cox-de Boor recursion of the paper", "[spline]") {
  const BSpline2 c = sample_curve();
  std::vector<double> U(c.knots().begin(), c.knots().end());
  for (int k = 0; k <= 100; ++k) {
    const double u = k / 100.0;
    Vec2 ref = Vec2::Zero();
    for (int i = 0; i < c.control_count(); ++i) ref += cox_de_boor(U, i, 3, u, k == 100) * c.control_points()[i];
    if (k == 100) ref = c.control_points().back();  // clamped end: the basis is 1 at the last point
    CHECK((c.eval(u) - ref).norm() < 1e-12);
  }
  CHECK((c.eval(0.0) - c.front()).norm() < 1e-12);
  CHECK((c.eval(1.0) - c.back()).norm() < 1e-12);
}

TEST_CASE("derivatives agree with finite differences", "[spline]") {
  const BSpline2 c = sample_curve();
  const double h = 1e-6;
  for (double u : {0.05, 0.2 + 1e-3, 0.33, 0.5, 0.69, 0.9}) {
    const Vec2 d1 = (c.eval(u + h) - c.eval(u - h)) / (2 * h);
    const Vec2 d2 = (c.derivative(u + h, 1) - c.derivative(u - h, 1)) / (2 * h);
    const Vec2 d3 = (c.derivative(u + h, 2) - c.derivative(u - h, 2)) / (2 * h);
    CHECK((c.derivative(u, 1) - d1).norm() < 1e-5 * (1 + d1.norm()));
    CHECK((c.derivative(u, 2) - d2).norm() < 1e-4 * (1 + d2.norm()));
    CHECK((c.derivative(u, 3) - d3).norm() < 1e-3 * (1 + d3.norm()));
  }
  CHECK(c.derivative(0.3, 4).norm() == 0.0);
}

TEST_CASE("a line spline is the segment", "[spline]") {
  const BSpline2 l = BSpline2::line({1, 1}, {4, 5});
  CHECK(l.degree() == 1);
  CHECK(l.control_count() == 2);
  CHECK(l.length() == Approx(5.0).epsilon(1e-12));
  CHECK((l.eval(0.5) - Vec2(2.5, 3)).norm() < 1e-12);
  const auto cp = l.closest_point({4, 1});
  CHECK(cp.distance_m == Approx(12.0 / 5.0).epsilon(1e-12));
  CHECK(l.param_at_length(2.5) == Approx(0.5).epsilon(1e-9));
}

TEST_CASE("circles of radius 0.3 to 3 m are reproduced to sub-millimetre", "[spline][fit]") {
  BSplineFitWorkspace ws;
  BSplineFitParams params;
  for (double r : {0.3, 0.7, 1.5, 3.0}) {
    for (double span : {kPi / 2, kPi, 1.5 * kPi}) {
      const auto pts = arc_points({1.0, -2.0}, r, 0.3, 0.3 + span, 200);
      BSpline2 s;
      const auto res = splam::core::fit_bspline(pts, params, ws, s);
      REQUIRE(res.ok);
      CHECK(s.degree() == 3);
      INFO("r " << r << " span " << span << " control points " << s.control_count());
      CHECK(max_dev_from_circle(s, {1.0, -2.0}, r) < 1e-3);
      CHECK(res.max_m < 1e-3);
    }
  }
}

TEST_CASE("fitted quarter circle has arc length within 0.1 percent of pi r / 2", "[spline][fit]") {
  BSplineFitWorkspace ws;
  for (double r : {0.3, 1.0, 3.0}) {
    const auto pts = arc_points({0, 0}, r, 0.0, kPi / 2, 120);
    BSpline2 s;
    REQUIRE(splam::core::fit_bspline(pts, {}, ws, s).ok);
    CHECK(std::abs(s.length() - kPi * r / 2) < 1e-3 * kPi * r / 2);
  }
}

TEST_CASE("ellipses are reproduced to sub-millimetre", "[spline][fit]") {
  BSplineFitWorkspace ws;
  for (auto [a, b] : {std::pair{2.0, 1.0}, std::pair{1.0, 0.4}, std::pair{3.0, 2.0}}) {
    std::vector<Vec2> pts;
    for (int k = 0; k < 300; ++k) {
      const double t = -0.2 + 3.4 * k / 299.0;
      pts.emplace_back(a * std::cos(t), b * std::sin(t));
    }
    BSpline2 s;
    REQUIRE(splam::core::fit_bspline(pts, {}, ws, s).ok);
    double mx = 0.0;
    for (int k = 0; k <= 2000; ++k) {
      const Vec2 q = s.eval(s.u_min() + (s.u_max() - s.u_min()) * k / 2000.0);
      // First-order distance to the ellipse: |f| / |grad f|, exact to O(d^2).
      const double f = q.x() * q.x() / (a * a) + q.y() * q.y() / (b * b) - 1.0;
      const double g = 2.0 * std::hypot(q.x() / (a * a), q.y() / (b * b));
      mx = std::max(mx, std::abs(f) / g);
    }
    INFO("a " << a << " b " << b << " control points " << s.control_count());
    CHECK(mx < 1e-3);
  }
}

TEST_CASE("a straight run comes out straight", "[spline][fit]") {
  BSplineFitWorkspace ws;
  std::vector<Vec2> pts;
  for (int k = 0; k < 100; ++k) pts.emplace_back(0.5 + 0.02 * k, 1.0 + 0.01 * k);
  BSplineFitParams with_line;
  with_line.straight_rms_m = 1e-3;
  BSpline2 s;
  REQUIRE(splam::core::fit_bspline(pts, with_line, ws, s).ok);
  CHECK(s.degree() == 1);
  CHECK(s.control_count() == 2);
  CHECK((s.front() - pts.front()).norm() < 1e-9);
  CHECK((s.back() - pts.back()).norm() < 1e-9);
  // Even as a cubic, every control point stays on the line.
  BSpline2 cubic;
  REQUIRE(splam::core::fit_bspline(pts, {}, ws, cubic).ok);
  CHECK(cubic.degree() == 3);
  const Vec2 d = (pts.back() - pts.front()).normalized();
  for (const Vec2& P : cubic.control_points()) {
    const Vec2 r = P - pts.front();
    CHECK(std::abs(r.x() * d.y() - r.y() * d.x()) < 1e-6);
  }
}

TEST_CASE("closest point agrees with brute-force sampling everywhere", "[spline]") {
  std::mt19937 rng(7);
  std::uniform_real_distribution<double> X(-2.0, 8.0), Y(-4.0, 6.0);
  BSplineFitWorkspace ws;
  BSpline2 circle;
  REQUIRE(splam::core::fit_bspline(arc_points({2, 1}, 1.5, 0, 1.6 * kPi, 150), {}, ws, circle).ok);
  for (const BSpline2& c : {sample_curve(), circle}) {
    std::vector<Vec2> dense;
    for (int k = 0; k <= 200000; ++k) dense.push_back(c.eval(c.u_min() + (c.u_max() - c.u_min()) * k / 200000.0));
    for (int t = 0; t < 300; ++t) {
      const Vec2 p(X(rng), Y(rng));
      double brute = 1e9;
      for (const Vec2& q : dense) brute = std::min(brute, (q - p).norm());
      const auto cp = c.closest_point(p);
      CHECK(cp.distance_m <= brute + 1e-9);
      CHECK(cp.distance_m >= brute - 1e-3);  // the dense sampling is itself ~1e-4 m coarse
      CHECK((c.eval(cp.u) - cp.point).norm() < 1e-12);
    }
  }
}

TEST_CASE("arc-length inverse, equal-step sampling", "[spline]") {
  const BSpline2 c = sample_curve();
  const double L = c.length();
  for (double s : {0.0, 0.1 * L, 0.5 * L, 0.77 * L, L}) {
    const double u = c.param_at_length(s);
    CHECK(c.length_between(c.u_min(), u) == Approx(s).margin(1e-8));
  }
  std::array<Vec2, 4096> out;
  const int n = c.sample_equal_arclength(0.01, out);
  CHECK(n == static_cast<int>(std::floor(L / 0.01)) + 2);
  for (int k = 1; k + 1 < n; ++k) {
    // Chords of 1 cm arcs: shorter than the arc by at most (1 cm)^3 k^2 / 24, k the curvature.
    const double chord = (out[k] - out[k - 1]).norm();
    CHECK(chord <= 0.01 + 1e-9);
    CHECK(chord >= 0.0099);
    const double uk = c.closest_point(out[k]).u, uk1 = c.closest_point(out[k - 1]).u;
    CHECK(c.length_between(uk1, uk) == Approx(0.01).margin(1e-7));
  }
  CHECK((out[n - 1] - c.back()).norm() < 1e-12);
}

TEST_CASE("knot insertion, reversal, split and rigid motion keep the curve", "[spline]") {
  const BSpline2 c = sample_curve();
  BSpline2 k = c;
  REQUIRE(k.insert_knot(0.33));
  REQUIRE(k.insert_knot(0.33));
  REQUIRE(k.insert_knot(0.33));
  CHECK_FALSE(k.insert_knot(0.33));  // multiplicity would exceed the degree
  CHECK(k.control_count() == c.control_count() + 3);
  BSpline2 r = c;
  r.reverse();
  BSpline2 a = c, b;
  REQUIRE(a.split(0.6, b));
  CHECK(a.u_max() == 0.6);
  CHECK(b.u_min() == 0.6);
  const Pose2 T{1.0, -2.0, 0.7};
  BSpline2 t = c;
  t.transform(T);
  for (int i = 0; i <= 200; ++i) {
    const double u = i / 200.0;
    CHECK((k.eval(u) - c.eval(u)).norm() < 1e-12);
    CHECK((r.eval(1.0 - u) - c.eval(u)).norm() < 1e-12);
    CHECK(((u <= 0.6 ? a.eval(u) : b.eval(u)) - c.eval(u)).norm() < 1e-12);
    CHECK((t.eval(u) - T.transform(c.eval(u))).norm() < 1e-12);
  }
  CHECK(a.length() + b.length() == Approx(c.length()).epsilon(1e-7));
  CHECK_FALSE(a.split(0.0, b));
}

TEST_CASE("extension keeps the old part within 1 mm", "[spline][fit]") {
  BSplineFitWorkspace ws;
  BSplineFitParams params;
  BSpline2 s;
  REQUIRE(splam::core::fit_bspline(arc_points({0, 0}, 2.0, 0.0, kPi / 2, 100), params, ws, s).ok);
  const BSpline2 old = s;
  const auto more = arc_points({0, 0}, 2.0, kPi / 2 + 0.02, kPi, 80);
  REQUIRE(s.extend(more, true, params, ws));
  std::array<Vec2, 2048> samples;
  const int n = old.sample_equal_arclength(0.01, samples);
  double worst = 0.0;
  for (int k = 0; k < n; ++k) worst = std::max(worst, s.closest_point(samples[k]).distance_m);
  CHECK(worst < 1e-3);
  CHECK(max_dev_from_circle(s, {0, 0}, 2.0) < 1e-3);
  CHECK((s.back() - more.back()).norm() < 1e-3);
  // At the start too, and a line stays a line.
  BSpline2 line = BSpline2::line({0, 0}, {1, 0});
  std::vector<Vec2> before = {{-0.1, 0}, {-0.2, 0}, {-0.5, 0}};
  REQUIRE(line.extend(before, false, params, ws));
  CHECK(line.degree() == 1);
  CHECK((line.front() - Vec2(-0.5, 0)).norm() < 1e-9);
  CHECK((line.back() - Vec2(1, 0)).norm() < 1e-9);
}

TEST_CASE("fitting and evaluating allocate nothing", "[spline][fit]") {
  auto ws = std::make_unique<BSplineFitWorkspace>();
  const auto pts = arc_points({0, 0}, 1.0, 0.0, kPi, 300);
  BSpline2 s;
  splam::rt::AllocationScope scope;
  for (int rep = 0; rep < 3; ++rep) {
    REQUIRE(splam::core::fit_bspline(pts, {}, *ws, s).ok);
    (void)s.closest_point({0.2, 0.3});
    (void)s.length();
  }
  CHECK(scope.count() == 0);
  CHECK(splam::rt::alloc_hook_installed());
}
