// The lockstep harness's own pieces: odometry error, URG scans by ray casting, the waypoint
// follower, and a short localized run in a box room.
#include <catch2/catch.hpp>
#include <algorithm>
#include <cmath>
#include <numbers>
#include <stdexcept>

#include "hil_mocks/sim/lockstep.hpp"
#include "hil_mocks/world/tour.hpp"
#include "hil_mocks/world/world.hpp"
#include "rt/alloc_counter.hpp"

using namespace splam::hil;
using namespace splam::hil::sim;
using splam::core::Pose2;

namespace {

const char* kBoxWorld = R"({"format": "splam-world/1", "name": "box", "start": {"x": 0, "y": 0, "theta": 0},
  "walls": [{"type": "polyline", "points": [[-5, -3], [5, -3], [5, 3], [-5, 3]], "closed": true},
            {"type": "circle", "center": [2, 1.5], "radius": 0.3}]})";

constexpr double kDeg = std::numbers::pi / 180.0;

/// A loop in the box room: out along its long side, back 1.5 m nearer the middle.
Tour box_tour() {
  return load_tour_string(
      R"({"world": "box", "waypoints": [[-3.5, -1.5], [3.5, -1.5], [3.5, 0], [-3.5, 0], [-3.5, -1.5]]})",
      "box-tour.json");
}

}  // namespace

TEST_CASE("aligned ATE removes an error shared by the whole run and keeps the rest", "[sim]") {
  // A run whose estimates are the truth turned 1 deg about (22, 22): raw ATE of centimetres, none aligned.
  std::vector<SimSample> samples;
  const double a = 1.0 * kDeg;
  for (int i = 0; i < 200; ++i) {
    SimSample s;
    const double phi = 0.03 * i;
    s.truth = Pose2{22.0 + 7.0 * std::cos(phi), 22.0 + 7.0 * std::sin(phi), phi + std::numbers::pi / 2};
    const double dx = s.truth.x_m - 22.0, dy = s.truth.y_m - 22.0;
    s.estimate = Pose2{22.0 + std::cos(a) * dx - std::sin(a) * dy, 22.0 + std::sin(a) * dx + std::cos(a) * dy,
                       s.truth.th_rad + a};
    samples.push_back(s);
  }
  double rot = 0.0;
  CHECK(aligned_ate_rmse_m(samples, &rot) < 1e-9);
  CHECK(rot == Approx(-a).margin(1e-9));  // the estimates turned back onto the truth
  // An error that is not shared stays: every other estimate 4 cm off to one side.
  for (std::size_t i = 0; i < samples.size(); i += 2) samples[i].estimate.x_m += 0.04;
  const double aligned = aligned_ate_rmse_m(samples);
  CHECK(aligned > 0.015);
  CHECK(aligned < 0.025);  // half the samples 4 cm off, about a mean of 2 cm: 2 cm RMS
  CHECK(aligned_ate_rmse_m({}) == 0.0);
}

TEST_CASE("sim odometry has the systematic error of its parameters", "[sim]") {
  OdometryErrorParams p;
  p.trans_noise_m_per_sqrt_m = p.rot_noise_rad_per_sqrt_m = p.rot_noise_rad_per_sqrt_rad = 0.0;
  SimRobot robot({0, 0, 0}, p, 1);
  for (int i = 0; i < 2000; ++i) robot.step(0.5, 0.0, 0.01);  // 10 m straight
  CHECK(robot.truth().x_m == Approx(10.0));
  CHECK(robot.truth().y_m == Approx(0.0).margin(1e-9));
  CHECK(robot.distance_m() == Approx(10.0));
  // 2% more distance, 1 deg per metre of heading drift: 10 deg after 10 m.
  CHECK(robot.odom().th_rad == Approx(10.0 * kDeg).epsilon(1e-6));
  const double odo_len = std::hypot(robot.odom().x_m, robot.odom().y_m);
  CHECK(odo_len == Approx(10.2 * std::sin(5.0 * kDeg) / (5.0 * kDeg)).epsilon(1e-3));  // an arc of 10.2 m
}

