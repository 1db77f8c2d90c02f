#pragma once
// Planar clamped B-spline curves of degree 1..3 with a compile-time capacity, the shape every map
// and observed feature has (a line is a degree-1 spline with two control points). Value type:
// copying one never touches the heap, so features move through fixed arrays.
#include <array>
#include <span>

#include "core/geometry/pose2.hpp"

namespace splam::core {

/// Compile-time capacity; a feature that would need more control points is split.
inline constexpr int kMaxControlPoints = 32;
inline constexpr int kMaxDegree = 3;
inline constexpr int kMaxKnots = kMaxControlPoints + kMaxDegree + 1;

struct BSplineFitWorkspace;  // core/spline/bspline_fit.hpp
struct BSplineFitParams;     // core/spline/bspline_fit.hpp

class BSpline2 {
 public:
  /// An empty curve (control_count() == 0); eval() on it returns the origin.
  BSpline2() = default;

  /// A clamped curve from control points and the full knot vector (control_count + degree + 1
  /// knots, non-decreasing, the first and last degree + 1 equal). Returns false and leaves the
  /// curve empty on a bad size, degree or knot vector.
  bool assign(int degree, std::span<const Vec2> control_points, std::span<const double> knots);
  /// A clamped curve with uniform interior knots on [0, 1].
  bool assign_uniform(int degree, std::span<const Vec2> control_points);

  /// Degree 1, two control points, parameter 0..1.
  static BSpline2 line(Vec2 a, Vec2 b);

  int degree() const { return degree_; }
  int control_count() const { return n_; }
  bool empty() const { return n_ == 0; }
  std::span<const Vec2> control_points() const { return {ctrl_.data(), static_cast<std::size_t>(n_)}; }
  std::span<const double> knots() const {
    return {knots_.data(), static_cast<std::size_t>(n_ > 0 ? n_ + degree_ + 1 : 0)};
  }
  double u_min() const { return n_ > 0 ? knots_[degree_] : 0.0; }
  double u_max() const { return n_ > 0 ? knots_[n_] : 0.0; }
  Vec2 front() const { return n_ > 0 ? ctrl_[0] : Vec2::Zero(); }
  Vec2 back() const { return n_ > 0 ? ctrl_[n_ - 1] : Vec2::Zero(); }
  /// Mutable access for callers that move control points (fitting, map updates).
  Vec2& control_point(int i) { return ctrl_[i]; }

  /// The knot span index s with knots[s] <= u < knots[s+1] (u clamped to the range).
  int find_span(double u) const;
  /// Cox-de Boor (paper eq. 1-3): the degree + 1 non-zero basis functions N_{s-p..s,p}(u) of span s.
  void basis(int span, double u, double* N) const;

  /// [rt] The point at parameter u (clamped to [u_min, u_max]).
  Vec2 eval(double u) const;
  /// [rt] The order-th derivative with respect to u (order 0 is eval; above the degree it is 0).
  Vec2 derivative(double u, int order = 1) const;

  /// [rt] Arc length over the whole curve, or between two parameters (Gauss-Legendre per span).
  double length() const;
  double length_between(double u0, double u1) const;
  /// [rt] The parameter at arc length s from u_min (s clamped to [0, length()]); Newton on the
  /// length with a bisection safeguard.
  double param_at_length(double s) const;

  struct Closest {
    double u;
    Vec2 point;
    double distance_m;
  };
  /// [rt] The closest point of the curve to p: the best of a coarse sampling, refined by Newton
  /// on C'(u).(C(u) - p) = 0 inside a bracket (bisection when Newton leaves it): never diverges.
  Closest closest_point(const Vec2& p) const;
  /// [rt] As closest_point, refined from a guess only (cheap; for tracking points along a curve).
  Closest closest_point_near(const Vec2& p, double u_guess) const;
  double distance(const Vec2& p) const { return closest_point(p).distance_m; }
  /// [rt] One Gauss-Newton step of the foot-point parameter of p from u (clamped to the range):
  /// u + (p - C(u)).C'(u) / |C'(u)|^2. Cheap; converges fast from a close guess (fitting).
  double project_step(const Vec2& p, double u) const;

  /// Rigid motion of the curve: control points mapped by T (a B-spline is affine invariant).
  void transform(const Pose2& T);
  /// Same curve, opposite direction; the parameter range is kept.
  void reverse();
  /// Boehm knot insertion (curve unchanged). False when full, u outside the open range, or the
  /// knot would exceed multiplicity degree.
  bool insert_knot(double u);
  /// Grows the curve at one end with new ordered points (continuing from that end) by refitting
  /// the old part, sampled densely and weighted, together with the new points; the old part
  /// moves by well under a millimetre for smooth walls. False when there is no room or the
  /// refit fails (the curve is then unchanged). Defined in bspline_fit.cpp.
  bool extend(std::span<const Vec2> new_points, bool at_end, const BSplineFitParams& params,
              BSplineFitWorkspace& ws);
  /// Cuts at u (strictly inside the range): this keeps [u_min, u], second gets [u, u_max].
  /// False when u is not inside or a part would exceed the capacity.
  bool split(double u, BSpline2& second);
  /// Points at equal arc-length steps from the start, the end point last; returns how many
  /// were written (at most out.size()).
  int sample_equal_arclength(double step_m, std::span<Vec2> out) const;

 private:
  Vec2 derivative_in_span(int span, double u, int order) const;
  double span_length(int span) const;
  // Adds the 5-point Gauss-Legendre arc length of [lo, lo + 2 hw] of span s to total (one part
  // of length_between's rule; sample_equal_arclength's parts and their starts).
  void add_part_length(int span, double lo, double hw, double& total) const;
  // The parameter in span s at which the arc length from the span's start equals target_m:
  // Newton on the length, kept inside a shrinking bracket so it never leaves the span.
  double solve_length_in_span(int span, double target_m, double u_guess) const;

  std::array<Vec2, kMaxControlPoints> ctrl_{};
  std::array<double, kMaxKnots> knots_{};
  int degree_ = 0;
  int n_ = 0;
};

}  // namespace splam::core
