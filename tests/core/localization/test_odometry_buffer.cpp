#include <catch2/catch.hpp>

#include "core/localization/odometry_buffer.hpp"
#include "rt/alloc_counter.hpp"

using namespace splam::core;

TEST_CASE("odometry buffer interpolates at a scan time", "[core][localization]") {
  OdometryBuffer buf(8, 50'000'000);
  Pose2 p;
  CHECK(buf.lookup(0, p) == OdomStatus::kEmpty);
  REQUIRE(buf.push(1'000'000'000, {0.0, 0.0, 3.0}) == OdomStatus::kOk);
  REQUIRE(buf.push(1'100'000'000, {1.0, 2.0, -3.0}) == OdomStatus::kOk);
  REQUIRE(buf.lookup(1'025'000'000, p) == OdomStatus::kOk);
  CHECK(p.x_m == Approx(0.25));
  CHECK(p.y_m == Approx(0.5));
  // 3.0 -> -3.0 the short way passes through pi.
  CHECK(std::abs(wrap_angle(p.th_rad - (3.0 + 0.25 * (2 * std::numbers::pi - 6.0)))) < 1e-9);
  CHECK(buf.lookup(999'000'000, p) == OdomStatus::kTooOld);
  CHECK(buf.lookup(1'140'000'000, p) == OdomStatus::kExtrapolated);
  CHECK(p.x_m == Approx(1.0));
  CHECK(buf.lookup(1'200'000'000, p) == OdomStatus::kTooNew);
  CHECK(buf.push(1'050'000'000, {}) == OdomStatus::kNotMonotonic);
}

TEST_CASE("odometry buffer drops the oldest when full and never allocates", "[core][localization]") {
  OdometryBuffer buf(4);
  splam::rt::AllocationScope scope;
  for (int i = 0; i < 10; ++i) REQUIRE(buf.push(i * 1000, {double(i), 0.0, 0.0}) == OdomStatus::kOk);
  Pose2 p;
  CHECK(buf.size() == 4);
  CHECK(buf.oldest_ns() == 6000);
  CHECK(buf.lookup(5000, p) == OdomStatus::kTooOld);
  REQUIRE(buf.lookup(7500, p) == OdomStatus::kOk);
  CHECK(p.x_m == Approx(7.5));
  CHECK(scope.count() == 0);
}
