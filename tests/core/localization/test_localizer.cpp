#include <catch2/catch.hpp>
#include <Eigen/LU>
#include <memory>
#include <numbers>
#include <random>
#include <utility>
#include <vector>

#include "core/localization/localizer.hpp"
#include "rt/alloc_counter.hpp"
#include "synthetic.hpp"

using namespace splam::core;
using splam::test::ray_scan;
using splam::test::Rig;
using splam::test::ScanSpec;
using splam::test::simple_lines;

namespace {

const char* kRoom = R"({"format": "splam-world/1", "name": "room", "start": {"x": 2, "y": 3, "theta": 0},
  "walls": [
    {"type": "polyline", "points": [[0, 0], [8, 0], [8, 6], [0, 6]], "closed": true},
    {"type": "segment", "from": [3.5, 1.5], "to": [5.0, 2.3]},
    {"type": "polyline", "points": [[5, 4], [6, 4], [6, 5]]}
  ]})";

// A long straight corridor: with a 5.6 m laser its ends are never seen.
const char* kCorridor = R"({"format": "splam-world/1", "name": "corridor", "start": {"x": 0, "y": 1, "theta": 0},
  "walls": [
    {"type": "polyline", "points": [[-40, 0], [40, 0], [40, 2], [-40, 2]], "closed": true}
  ]})";

// A round room (radius 2.5 m) with an opening to the east into a short dead end.
const char* kRoundRoom = R"({"format": "splam-world/1", "name": "round", "start": {"x": 1.2, "y": 0, "theta": 1.5708},
  "walls": [{"type": "arc", "center": [0, 0], "radius": 2.5, "start_deg": 20, "end_deg": 340},
            {"type": "segment", "from": [2.349, 0.855], "to": [4.0, 0.855]},
            {"type": "segment", "from": [2.349, -0.855], "to": [4.0, -0.855]},
            {"type": "segment", "from": [4.0, -0.855], "to": [4.0, 0.855]}]})";

double pos_err(const Pose2& a, const Pose2& b) { return std::hypot(a.x_m - b.x_m, a.y_m - b.y_m); }
double rot_err(const Pose2& a, const Pose2& b) { return std::abs(wrap_angle(a.th_rad - b.th_rad)); }

}  // namespace

TEST_CASE("first scan initializes the map at the given pose", "[core][localization]") {
  Rig rig(kRoom);
  const Pose2 truth{2.0, 3.0, 0.3};
  rig.loc.reset(truth);
  const auto r = rig.step(truth, {});
  CHECK(r.status == LocStatus::kInitialized);
  CHECK(pos_err(r.T_map_base, truth) == 0.0);
  CHECK(r.observed > 3);
  CHECK(r.added == rig.loc.map().size());
  CHECK(rig.loc.map().size() >= 4);
  // Every map line lies on a wall of the world (the map frame is the world frame here).
  for (const MapFeature& f : rig.loc.map().slots()) {
    if (!f.alive) continue;
    for (const Vec2& e : f.ends) CHECK(rig.world.clearance_m(e) < 0.03);
  }
}

TEST_CASE("pose correction recovers a known odometry offset", "[core][localization]") {
  Rig rig(kRoom);
  const Pose2 t0{2.0, 3.0, 0.3};
  rig.loc.reset(t0);
  rig.step(t0, {});
  const Pose2 motion{0.3, 0.05, 0.05};
  const Pose2 t1 = t0 * motion;
  // Odometry over-reports: 8 cm forward, 6 cm sideways, 2 degrees.
  const Pose2 odo1 = Pose2{} * Pose2{motion.x_m + 0.08, motion.y_m - 0.06, motion.th_rad + 0.035};
  const auto r = rig.step(t1, odo1);
  REQUIRE(r.status == LocStatus::kLocalized);
  CHECK(r.degenerate_dims == 0);
  CHECK(pos_err(r.T_map_base, t1) < 0.01);
  CHECK(rot_err(r.T_map_base, t1) < 0.003);
  CHECK(r.matched >= 3);
  CHECK(r.quality > 0.5);
  CHECK(r.covariance(0, 0) > 0.0);
  CHECK(r.covariance(0, 0) < 1e-3);
}

