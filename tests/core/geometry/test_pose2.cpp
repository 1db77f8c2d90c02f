#include <catch2/catch.hpp>
#include <numbers>

#include "core/geometry/pose2.hpp"

using splam::core::Pose2;
using splam::core::wrap_angle;
constexpr double kPi = std::numbers::pi;

TEST_CASE("wrap_angle maps to the half-open interval -pi to pi") {
  CHECK(wrap_angle(kPi) == Approx(kPi));
  CHECK(wrap_angle(-kPi) == Approx(kPi));
  CHECK(wrap_angle(3 * kPi / 2) == Approx(-kPi / 2));
  CHECK(wrap_angle(-5 * kPi / 2) == Approx(-kPi / 2));
  CHECK(wrap_angle(0.25) == Approx(0.25));
}

TEST_CASE("pose composition and inverse") {
  const Pose2 T_a_b{1.0, 2.0, kPi / 2};
  const Pose2 T_b_c{3.0, 0.0, kPi / 2};
  const Pose2 T_a_c = T_a_b * T_b_c;
  CHECK(T_a_c.x_m == Approx(1.0));
  CHECK(T_a_c.y_m == Approx(5.0));
  CHECK(T_a_c.th_rad == Approx(kPi));
  const Pose2 I = T_a_c * T_a_c.inverse();
  CHECK(I.x_m == Approx(0.0).margin(1e-12));
  CHECK(I.y_m == Approx(0.0).margin(1e-12));
  CHECK(I.th_rad == Approx(0.0).margin(1e-12));
  const auto p = T_a_b.transform({1.0, 0.0});
  CHECK(p.x() == Approx(1.0));
  CHECK(p.y() == Approx(3.0));
  const auto q = T_a_b.inverse_transform(p);
  CHECK(q.x() == Approx(1.0));
  CHECK(q.y() == Approx(0.0).margin(1e-12));
}

TEST_CASE("pose interpolation takes the short way round") {
  const Pose2 a{0, 0, kPi - 0.1}, b{2, 0, -kPi + 0.1};
  const Pose2 m = splam::core::interpolate(a, b, 0.5);
  CHECK(m.x_m == Approx(1.0));
  CHECK(std::abs(m.th_rad) == Approx(kPi));
}