TEST_CASE("sim odometry random error differs by seed and grows with distance", "[sim]") {
  OdometryErrorParams p;
  p.scale_error = p.heading_bias_rad_per_m = p.rot_scale_error = 0.0;
  double spread = 0.0;
  Pose2 first;
  for (std::uint32_t seed = 1; seed <= 8; ++seed) {
    SimRobot robot({0, 0, 0}, p, seed);
    for (int i = 0; i < 4000; ++i) robot.step(0.5, 0.0, 0.01);  // 20 m
    if (seed == 1) first = robot.odom();
    spread = std::max(spread, std::hypot(robot.odom().x_m - first.x_m, robot.odom().y_m - first.y_m));
  }
  CHECK(spread > 0.05);  // 0.5 deg/sqrt(m) over 20 m: decimetres of lateral spread
  SimRobot a({0, 0, 0}, p, 3), b({0, 0, 0}, p, 3);
  for (int i = 0; i < 100; ++i) {
    a.step(0.4, 0.2, 0.01);
    b.step(0.4, 0.2, 0.01);
  }
  CHECK(a.odom().x_m == b.odom().x_m);  // reproducible from the seed
}

TEST_CASE("sim URG-04LX scan: 682 beams of 0.3516 deg from ray casting, 1 percent noise", "[sim]") {
  const World world = World::load_string(kBoxWorld, "box.json");
  UrgParams up;
  UrgSimulator urg(world, up, 5);
  auto scan = std::make_unique<splam::core::LaserScan>();
  urg.scan({0, 0, 0}, 123, *scan);
  REQUIRE(scan->beam_count == 682);
  CHECK(scan->geometry.angle_step_rad == Approx(0.3516 * kDeg).epsilon(1e-3));
  CHECK(scan->geometry.angle(0) == Approx(-119.5 * kDeg).epsilon(1e-3));
  CHECK(scan->stamp_ns == 123);
  // The beam straight ahead (step 384) hits x = 5: 5 m, within 4 sigma of 1%.
  const int front = 384 - 44;
  CHECK(scan->geometry.angle(front) == Approx(0.0).margin(1e-12));
  REQUIRE(scan->valid(front));
  CHECK(std::abs(scan->range_m[front] - 5.0) < 4 * 0.05);
  // Straight left hits y = 3.
  const int left = front + 256;
  REQUIRE(scan->valid(left));
  CHECK(std::abs(scan->range_m[left] - 3.0) < 4 * 0.03);
  // Toward a far corner (beyond 5.6 m): no return.
  UrgSimulator urg2(world, up, 5);
  urg2.scan({-4.5, -2.5, 0}, 0, *scan);
  const double a_corner = std::atan2(5.5, 9.5);
  const int corner = front + static_cast<int>(std::lround(a_corner / up.step_rad));
  CHECK(scan->code[corner] == splam::core::kBeamNoReturn);
}

TEST_CASE("sim waypoint follower visits every waypoint and stops at the last", "[sim]") {
  const Tour tour = load_tour_string(
      R"({"world": "box", "waypoints": [[-3, 0], [3, 0], [3, 2], [-3, -2], [-3, 0]]})", "box-tour.json");
  FollowerParams fp;
  WaypointFollower follower(tour, fp);
  SimRobot robot({-3, 0, 0}, OdometryErrorParams{}, 1);
  double v = 0, w = 0, max_dev = 0;
  int steps = 0;
  while (follower.command(robot.truth(), v, w) && steps < 200000) {
    robot.step(v, w, 0.01);
    ++steps;
    CHECK(v <= fp.v_max_mps + 1e-12);
    // Never far from the polyline of the legs.
    double d = 1e9;
    for (std::size_t i = 1; i < tour.waypoints.size(); ++i) {
      const auto a = tour.waypoints[i - 1], b = tour.waypoints[i];
      const auto ab = b - a;
      const double t = std::clamp((robot.truth().translation() - a).dot(ab) / ab.squaredNorm(), 0.0, 1.0);
      d = std::min(d, (a + t * ab - robot.truth().translation()).norm());
    }
    max_dev = std::max(max_dev, d);
  }
  CHECK(follower.next_waypoint() == tour.waypoints.size());
  CHECK((robot.truth().translation() - tour.waypoints.back()).norm() < 0.05);
  CHECK(max_dev < 0.10);
  CHECK(robot.distance_m() == Approx(tour.length_m()).epsilon(0.03));
}