TEST_CASE("associations pair each observed wall with the map wall it came from", "[core][localization]") {
  Rig rig(kRoom);
  const Pose2 t0{2.0, 3.0, 0.0};
  rig.loc.reset(t0);
  rig.step(t0, {});
  const Pose2 motion{0.5, 0.0, 0.2};
  const Pose2 t1 = t0 * motion;
  // 15 cm and 4 degrees of odometry error.
  const auto r = rig.step(t1, Pose2{motion.x_m + 0.12, motion.y_m + 0.09, motion.th_rad - 0.07});
  REQUIRE(r.status == LocStatus::kLocalized);
  int checked = 0;
  const Pose2 T_map_laser = t1;  // the laser sits on the base centre here
  for (int i = 0; i < rig.fs->count; ++i) {
    const int slot = rig.loc.associated_slot(i);
    if (slot < 0) continue;
    const Feature& f = rig.fs->items[static_cast<std::size_t>(i)];
    // The observed points, placed at the true pose, lie on the associated map feature.
    const Vec2 mid = T_map_laser.transform(rig.fs->points[static_cast<std::size_t>((f.first_point + f.last_point) / 2)]);
    CHECK(rig.loc.map().closest(slot, mid).distance_m < 0.03);
    ++checked;
  }
  CHECK(checked >= 3);
}

TEST_CASE("a wall far from every map feature is not associated but added", "[core][localization]") {
  const char* before = R"({"format": "splam-world/1", "name": "a", "start": {"x": 2, "y": 3, "theta": 0},
    "walls": [{"type": "polyline", "points": [[0, 0], [8, 0], [8, 6], [0, 6]], "closed": true}]})";
  const char* after = R"({"format": "splam-world/1", "name": "b", "start": {"x": 2, "y": 3, "theta": 0},
    "walls": [{"type": "polyline", "points": [[0, 0], [8, 0], [8, 6], [0, 6]], "closed": true},
              {"type": "segment", "from": [3.5, 4.6], "to": [4.5, 4.2]}]})";
  Rig rig(before);
  const Pose2 t0{2.0, 3.0, 0.0};
  rig.loc.reset(t0);
  rig.step(t0, {});
  const int before_count = rig.loc.map().size();
  Rig rig2(after);
  const LaserScan scan = ray_scan(rig2.world, t0, rig2.spec);
  simple_lines(scan, *rig.fs);
  const auto r = rig.loc.process_features(*rig.fs, {});
  REQUIRE(r.status == LocStatus::kLocalized);
  CHECK(r.added >= 1);
  CHECK(rig.loc.map().size() > before_count);
  CHECK(pos_err(r.T_map_base, t0) < 0.01);
}

TEST_CASE("in a straight corridor the along-corridor direction keeps the odometry", "[core][localization]") {
  Rig rig(kCorridor);
  const Pose2 t0{0.0, 1.0, 0.0};
  rig.loc.reset(t0);
  rig.step(t0, {});
  const Pose2 t1{1.0, 1.0, 0.0};
  // Odometry: 20 cm too far along, 5 cm across, 1 degree.
  const Pose2 odo{1.2, 0.05, 0.0175};
  const auto r = rig.step(t1, odo);
  REQUIRE(r.status == LocStatus::kLocalized);
  CHECK(r.degenerate_dims == 1);
  const Pose2 pred = t0 * odo;
  CHECK(std::abs(r.T_map_base.x_m - pred.x_m) < 0.01);  // along: the prediction
  CHECK(std::abs(r.T_map_base.y_m - 1.0) < 0.01);       // across: corrected
  CHECK(rot_err(r.T_map_base, t1) < 0.003);             // heading: corrected
  // The covariance says the along direction is the uncertain one.
  CHECK(r.covariance(0, 0) > 10.0 * r.covariance(1, 1));
}

TEST_CASE("too few matches fall back to the prediction and lower the quality", "[core][localization]") {
  Rig rig(kRoom);
  const Pose2 t0{2.0, 3.0, 0.0};
  rig.loc.reset(t0);
  rig.step(t0, {});
  FeatureSet& empty = *rig.fs;
  empty.count = 0;
  empty.point_count = 0;
  double q = 1.0;
  for (int i = 1; i <= 3; ++i) {
    const auto r = rig.loc.process_features(empty, Pose2{0.1 * i, 0.0, 0.0});
    CHECK(r.status == LocStatus::kPredictionOnly);
    CHECK(r.consecutive_fallbacks == i);
    CHECK(r.quality < q);
    q = r.quality;
    CHECK(r.T_map_base.x_m == Approx(2.0 + 0.1 * i));
  }
  // A good scan again: localized, the count resets.
  const auto r = rig.step(Pose2{2.3, 3.0, 0.0}, Pose2{0.3, 0.0, 0.0});
  CHECK(r.status == LocStatus::kLocalized);
  CHECK(r.consecutive_fallbacks == 0);
}

