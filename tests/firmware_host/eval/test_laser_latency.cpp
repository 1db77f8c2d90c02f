#include <catch2/catch.hpp>
#include <cmath>
#include <cstdint>

#include "core/localization/odometry_buffer.hpp"
#include "firmware_host/eval/laser_latency.hpp"

using splam::core::OdometryBuffer;
using splam::core::Pose2;
using splam::host::eval::LaserLatencyEstimator;

namespace {

// A robot turning back and forth (0.6 rad/s peaks, period 4 s).
double heading_at(double t_s) { return 0.4 * std::sin(1.5 * t_s); }

constexpr std::int64_t kNs = 1'000'000'000;

// Odometry at 10 Hz (and at each scan's stamp) and scans at 5 Hz whose true heading is the odometry's delay_s earlier;
// every scan localized unless every_other_fails (then odd scans are prediction-only and carry the
// odometry's own heading, which must not teach anything).
LaserLatencyEstimator run(double delay_s, bool every_other_fails, int scans = 400, double initial_s = 0.0) {
  OdometryBuffer odo(256, 0);
  LaserLatencyEstimator est(0.2, 0.01, 100, initial_s);
  std::int64_t t_odo = 0;
  for (int k = 0; k < scans; ++k) {
    const std::int64_t t_scan = 50'000'000 + static_cast<std::int64_t>(k) * (kNs / 5);
    while (t_odo <= t_scan) {
      odo.push(t_odo, {0.0, 0.0, heading_at(1e-9 * static_cast<double>(t_odo))});
      t_odo += kNs / 10;
    }
    // The log's odometry at the scan's stamp, as splam-offline pushes it.
    odo.push(t_scan, {0.0, 0.0, heading_at(1e-9 * static_cast<double>(t_scan))});
    const bool localized = !(every_other_fails && k % 2 == 1);
    const double t_s = 1e-9 * static_cast<double>(t_scan);
    est.add(t_scan, localized ? heading_at(t_s - delay_s) : heading_at(t_s), localized, odo);
  }
  return est;
}

}  // namespace

TEST_CASE("laser latency: the delay between scans and odometry is learnt to the step", "[host][eval]") {
  CHECK(run(0.09, false).latency_s() == Approx(0.09).margin(0.011));
  CHECK(run(0.13, false).latency_s() == Approx(0.13).margin(0.011));
}

TEST_CASE("laser latency: scans in step with the odometry learn none", "[host][eval]") {
  const LaserLatencyEstimator e = run(0.0, false);
  CHECK(e.latency_s() == Approx(0.0).margin(1e-12));
  CHECK(e.score(0) < e.score(5));
}

TEST_CASE("laser latency: prediction-only scans teach nothing", "[host][eval]") {
  // Half the scans fall back on the odometry (their heading is the odometry's, no delay): only
  // pairs of localized scans count, and there are none here.
  const LaserLatencyEstimator e = run(0.1, true);
  CHECK(e.pairs() == 0);
  CHECK(e.latency_s() == Approx(0.0).margin(1e-12));
}

TEST_CASE("laser latency: the initial value holds until enough pairs are scored", "[host][eval]") {
  const LaserLatencyEstimator few = run(0.1, false, 50, 0.05);  // 49 pairs < 100
  CHECK(few.latency_s() == Approx(0.05));
  const LaserLatencyEstimator many = run(0.1, false, 400, 0.05);
  CHECK(many.latency_s() == Approx(0.1).margin(0.011));
  CHECK(many.candidates() == 21);  // 0 .. 0.2 s in 0.01 s steps
}