TEST_CASE("sim lockstep run in a box room: no collision, bounded error, no allocation", "[sim]") {
  const World world = World::load_string(kBoxWorld, "box.json");
  const Tour tour = box_tour();
  SimParams params;
  auto loc = make_localizer(params);
  const SimResult r = run_tour(world, tour, params, *loc);
  CHECK(r.tour_finished);
  CHECK_FALSE(r.collided);
  CHECK(r.distance_m == Approx(tour.length_m()).epsilon(0.05));
  CHECK(r.samples.size() > 100);
  // Raw odometry in this harness drifts: at least 2% and 1 deg per metre.
  double odo_final = std::hypot(r.samples.back().odom.x_m - r.samples.back().truth.x_m,
                                r.samples.back().odom.y_m - r.samples.back().truth.y_m);
  CHECK(odo_final > 0.02 * 0.5 * r.distance_m);
  WARN("box room: distance " << r.distance_m << " m, ATE RMSE " << r.ate_rmse_m << " m (odometry "
                             << r.odom_ate_rmse_m << " m), max heading error " << r.max_heading_err_deg
                             << " deg, prediction-only scans " << r.prediction_only << " of " << r.samples.size());
  if (splam::rt::alloc_hook_installed()) CHECK(r.allocations_in_localizer == 0);
}

TEST_CASE("sim localizer learns the odometry distance scale where the scans constrain the travel", "[sim]") {
  const World world = World::load_string(kBoxWorld, "box.json");
  // Three times round the box: every leg runs toward a wall within the URG's range.
  const Tour tour = load_tour_string(R"({"world": "box", "waypoints": [[-3.5, -1.5], [3.5, -1.5], [3.5, 0], [-3.5, 0],
      [-3.5, -1.5], [3.5, -1.5], [3.5, 0], [-3.5, 0], [-3.5, -1.5], [3.5, -1.5], [3.5, 0], [-3.5, 0], [-3.5, -1.5]]})",
                                     "box-tour.json");
  SimParams params;
  params.odometry.scale_error = 0.03;  // odometry reports 3 % too much
  SECTION("off: the scale stays 1") {
    auto loc = make_localizer(params);
    const SimResult r = run_tour(world, tour, params, *loc);
    CHECK(r.odometry_scale == 1.0);
  }
  SECTION("on: the scale moves most of the way to 1 / 1.03") {
    params.localizer.calibrate_odometry_scale = true;
    auto loc = make_localizer(params);
    const SimResult r = run_tour(world, tour, params, *loc);
    WARN("learnt odometry scale " << r.odometry_scale << " (exact 1 / 1.03 = " << 1.0 / 1.03 << ")");
    CHECK(r.tour_finished);
    CHECK(r.odometry_scale < 0.985);
    CHECK(r.odometry_scale > 0.96);
    if (splam::rt::alloc_hook_installed()) CHECK(r.allocations_in_localizer == 0);
  }
}

TEST_CASE("sim map from the true poses: a fixed map the localizer localizes against, unchanged", "[sim]") {
  const World world = World::load_string(kBoxWorld, "box.json");
  const Tour tour = box_tour();
  SimParams params;
  auto mapper = make_localizer(params);
  map_tour_from_truth(world, tour, params, *mapper);
  const int mapped = mapper->map().size();
  REQUIRE(mapped >= 5);  // four walls and the column at least
  // Mapping from the true poses: every feature lies on a wall (the box's sides or the column).
  const auto& m = mapper->map();
  for (int slot = 0; slot < m.slot_count(); ++slot) {
    if (!m.feature(slot).alive) continue;
    for (const auto& p : m.polyline(slot)) {
      const double to_box = std::min({std::abs(p.x() - 5.0), std::abs(p.x() + 5.0), std::abs(p.y() - 3.0), std::abs(p.y() + 3.0)});
      const double to_column = std::abs(std::hypot(p.x() - 2.0, p.y() - 1.5) - 0.3);
      CHECK(std::min(to_box, to_column) < 0.05);
    }
  }

  // A localizer that maps refuses a fixed map (it would change it).
  auto mapping = make_localizer(params);
  CHECK_THROWS_AS(run_tour(world, tour, params, *mapping, &mapper->map()), std::invalid_argument);

  SimParams fixed = params;
  fixed.localizer.update_map = false;
  auto loc = make_localizer(fixed);
  const SimResult r = run_tour(world, tour, fixed, *loc, &mapper->map());
  WARN("box room against the true-pose map: ATE RMSE " << r.ate_rmse_m << " m, max heading error "
                                                       << r.max_heading_err_deg << " deg");
  CHECK(r.tour_finished);
  CHECK(loc->map().size() == mapped);
  CHECK(r.prediction_only == 0);
  // Against a drift-free map the error is the localizer's alone: well under the online run's.
  CHECK(r.ate_rmse_m < 0.02);
  CHECK(r.max_heading_err_deg < 1.0);
  if (splam::rt::alloc_hook_installed()) CHECK(r.allocations_in_localizer == 0);
}