TEST_CASE("localization over a drive stays within centimetres with noisy odometry", "[core][localization]") {
  Rig rig(kRoom);
  Pose2 truth{2.0, 3.0, 0.0};
  Pose2 odo{};
  rig.loc.reset(truth);
  rig.step(truth, odo);
  std::mt19937 rng(7);
  std::normal_distribution<double> n01(0.0, 1.0);
  double max_err = 0.0, max_rot = 0.0;
  // A loop around the inner obstacle: out along y=1, up x=7, back along y=5... then home.
  const Vec2 waypoints[] = {{2.0, 0.9}, {7.0, 0.9}, {7.0, 5.3}, {2.0, 5.3}, {1.0, 3.0}, {2.0, 0.9}};
  int wp = 0;
  for (int k = 0; k < 400 && wp < 6; ++k) {
    const Vec2 goal = waypoints[wp];
    const Vec2 d = goal - truth.translation();
    if (d.norm() < 0.1) { ++wp; continue; }
    const double heading = std::atan2(d.y(), d.x());
    const double turn = std::clamp(wrap_angle(heading - truth.th_rad), -0.3, 0.3);
    const double fwd = std::abs(turn) > 0.25 ? 0.0 : std::min(0.1, d.norm());
    const Pose2 motion{fwd, 0.0, turn};
    truth = truth * motion;
    // Odometry: 3% scale and 1.5 deg/m heading bias plus noise.
    const Pose2 motion_odo{fwd * 1.03 + 0.003 * n01(rng), 0.002 * n01(rng), turn * 1.02 + 0.026 * fwd + 0.002 * n01(rng)};
    odo = odo * motion_odo;
    const auto r = rig.step(truth, odo);
    max_err = std::max(max_err, pos_err(r.T_map_base, truth));
    max_rot = std::max(max_rot, rot_err(r.T_map_base, truth));
  }
  CHECK(wp == 6);
  CHECK(max_err < 0.05);
  CHECK(max_rot < 0.026);
}

TEST_CASE("per-scan processing does not allocate", "[core][localization]") {
  Rig rig(kRoom);
  Pose2 truth{2.0, 3.0, 0.0};
  rig.loc.reset(truth);
  std::uint64_t allocs = 0;
  for (int k = 0; k < 20; ++k) {
    const LaserScan scan = ray_scan(rig.world, truth, rig.spec, &rig.rng);
    simple_lines(scan, *rig.fs);
    splam::rt::AllocationScope scope;
    rig.loc.process_features(*rig.fs, Pose2{0.05 * k, 0.0, 0.0});
    allocs += scope.count();
    truth.x_m += 0.05;
  }
  CHECK(splam::rt::alloc_hook_installed());
  CHECK(allocs == 0);
}

TEST_CASE("a full map refuses new features and says so", "[core][localization]") {
  MapParams mp;
  mp.capacity = 2;
  Rig rig(kRoom, LocalizerParams{}, mp);
  const Pose2 t0{2.0, 3.0, 0.0};
  rig.loc.reset(t0);
  const auto r = rig.step(t0, {});
  CHECK(r.observed > 2);
  CHECK(r.map_full);
  CHECK(rig.loc.map().size() == 2);
  CHECK(rig.loc.map().refused() >= 1);
  // And it goes on localizing against what it has.
  const auto r2 = rig.step(t0, {});
  CHECK(r2.map_full);
}

TEST_CASE("a feature seen once and then seen through is pruned", "[core][localization]") {
  const char* with = R"({"format": "splam-world/1", "name": "a", "start": {"x": 2, "y": 3, "theta": 0},
    "walls": [{"type": "polyline", "points": [[0, 0], [6.5, 0], [6.5, 6], [0, 6]], "closed": true},
              {"type": "segment", "from": [4.0, 2.5], "to": [4.0, 3.5]}]})";
  const char* without = R"({"format": "splam-world/1", "name": "b", "start": {"x": 2, "y": 3, "theta": 0},
    "walls": [{"type": "polyline", "points": [[0, 0], [6.5, 0], [6.5, 6], [0, 6]], "closed": true}]})";
  Rig rig(with);
  const Pose2 t0{2.0, 3.0, 0.0};
  rig.loc.reset(t0);
  rig.step(t0, {});
  const int n0 = rig.loc.map().size();
  // Someone carried the board away: the laser now sees the wall behind it.
  auto gone = splam::test::load_world(without);
  int pruned = 0;
  for (int k = 0; k < 3; ++k) {
    const LaserScan scan = ray_scan(gone, t0, rig.spec);
    simple_lines(scan, *rig.fs);
    pruned += rig.loc.process_features(*rig.fs, {}).pruned;
  }
  CHECK(pruned == 1);
  CHECK(rig.loc.map().size() < n0 + 1);
  for (const MapFeature& f : rig.loc.map().slots())
    if (f.alive) CHECK(std::abs(f.bb_min.x() - 4.0) + std::abs(f.bb_max.x() - 4.0) > 0.1);
}

