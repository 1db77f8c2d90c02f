#pragma once
// Planar rigid poses and the small helpers every layer shares. Frames are named in variables
// (T_map_base: the base frame expressed in the map frame); composing T_a_b * T_b_c gives T_a_c.
#include <Eigen/Core>
#include <cmath>
#include <numbers>

namespace splam::core {

using Vec2 = Eigen::Vector2d;

/// Wraps an angle to (-pi, pi], the convention of every output file.
double wrap_angle(double angle_rad);

struct Pose2 {
  double x_m = 0.0;
  double y_m = 0.0;
  double th_rad = 0.0;

  Vec2 translation() const { return {x_m, y_m}; }

  /// Maps a point given in this pose's frame into the parent frame.
  Vec2 transform(const Vec2& p) const {
    const double c = std::cos(th_rad), s = std::sin(th_rad);
    return {x_m + c * p.x() - s * p.y(), y_m + s * p.x() + c * p.y()};
  }

  /// Maps a point given in the parent frame into this pose's frame.
  Vec2 inverse_transform(const Vec2& p) const {
    const double c = std::cos(th_rad), s = std::sin(th_rad);
    const double dx = p.x() - x_m, dy = p.y() - y_m;
    return {c * dx + s * dy, -s * dx + c * dy};
  }

  Pose2 inverse() const;
  /// T_a_b * T_b_c = T_a_c; the heading is wrapped.
  Pose2 operator*(const Pose2& rhs) const;
};

/// The pose of b in a's frame: inv(T_w_a) * T_w_b.
inline Pose2 between(const Pose2& T_w_a, const Pose2& T_w_b) { return T_w_a.inverse() * T_w_b; }

/// Linear interpolation of poses (heading along the shorter arc); s in [0, 1].
Pose2 interpolate(const Pose2& a, const Pose2& b, double s);

}  // namespace splam::core
