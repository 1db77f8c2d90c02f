#include <zlib.h>

#include <catch2/catch.hpp>
#include <cmath>
#include <filesystem>
#include <fstream>
#include <nlohmann/json.hpp>
#include <numbers>
#include <sstream>
#include <string>

#include "firmware_host/io/carmen_log.hpp"
#include "firmware_host/io/run_outputs.hpp"

namespace fs = std::filesystem;
using namespace splam::host::io;
using splam::core::Pose2;
using splam::core::Vec2;

namespace {

fs::path temp_dir(const std::string& name) {
  const fs::path dir = fs::temp_directory_path() / ("splam_test_outputs_" + std::to_string(::getpid())) / name;
  fs::create_directories(dir);
  return dir;
}

std::string slurp(const fs::path& p) {
  std::ifstream f(p, std::ios::binary);
  std::stringstream ss;
  ss << f.rdbuf();
  return ss.str();
}

std::vector<std::string> lines_of(const std::string& s) {
  std::vector<std::string> out;
  std::stringstream ss(s);
  std::string l;
  while (std::getline(ss, l)) out.push_back(l);
  return out;
}

MapSpline line_spline(std::uint32_t id, Vec2 a, Vec2 b) {
  MapSpline s;
  s.id = id;
  s.is_line = true;
  s.degree = 1;
  s.knots = {0, 0, 1, 1};
  s.control_points = {a, b};
  s.length_m = (b - a).norm();
  s.observations = 5;
  return s;
}

MapSpline cubic_spline(std::uint32_t id) {
  MapSpline s;
  s.id = id;
  s.degree = 3;
  s.knots = {0, 0, 0, 0, 0.5, 1, 1, 1, 1};
  s.control_points = {{0, 0}, {1, 1}, {2, 1}, {3, 0}, {4, -1}};
  s.length_m = 4.8;
  s.observations = 12;
  return s;
}

}  // namespace

TEST_CASE("sample_spline follows the spline from end to end", "[host][io]") {
  const MapSpline s = cubic_spline(1);
  const auto pts = sample_spline(s, 0.05);
  REQUIRE(pts.size() > 50);
  CHECK((pts.front() - Vec2(0, 0)).norm() < 1e-12);  // clamped: starts and ends on the end controls
  CHECK((pts.back() - Vec2(4, -1)).norm() < 1e-12);
  // A cubic with collinear control points is the straight line through them.
  MapSpline straight = s;
  straight.control_points = {{0, 0}, {1, 2}, {2, 4}, {3, 6}, {4, 8}};
  for (const Vec2& p : sample_spline(straight, 0.1)) CHECK(std::abs(p.y() - 2.0 * p.x()) < 1e-9);
  const auto ends = sample_spline(line_spline(2, {1, 1}, {3, 1}));
  REQUIRE(ends.size() == 2);
}

TEST_CASE("trajectory.csv has the contract's columns and keeps CARMEN stamps", "[host][io]") {
  const fs::path dir = temp_dir("traj");
  std::vector<TrajectoryRow> rows(2);
  rows[0].set_time_text("1232658478.161285");
  rows[0].est = {1.0, 2.0, 4.0};  // heading written wrapped to (-pi, pi]
  rows[0].odo = {1.1, 2.1, 0.1};
  rows[0].matched = 7;
  rows[0].quality = 0.9;
  rows[1].t_s = 2.5;
  rows[1].has_truth = true;
  rows[1].truth = {5.0, 6.0, -0.5};
  std::string error;
  REQUIRE(write_trajectory_csv(dir / "trajectory.csv", rows, error));
  const auto lines = lines_of(slurp(dir / "trajectory.csv"));
  REQUIRE(lines.size() == 3);
  CHECK(lines[0] == "t,est_x,est_y,est_th,odo_x,odo_y,odo_th,true_x,true_y,true_th,matched,quality");
  CHECK(lines[1].rfind("1232658478.161285,1.000000,2.000000,-2.283185,", 0) == 0);
  CHECK(lines[1].find(",,,7,0.9000") != std::string::npos);
  CHECK(lines[2].rfind("2.500000,", 0) == 0);
  CHECK(lines[2].find("5.000000,6.000000,-0.500000,0,") != std::string::npos);
  for (const auto& l : lines) CHECK(std::count(l.begin(), l.end(), ',') == 11);
  CHECK_FALSE(write_trajectory_csv("/nonexistent/dir/trajectory.csv", rows, error));
  CHECK(error.find("/nonexistent/dir/trajectory.csv") != std::string::npos);
}