TEST_CASE("with the heading recheck on, a 5 degree odometry heading error is still corrected",
          "[core][localization]") {
  LocalizerParams lp;
  lp.recheck_rotation_rad = 0.03;  // 1.7 deg: the odometry's 5 deg error below is rechecked
  lp.rotation_scale_m = 0.5;
  Rig rig(kRoom, lp);
  const Pose2 t0{2.0, 3.0, 0.3};
  rig.loc.reset(t0);
  rig.step(t0, {});
  const Pose2 motion{0.25, 0.0, 0.1};
  const Pose2 t1 = t0 * motion;
  // The odometry turns 5 degrees too far: the prediction's heading is wrong and must lose.
  const Pose2 odo1{motion.x_m, motion.y_m, motion.th_rad + 0.087};
  const auto r = rig.step(t1, odo1);
  REQUIRE(r.status == LocStatus::kLocalized);
  CHECK(rot_err(r.T_map_base, t1) < 0.003);
  CHECK(pos_err(r.T_map_base, t1) < 0.01);
}

TEST_CASE("with or without the scan-to-scan prediction a drive stays localized when the odometry turns badly", "[core][localization]") {
  // Odometry whose heading increments are off by up to 6 degrees per scan (the CARMEN logs' turn
  // errors, worse): with the increment measured against the last scan, the estimate follows.
  for (const bool s2s : {false, true}) {
    LocalizerParams lp;
    lp.scan_to_scan = s2s;
    Rig rig(kRoom, lp);
    Pose2 truth{2.0, 3.0, 0.0};
    Pose2 odo{};
    rig.loc.reset(truth);
    rig.step(truth, odo);
    std::mt19937 rng(11);
    std::uniform_real_distribution<double> jitter(-0.1, 0.1);
    double max_rot = 0.0, sum_rot = 0.0;
    int n = 0;
    for (int k = 0; k < 60; ++k) {
      const Pose2 motion{0.04, 0.0, k < 30 ? 0.08 : -0.08};
      truth = truth * motion;
      odo = odo * Pose2{motion.x_m, 0.0, motion.th_rad + jitter(rng)};
      const auto r = rig.step(truth, odo);
      REQUIRE(r.status == LocStatus::kLocalized);
      max_rot = std::max(max_rot, rot_err(r.T_map_base, truth));
      sum_rot += rot_err(r.T_map_base, truth);
      ++n;
    }
    INFO("scan_to_scan " << s2s << ": max heading error " << max_rot << " rad, mean " << sum_rot / n);
    CHECK(max_rot < 0.01);
    if (s2s) CHECK(rig.loc.map().size() > 3);
  }
}

TEST_CASE("driving round inside a round room with exact odometry keeps the map on the wall and the pose put", "[core][localization]") {
  // A round room (radius 2.5 m, an opening to the east) seen all round: its curve grows past the
  // vertex budget and bends back toward its own start. Extension used to fold the overlap back
  // onto the curve and thin it into chords; the localizer then followed the broken curve.
  const splam::hil::World world = splam::test::load_world(kRoundRoom);
  Localizer loc(FeatureParams{}, LocalizerParams{}, MapParams{});
  ScanSpec spec;
  spec.noise_m = 0.01;
  std::mt19937 rng(5);
  const double radius = 1.2, step_rad = 0.04;  // 5 cm per scan
  Pose2 truth{radius, 0.0, 1.5708};
  loc.reset(truth);
  double max_err = 0.0, max_rot = 0.0;
  for (int k = 0; k <= 2 * 157; ++k) {  // two laps
    const double a = k * step_rad;
    truth = {radius * std::cos(a), radius * std::sin(a), wrap_angle(a + 1.5708)};
    const LaserScan scan = ray_scan(world, truth, spec, &rng);
    const auto r = loc.process(scan, truth);  // exact odometry
    max_err = std::max(max_err, pos_err(r.T_map_base, truth));
    max_rot = std::max(max_rot, rot_err(r.T_map_base, truth));
  }
  double worst_vertex = 0.0;
  for (int s = 0; s < loc.map().slot_count(); ++s) {
    const MapFeature& f = loc.map().feature(s);
    if (!f.alive || f.kind != MapFeatureKind::kCurve) continue;
    const auto poly = loc.map().polyline(s);
    for (std::size_t i = 0; i < poly.size(); ++i) {
      worst_vertex = std::max(worst_vertex, world.clearance_m(poly[i]));
      if (i > 0) worst_vertex = std::max(worst_vertex, world.clearance_m(0.5 * (poly[i] + poly[i - 1])));
    }
  }
  WARN("round room: max position error " << max_err << " m, heading " << max_rot * 57.2958
                                         << " deg, worst curve vertex/chord " << worst_vertex << " m");
  CHECK(worst_vertex < 0.05);
  CHECK(max_err < 0.03);
  CHECK(max_rot < 1.5 / 57.2958);  // the issue's limit (0.8 deg now: the opening is all that fixes the rotation)
}

