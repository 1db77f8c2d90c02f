#include "core/geometry/pose2.hpp"

namespace splam::core {

double wrap_angle(double angle_rad) {
  constexpr double kPi = std::numbers::pi;
  double a = std::fmod(angle_rad + kPi, 2.0 * kPi);
  if (a < 0.0) a += 2.0 * kPi;
  a -= kPi;
  // fmod maps +pi to -pi; the contract is (-pi, pi].
  return a <= -kPi ? kPi : a;
}

Pose2 Pose2::inverse() const {
  const double c = std::cos(th_rad), s = std::sin(th_rad);
  return {-(c * x_m + s * y_m), -(-s * x_m + c * y_m), wrap_angle(-th_rad)};
}

Pose2 Pose2::operator*(const Pose2& rhs) const {
  const Vec2 t = transform(rhs.translation());
  return {t.x(), t.y(), wrap_angle(th_rad + rhs.th_rad)};
}

Pose2 interpolate(const Pose2& a, const Pose2& b, double s) {
  return {a.x_m + s * (b.x_m - a.x_m), a.y_m + s * (b.y_m - a.y_m),
          wrap_angle(a.th_rad + s * wrap_angle(b.th_rad - a.th_rad))};
}

}  // namespace splam::core