TEST_CASE("map.json is splam-map/1 with every feature key", "[host][io]") {
  const fs::path dir = temp_dir("mapjson");
  std::string error;
  REQUIRE(write_map_json(dir / "map.json", {line_spline(3, {0, 0}, {2, 0}), cubic_spline(9)}, error));
  const auto j = nlohmann::json::parse(slurp(dir / "map.json"));
  CHECK(j["format"] == "splam-map/1");
  CHECK(j["frame"] == "map");
  REQUIRE(j["features"].size() == 2);
  const auto& l = j["features"][0];
  CHECK(l["id"] == 3);
  CHECK(l["kind"] == "line");
  CHECK(l["degree"] == 1);
  CHECK(l["control_points"].size() == 2);
  CHECK(l["control_points"][1][0] == 2.0);
  CHECK(l["length_m"] == 2.0);
  const auto& c = j["features"][1];
  CHECK(c["kind"] == "curve");
  CHECK(c["degree"] == 3);
  CHECK(c["knots"].size() == 9);
  CHECK(c["observations"] == 12);
}

TEST_CASE("map.svg draws splines and paths with a legend and a scale bar", "[host][io]") {
  const fs::path dir = temp_dir("svg");
  SvgLayers layers;
  layers.estimated_path = {{0, 0}, {1, 0.1}, {2, 0.2}};
  layers.odometry_path = {{0, 0}, {1, 0.3}, {2, 0.6}};
  layers.title = "test run";
  std::string error;
  REQUIRE(write_map_svg(dir / "map.svg", {line_spline(0, {-1, 1}, {3, 1}), cubic_spline(1)}, layers, error));
  const std::string svg = slurp(dir / "map.svg");
  CHECK(svg.find("<svg xmlns=\"http://www.w3.org/2000/svg\"") != std::string::npos);
  CHECK(svg.find("map splines") != std::string::npos);
  CHECK(svg.find("estimated path") != std::string::npos);
  CHECK(svg.find("odometry path") != std::string::npos);
  CHECK(svg.find("true path") == std::string::npos);  // unknown here: not in the legend
  CHECK(svg.find("id=\"scale-bar\"") != std::string::npos);
  CHECK(svg.find(" m</text>") != std::string::npos);   // scale bar label
  CHECK(svg.find("test run") != std::string::npos);    // title
  CHECK(svg.rfind("</svg>") != std::string::npos);
  // Two splines + two paths.
  std::size_t n = 0;
  for (std::size_t at = svg.find("<polyline"); at != std::string::npos; at = svg.find("<polyline", at + 1)) ++n;
  CHECK(n == 4);
}

TEST_CASE("map.pgm and map.yaml follow map_server conventions", "[host][io]") {
  const fs::path dir = temp_dir("pgm");
  // A wall along y = 2 from x = -2 to 2; the robot sits at the origin.
  OccupancyParams params;
  params.resolution_m = 0.1;
  params.margin_m = 0.5;
  std::string error;
  REQUIRE(write_occupancy_map(dir / "map", {line_spline(0, {-2, 2}, {2, 2})}, {{0, 0, 0}}, params, error));
  const std::string yaml = slurp(dir / "map.yaml");
  CHECK(yaml.find("image: map.pgm") != std::string::npos);
  CHECK(yaml.find("resolution: 0.100000") != std::string::npos);
  CHECK(yaml.find("origin: [-2.500000, -0.500000, 0.0]") != std::string::npos);
  CHECK(yaml.find("negate: 0") != std::string::npos);
  CHECK(yaml.find("occupied_thresh: 0.65") != std::string::npos);
  CHECK(yaml.find("free_thresh: 0.196") != std::string::npos);

  std::ifstream f(dir / "map.pgm", std::ios::binary);
  std::string magic, comment;
  f >> magic;
  REQUIRE(magic == "P5");
  f.get();
  std::getline(f, comment);
  int w = 0, h = 0, maxv = 0;
  f >> w >> h >> maxv;
  f.get();
  CHECK(w == 50);   // 5 m / 0.1
  CHECK(h == 30);   // 3 m / 0.1
  CHECK(maxv == 255);
  std::vector<unsigned char> img(static_cast<std::size_t>(w * h));
  f.read(reinterpret_cast<char*>(img.data()), static_cast<std::streamsize>(img.size()));
  REQUIRE(f);
  auto at = [&](double x, double y) {
    const int cx = static_cast<int>(std::floor((x + 2.5) / 0.1));
    const int cy = static_cast<int>(std::floor((y + 0.5) / 0.1));
    return img[static_cast<std::size_t>((h - 1 - cy) * w + cx)];
  };
  CHECK(at(0.05, 2.01) == 0);      // on the wall
  CHECK(at(0.05, 1.0) == 254);     // between robot and wall: seen free
  CHECK(at(0.05, 2.35) == 205);    // behind the wall: unknown
}