namespace {
// Slots of the live map features of a kind whose polyline passes within tol of the circle.
int features_on_circle(const FeatureMap& map, MapFeatureKind kind, const Vec2& c, double r, double tol) {
  int n = 0;
  for (int s = 0; s < map.slot_count(); ++s) {
    const MapFeature& f = map.feature(s);
    if (!f.alive || f.kind != kind) continue;
    bool on = false;
    for (const Vec2& p : map.polyline(s)) on |= std::abs((p - c).norm() - r) < tol;
    n += on;
  }
  return n;
}
}  // namespace

TEST_CASE("a column first mapped as a line takes the curve's shape when seen close", "[core][localization]") {
  // From afar a column is a few noisy beams: a line. Seen close it is a curve the line does not
  // fit; the map line is replaced by the curve, so the pose is no longer pulled onto the chord.
  const char* kColumn = R"({"format": "splam-world/1", "name": "column", "start": {"x": 1, "y": 3, "theta": 0},
    "walls": [{"type": "polyline", "points": [[0, 0], [8, 0], [8, 6], [0, 6]], "closed": true},
              {"type": "circle", "center": [3.5, 3.0], "radius": 0.3}]})";
  const splam::hil::World world = splam::test::load_world(kColumn);
  Localizer loc(FeatureParams{}, LocalizerParams{}, MapParams{});
  ScanSpec spec;
  spec.noise_m = 0.005;
  std::mt19937 rng(3);
  const Vec2 c(3.5, 3.0);
  Pose2 truth{1.0, 3.0, 0.0};
  loc.reset(truth);
  loc.process(ray_scan(world, truth, spec, &rng), truth);
  // The far view: the column's curve replaced by its chord.
  FeatureMap& map = loc.mutable_map();
  for (int s = 0; s < map.slot_count(); ++s)
    if (map.feature(s).alive && map.feature(s).kind == MapFeatureKind::kCurve) map.remove(s);
  const std::array<Vec2, 5> chord{Vec2(3.2, 2.75), Vec2(3.2, 2.87), Vec2(3.2, 3.0), Vec2(3.2, 3.13), Vec2(3.2, 3.25)};
  REQUIRE(map.add_line(chord, loc.scans()) >= 0);
  REQUIRE(features_on_circle(map, MapFeatureKind::kLine, c, 0.3, 0.1) == 1);
  int reshaped = 0;
  double max_err = 0.0;
  for (int k = 1; k <= 20; ++k) {
    truth = {1.0 + 0.05 * k, 3.0, 0.0};
    const auto r = loc.process(ray_scan(world, truth, spec, &rng), truth);
    reshaped += r.reshaped;
    max_err = std::max(max_err, pos_err(r.T_map_base, truth));
  }
  CHECK(reshaped == 1);
  CHECK(features_on_circle(loc.map(), MapFeatureKind::kLine, c, 0.3, 0.1) == 0);
  CHECK(features_on_circle(loc.map(), MapFeatureKind::kCurve, c, 0.3, 0.02) >= 1);
  CHECK(max_err < 0.02);
  // The room's walls, seen as lines, stay lines: nothing else was reshaped.
  CHECK(features_on_circle(loc.map(), MapFeatureKind::kLine, Vec2(4.0, 3.0), 3.0, 3.0) >= 3);
}

