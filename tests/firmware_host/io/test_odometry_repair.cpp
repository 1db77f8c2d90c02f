// OdometryRepair: a log whose odometry advances while it reports reversing has those steps turned
// back; consistent odometry passes through untouched.
#include <catch2/catch.hpp>
#include <cmath>

#include "core/geometry/pose2.hpp"
#include "firmware_host/io/odometry_repair.hpp"

using splam::core::Pose2;
using splam::host::io::OdometryRepair;

namespace {

// A robot driving at tv along an arc of turn rate w, sampled every dt: the true poses, and what a
// log that integrated |tv| would write.
struct Drive {
  Pose2 truth{1.0, 2.0, 0.3}, logged{1.0, 2.0, 0.3};
  void step(double tv, double w, double dt) {
    truth = truth * Pose2{tv * dt, 0.0, w * dt};
    logged = logged * Pose2{std::abs(tv) * dt, 0.0, w * dt};
  }
};

}  // namespace

TEST_CASE("odometry repair leaves forward driving untouched", "[host][io]") {
  OdometryRepair rep;
  Drive d;
  rep.on_odom(d.logged, 0.4);
  for (int i = 0; i < 50; ++i) {
    d.step(0.4, 0.2, 0.1);
    rep.on_odom(d.logged, 0.4);
    const Pose2 p = rep.at(d.logged);
    CHECK(p.x_m == Approx(d.logged.x_m).margin(1e-9));
    CHECK(p.y_m == Approx(d.logged.y_m).margin(1e-9));
    CHECK(p.th_rad == Approx(d.logged.th_rad).margin(1e-9));
  }
  CHECK(rep.reversed_steps() == 0);
  CHECK(rep.odom_steps() == 50);
}

TEST_CASE("odometry repair reverses the steps a log advanced while reporting tv below zero", "[host][io]") {
  OdometryRepair rep;
  Drive d;
  rep.on_odom(d.logged, 0.0);
  // 2 s forward, 3 s backwards turning, 2 s forward again.
  auto phase = [&](double tv, double w, int steps) {
    for (int i = 0; i < steps; ++i) {
      d.step(tv, w, 0.1);
      rep.on_odom(d.logged, tv);
    }
  };
  phase(0.5, 0.0, 20);
  phase(-0.5, 0.3, 30);
  // The logged odometry is now far off (it drove 1.5 m forward instead of back) ...
  REQUIRE((d.logged.translation() - d.truth.translation()).norm() > 2.5);
  // ... the repaired one follows the truth (to second order in the turn per step).
  Pose2 p = rep.at(d.logged);
  CHECK((p.translation() - d.truth.translation()).norm() < 0.01);
  CHECK(std::abs(splam::core::wrap_angle(p.th_rad - d.truth.th_rad)) < 1e-9);
  phase(0.5, -0.1, 20);
  p = rep.at(d.logged);
  CHECK((p.translation() - d.truth.translation()).norm() < 0.02);
  CHECK(rep.reversed_steps() == 30);
}

TEST_CASE("odometry repair applies to a laser line between two ODOM lines while reversing", "[host][io]") {
  OdometryRepair rep;
  const Pose2 start{0.0, 0.0, 0.0};
  rep.on_odom(start, -0.5);
  // The log interpolated the laser line's odometry 5 cm ahead of the last ODOM pose.
  const Pose2 logged_laser{0.05, 0.0, 0.0};
  const Pose2 p = rep.at(logged_laser);
  CHECK(p.x_m == Approx(-0.05).margin(1e-12));
  // Standing still with a negative tv (noise) changes nothing.
  const Pose2 q = rep.at(start);
  CHECK(q.x_m == Approx(0.0).margin(1e-12));
  // Not yet any ODOM line: the pose passes through.
  OdometryRepair empty;
  CHECK(empty.at(logged_laser).x_m == Approx(0.05));
}