TEST_CASE("summary.json carries every required key", "[host][io]") {
  const fs::path dir = temp_dir("summary");
  RunSummary s;
  s.mode = "offline";
  s.input = "/data/aces.clf.gz";
  s.scans = 10;
  s.distance_m = 3.5;
  s.latency_us = {100, 200, 300};
  s.extra["laser_offset_x_m"] = 0.0;
  std::string error;
  REQUIRE(write_summary_json(dir / "summary.json", s, error));
  const auto j = nlohmann::json::parse(slurp(dir / "summary.json"));
  for (const char* k : {"mode", "input", "scans", "distance_m", "duration_s", "wall_s", "features", "srt_nodes",
                        "latency_us", "allocations_after_init"})
    CHECK(j.contains(k));
  CHECK(j["mode"] == "offline");
  CHECK(j["latency_us"]["p99"] == 200.0);
  CHECK(j["laser_offset_x_m"] == 0.0);
}

TEST_CASE("percentiles are nearest-rank", "[host][io]") {
  std::vector<double> v;
  for (int i = 100; i >= 1; --i) v.push_back(i);
  const auto p = percentiles(v);
  CHECK(p.p50 == 50.0);
  CHECK(p.p99 == 99.0);
  CHECK(p.max == 100.0);
}

TEST_CASE("events.log writes one event a line, time first", "[host][io]") {
  const fs::path dir = temp_dir("events");
  {
    EventLog log;
    std::string error;
    REQUIRE(log.open(dir / "events.log", error));
    log.event(1.5, "started");
    log.event(12.25, "finished");
    CHECK(log.count() == 2);
  }
  const auto lines = lines_of(slurp(dir / "events.log"));
  REQUIRE(lines.size() == 2);
  CHECK(lines[0] == "1.500000 started");
  CHECK(lines[1] == "12.250000 finished");
}

TEST_CASE("corrected.clf changes only the pose fields of FLASER lines", "[host][io]") {
  const fs::path dir = temp_dir("clf");
  const std::string log =
      "# header comment\r\n"
      "ODOM 1 2 0.1 0 0 0 10.000001 host 10.000001\n"
      "FLASER 3 1.00 2.00 3.00 0.5 0.25 0.125 0.5 0.25 0.125 10.123456789 host 10.1\n"
      "NEFF 3 0 x 0\n"
      "FLASER 2 4.00 5.00 -1 -2 3.0 -1 -2 3.0 11.5 host 11.5";  // no final newline
  const fs::path in = dir / "in.clf.gz";
  gzFile g = gzopen(in.c_str(), "wb");
  gzwrite(g, log.data(), static_cast<unsigned>(log.size()));
  gzclose(g);

  CarmenReader reader;
  REQUIRE(reader.open(in));
  CarmenRecord r;
  std::vector<ClfPoseEdit> edits;
  std::vector<Pose2> estimates{{7.25, -8.5, 1.0}, {0.1, 0.2, -3.0}};
  while (reader.next(r)) {
    if (r.kind != CarmenKind::kFlaser) continue;
    edits.push_back({r.line_offset, r.pose_fields_begin, r.pose_fields_end, estimates[edits.size()]});
  }
  REQUIRE(edits.size() == 2);
  std::string error;
  REQUIRE(write_corrected_clf(in, dir / "corrected.clf", edits, error));
  const std::string out = slurp(dir / "corrected.clf");
  const std::string expected =
      "# header comment\r\n"
      "ODOM 1 2 0.1 0 0 0 10.000001 host 10.000001\n"
      "FLASER 3 1.00 2.00 3.00 7.250000 -8.500000 1.000000 7.250000 -8.500000 1.000000 10.123456789 host 10.1\n"
      "NEFF 3 0 x 0\n"
      "FLASER 2 4.00 5.00 0.100000 0.200000 -3.000000 0.100000 0.200000 -3.000000 11.5 host 11.5";
  CHECK(out == expected);

  // Reading the corrected log back gives the estimates in both slots and the same stamps.
  CarmenReader back;
  REQUIRE(back.open(dir / "corrected.clf"));
  int k = 0;
  while (back.next(r)) {
    if (r.kind != CarmenKind::kFlaser) continue;
    CHECK(r.pose.x_m == Approx(estimates[static_cast<std::size_t>(k)].x_m));
    CHECK(r.odom.th_rad == Approx(estimates[static_cast<std::size_t>(k)].th_rad));
    ++k;
  }
  CHECK(k == 2);
  CHECK(back.issue_count() == 0);

  // Edits out of order are refused.
  std::swap(edits[0], edits[1]);
  CHECK_FALSE(write_corrected_clf(in, dir / "bad.clf", edits, error));
}