TEST_CASE("a column's closed curve is associated on every side, across its seam", "[core][localization]") {
  // Driving round a column, its map curve grows all the way round and closes. The observations
  // that straddle the curve's seam (its first and last vertex) must still be associated.
  const char* kHall = R"({"format": "splam-world/1", "name": "hall", "start": {"x": 2, "y": 0, "theta": 1.5708},
    "walls": [{"type": "polyline", "points": [[-4.5, -4.5], [4.5, -4.5], [4.5, 4.5], [-4.5, 4.5]], "closed": true},
              {"type": "circle", "center": [0, 0], "radius": 0.8}]})";
  const splam::hil::World world = splam::test::load_world(kHall);
  Localizer loc(FeatureParams{}, LocalizerParams{}, MapParams{});
  ScanSpec spec;
  spec.noise_m = 0.005;
  std::mt19937 rng(11);
  const double radius = 2.0, step_rad = 0.025;  // 5 cm per scan
  Pose2 truth{radius, 0.0, 1.5708};
  loc.reset(truth);
  int column_views = 0, column_unassociated = 0;
  bool closed = false;
  for (int k = 0; k <= 3 * 251; ++k) {  // three laps
    const double a = k * step_rad;
    truth = {radius * std::cos(a), radius * std::sin(a), wrap_angle(a + 1.5708)};
    const LaserScan scan = ray_scan(world, truth, spec, &rng);
    loc.process(scan, truth);  // exact odometry
    if (k < 2 * 251) continue;  // the third lap: the curve has closed
    for (int s = 0; s < loc.map().slot_count(); ++s) {
      const MapFeature& f = loc.map().feature(s);
      if (f.alive && f.kind == MapFeatureKind::kCurve && f.length_m > 4.0 && f.bb_max.x() < 1.0)
        closed |= (loc.map().polyline(s).front() - loc.map().polyline(s).back()).norm() < 0.25;
    }
    const FeatureSet& fs = loc.last_features();
    for (int i = 0; i < fs.count; ++i) {
      const Feature& f = fs.items[static_cast<std::size_t>(i)];
      const Vec2 mid = (truth).transform(fs.points[static_cast<std::size_t>((f.first_point + f.last_point) / 2)]);
      if (std::abs(mid.norm() - 0.8) > 0.05 || f.length_m < 0.5) continue;
      ++column_views;
      column_unassociated += loc.associated_slot(i) < 0;
    }
  }
  REQUIRE(closed);
  CHECK(column_views > 200);
  CHECK(column_unassociated == 0);
}

TEST_CASE("a round room seen all round from inside is associated with the pieces it is mapped in", "[core][localization]") {
  // One observed curve runs nearly all round the room (its two ends at the door); the map holds
  // it in pieces of at most curve_vertices. Each piece lies wholly inside the observation, so
  // the observation's two ends project onto the same end of a piece: the overlap must come from
  // the piece's own ends (Fig. 5, the case where b or e is an end of the map curve).
  const splam::hil::World world = splam::test::load_world(kRoundRoom);
  Localizer loc(FeatureParams{}, LocalizerParams{}, MapParams{});
  ScanSpec spec;
  spec.noise_m = 0.005;
  spec.angle_min_rad = -3.1;  // nearly all round (a 360-degree view; the URG sees 240)
  spec.beams = static_cast<int>(6.2 / spec.angle_step_rad);
  std::mt19937 rng(7);
  const Pose2 truth{0.3, 0.1, 3.1416};  // facing away from the door
  loc.reset(truth);
  loc.process(ray_scan(world, truth, spec, &rng), truth);
  // The map: the room's wall in two pieces (as extension past the vertex budget leaves it).
  FeatureMap& map = loc.mutable_map();
  map.clear();
  for (const auto& [from_deg, to_deg] : {std::pair{30.0, 160.0}, std::pair{170.0, 330.0}}) {
    std::vector<Vec2> arc;
    for (double a = from_deg; a <= to_deg + 1e-9; a += 2.0)
      arc.emplace_back(2.5 * std::cos(a * 3.14159265 / 180.0), 2.5 * std::sin(a * 3.14159265 / 180.0));
    REQUIRE(map.add_curve(arc, loc.scans()) >= 0);
  }
  const int pieces = map.size();
  REQUIRE(pieces >= 2);  // the room's wall is longer than one map curve
  const Pose2 odom{0.33, 0.12, 3.16};  // a small odometry error to correct
  int localized = 0;
  double max_err = 0.0;
  for (int k = 0; k < 5; ++k) {
    const auto r = loc.process(ray_scan(world, truth, spec, &rng), k == 0 ? odom : truth);
    const FeatureSet& fs = loc.last_features();
    int longest = 0;
    for (int i = 1; i < fs.count; ++i)
      if (fs.items[static_cast<std::size_t>(i)].length_m > fs.items[static_cast<std::size_t>(longest)].length_m) longest = i;
    REQUIRE(fs.count >= 1);
    CHECK(fs.items[static_cast<std::size_t>(longest)].length_m > 12.0);
    CHECK(loc.associated_slot(longest) >= 0);
    localized += r.status == LocStatus::kLocalized;
    max_err = std::max(max_err, pos_err(r.T_map_base, truth));
  }
  CHECK(localized == 5);
  CHECK(max_err < 0.02);
}

namespace {

// A straight corridor 2 m wide with staggered 0.9 m doorways into rooms (back walls 1.5 m behind):
// along it only the doorways' jambs say where the robot is.
const char* kDoorCorridor = R"({"format": "splam-world/1", "name": "door-corridor", "start": {"x": 0, "y": 1, "theta": 0},
  "walls": [
    {"type": "segment", "from": [-10, 0], "to": [2, 0]},
    {"type": "segment", "from": [2.9, 0], "to": [6, 0]},
    {"type": "segment", "from": [6.9, 0], "to": [10, 0]},
    {"type": "segment", "from": [10.9, 0], "to": [14, 0]},
    {"type": "segment", "from": [14.9, 0], "to": [30, 0]},
    {"type": "segment", "from": [-10, 2], "to": [4, 2]},
    {"type": "segment", "from": [4.9, 2], "to": [8, 2]},
    {"type": "segment", "from": [8.9, 2], "to": [12, 2]},
    {"type": "segment", "from": [12.9, 2], "to": [16, 2]},
    {"type": "segment", "from": [16.9, 2], "to": [30, 2]},
    {"type": "polyline", "points": [[-10, -1.5], [30, -1.5], [30, 3.5], [-10, 3.5]], "closed": true}
  ]})";

// Drives 15 m down the door corridor with odometry 5 % long and sim.toml's random motion noise;
// returns the along-track error at the end.
double door_corridor_along_error(unsigned seed, double end_weight) {
  LocalizerParams lp;
  lp.end_weight = end_weight;
  const splam::hil::World world = splam::test::load_world(kDoorCorridor);
  Localizer loc(FeatureParams{}, lp, MapParams{});
  ScanSpec spec;
  spec.noise_m = 0.005;
  std::mt19937 rng(seed);
  std::normal_distribution<double> n01(0.0, 1.0);
  Pose2 truth{0.0, 1.0, 0.0};
  Pose2 odo{};
  loc.reset(truth);
  loc.process(ray_scan(world, truth, spec, &rng), odo);
  const double ds = 0.05;
  for (int k = 0; k < 300; ++k) {
    // A gentle weave (+-3 deg, a few cm across) so the heading is not constant.
    const double dth = 0.05 * (std::sin(2.0 * std::numbers::pi * (k + 1) / 100.0) - std::sin(2.0 * std::numbers::pi * k / 100.0));
    truth = truth * Pose2{ds, 0.0, dth};
    // sim.toml: trans_noise 0.01 m/sqrt(m), rot_noise 0.0087 rad/sqrt(m) and 0.01 rad/sqrt(rad).
    const double odo_ds = ds * 1.05 + 0.01 * std::sqrt(ds) * n01(rng);
    const double odo_dth = dth + std::sqrt(0.0087 * 0.0087 * ds + 0.01 * 0.01 * std::abs(dth)) * n01(rng);
    odo = odo * Pose2{odo_ds, 0.0, odo_dth};
    loc.process(ray_scan(world, truth, spec, &rng), odo);
  }
  const Pose2 est = loc.pose();
  // Along the corridor (x): the direction the walls leave to the odometry and the ends.
  return std::abs(est.x_m - truth.x_m);
}

}  // namespace

TEST_CASE("along a corridor with doorways the located wall ends hold the along-track error", "[core][localization][ends]") {
  double worst_on = 0.0, best_off = 1e9;
  for (unsigned seed : {1u, 2u, 3u}) {
    const double on = door_corridor_along_error(seed, 0.3);
    const double off = door_corridor_along_error(seed, 0.0);
    INFO("seed " << seed << " along error with ends " << on << " without " << off);
    CHECK(on < 0.05);
    worst_on = std::max(worst_on, on);
    best_off = std::min(best_off, off);
  }
  // Measured over seeds 1-8: with ends 2.7-3.5 cm, without 0.71-0.78 m (the 5 % scale error).
  INFO("worst with ends " << worst_on << ", best without " << best_off);
  CHECK(worst_on < 0.05);
  CHECK(best_off > 0.4);
  CHECK(best_off > 8.0 * worst_on);
}

namespace {

// A feature over the sensor-frame points of a polyline path (5 cm apart), in beam order: a line
// (two control points) or a cubic B-spline through the path.
void push_path_feature(FeatureSet& fs, std::span<const Vec2> path, FeatureKind kind, double rms_m) {
  Feature& f = fs.items[static_cast<std::size_t>(fs.count++)];
  f.kind = kind;
  f.first_point = fs.point_count;
  for (std::size_t i = 0; i + 1 < path.size(); ++i) {
    const double len = (path[i + 1] - path[i]).norm();
    const int n = static_cast<int>(std::round(len / 0.05));
    for (int k = (i == 0 ? 0 : 1); k <= n; ++k) {
      const Vec2 p = path[i] + (path[i + 1] - path[i]) * (static_cast<double>(k) / n);
      const int j = fs.point_count++;
      fs.points[static_cast<std::size_t>(j)] = p;
      fs.point_beam[static_cast<std::size_t>(j)] = static_cast<std::int16_t>(j);
      fs.point_range_m[static_cast<std::size_t>(j)] = static_cast<float>(p.norm());
    }
  }
  f.last_point = fs.point_count - 1;
  f.first_beam = f.first_point;
  f.last_beam = f.last_point;
  f.point_count = f.last_point - f.first_point + 1;
  if (kind == FeatureKind::kLine) {
    f.curve = BSpline2::line(path.front(), path.back());
  } else {
    std::vector<Vec2> cps;
    for (int k = f.first_point; k <= f.last_point; k += 10) cps.push_back(fs.points[static_cast<std::size_t>(k)]);
    cps.push_back(fs.points[static_cast<std::size_t>(f.last_point)]);
    REQUIRE(f.curve.assign_uniform(3, cps));
  }
  f.residual_rms_m = rms_m;
  f.length_m = f.curve.length();
}

// Map a room corner from one scan (two lines), then see it again as ONE curve over the long wall
// and a piece of the cross wall (a bad segmentation); returns how many map lines were reshaped.
int reshaped_by_corner_curve(double reshape_max_length_m, double& wall_line_length_m) {
  LocalizerParams lp;
  lp.reshape_max_length_m = reshape_max_length_m;
  Localizer loc(FeatureParams{}, lp, MapParams{});
  const Pose2 pose{4.0, 2.0, 0.0};  // the wall y = 0 runs x 0..8, the cross wall x = 8
  loc.reset(pose);
  auto fs = std::make_unique<FeatureSet>();
  const std::array<Vec2, 2> wall{Vec2(-4.0, -2.0), Vec2(4.0, -2.0)};
  const std::array<Vec2, 2> cross{Vec2(4.0, -2.0), Vec2(4.0, 0.5)};
  push_path_feature(*fs, wall, FeatureKind::kLine, 0.003);
  push_path_feature(*fs, cross, FeatureKind::kLine, 0.003);
  loc.process_features(*fs, pose);
  *fs = FeatureSet{};
  const std::array<Vec2, 3> bent{Vec2(-3.5, -2.0), Vec2(4.0, -2.0), Vec2(4.0, -1.6)};
  push_path_feature(*fs, bent, FeatureKind::kCurve, 0.013);
  const LocalizationResult r = loc.process_features(*fs, pose);
  wall_line_length_m = 0.0;
  for (int s = 0; s < loc.map().slot_count(); ++s) {
    const MapFeature& f = loc.map().feature(s);
    if (f.alive && f.kind == MapFeatureKind::kLine && std::abs(f.ends[0].y()) < 0.05 && std::abs(f.ends[1].y()) < 0.05)
      wall_line_length_m = std::max(wall_line_length_m, f.length_m);
  }
  return r.reshaped;
}

}  // namespace

TEST_CASE("a long map wall is not reshaped by one curve over it and a corner", "[core][localization]") {
  // The corridors tour: a wall and the corner at its end came out as one curve, and the 8 m map
  // line of the wall was replaced by it. Lines longer than reshape_max_length_m (4 m) stay lines.
  double wall_m = 0.0;
  CHECK(reshaped_by_corner_curve(4.0, wall_m) == 0);
  CHECK(wall_m > 7.9);
  // Without the limit the same observation does reshape it (the case the limit is for).
  CHECK(reshaped_by_corner_curve(100.0, wall_m) == 1);
  CHECK(wall_m == 0.0);
}

TEST_CASE("a scan matched against one submap alone finds the pose from that submap's features only", "[core][localization]") {
  Rig rig(kRoom);
  const Pose2 truth{2.0, 3.0, 0.0};
  rig.loc.reset(truth);
  rig.step(truth, Pose2{});  // scan 1 maps the room
  const auto r = rig.step(truth, Pose2{});
  REQUIRE(r.status == LocStatus::kLocalized);
  // From a seed 5 cm and 1 deg off, the features first seen in scan 1 bring the pose back, with
  // information in every direction (the room constrains all three).
  const Pose2 seed{2.05, 2.97, 0.0175};
  Pose2 T;
  Eigen::Matrix3d info;
  int degenerate = 3;
  const int matched = rig.loc.match_submap(1, 1, seed, T, info, degenerate);
  CHECK(matched >= LocalizerParams{}.min_matches);
  CHECK(degenerate == 0);
  CHECK(pos_err(T, truth) < 0.01);
  CHECK(rot_err(T, truth) < 0.003);
  CHECK(info.determinant() > 0.0);
  // No feature was first seen after scan 1: nothing to match, the seed is returned.
  CHECK(rig.loc.match_submap(2, 1000, seed, T, info, degenerate) == 0);
  CHECK(pos_err(T, seed) == 0.0);
  CHECK(info.isZero());
  // The main solve's state is untouched: the next scan localizes as before.
  const auto r3 = rig.step(truth, Pose2{});
  CHECK(r3.status == LocStatus::kLocalized);
  CHECK(pos_err(r3.T_map_base, truth) < 0.01);
}
