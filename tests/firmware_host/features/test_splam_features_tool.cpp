// The splam-features executable: the features of one scan as map.json features and an SVG, with
// the config of the laser the file comes from (splamd.toml for SCIP, carmen.toml for CARMEN) or
// the one --config names.
#include <catch2/catch.hpp>

#include <unistd.h>

#include <cstdlib>
#include <filesystem>
#include <memory>
#include <nlohmann/json.hpp>
#include <string>

#include "core/features/feature_extractor.hpp"
#include "firmware_host/common/exit_codes.hpp"
#include "firmware_host/config/config.hpp"
#include "firmware_host/features/scan_source.hpp"
#include "scan_files.hpp"
#include "tests/support/shared_data.hpp"

namespace fs = std::filesystem;
using namespace splam::core;

namespace {

fs::path tool_or_skip() {
  const auto tool = splam::test::binary_dir() / "bin" / "splam-features";
  if (!fs::exists(tool)) splam::test::skip_test("splam-features is not built");
  return tool;
}

fs::path temp_dir(const char* what) {
  const auto dir = fs::temp_directory_path() / (std::string("splam_") + what + "_" + std::to_string(::getpid()));
  fs::create_directories(dir);
  return dir;
}

// Runs the tool; its exit status (-1 if it did not exit normally).
int run(const std::string& args, const fs::path& dir) {
  const std::string cmd = tool_or_skip().string() + " " + args + " > " + (dir / "out.txt").string() + " 2> " +
                          (dir / "err.txt").string();
  const int st = std::system(cmd.c_str());
  return WIFEXITED(st) ? WEXITSTATUS(st) : -1;
}

nlohmann::json read_json(const fs::path& p) { return nlohmann::json::parse(splam::test::read_bytes(p)); }

// The map.json feature format of ../shared/specs/run-outputs.md: id, kind, degree, knots,
// control_points, length_m, observations; a line is a degree-1 spline with two control points.
void check_map_json_features(const nlohmann::json& doc) {
  CHECK(doc.at("format") == "splam-map/1");
  CHECK(doc.at("frame") == "sensor");
  int id = 0;
  for (const auto& f : doc.at("features")) {
    CHECK(f.at("id") == id++);
    const std::string kind = f.at("kind");
    const int degree = f.at("degree");
    const auto n = f.at("control_points").size();
    CHECK((kind == "line" || kind == "curve"));
    if (kind == "line") CHECK((degree == 1 && n == 2));
    else CHECK(degree == 3);
    const auto& knots = f.at("knots");
    REQUIRE(knots.size() == n + degree + 1);
    for (std::size_t k = 1; k < knots.size(); ++k) CHECK(knots[k].get<double>() >= knots[k - 1].get<double>());
    for (const auto& p : f.at("control_points")) CHECK(p.size() == 2u);
    CHECK(f.at("length_m").get<double>() > 0.0);
    CHECK(f.at("observations") == 1);
  }
}

// The tool's JSON features against the extractor run here with the config's [features].
void check_same_as_extractor(const nlohmann::json& doc, const fs::path& scan_file, int index,
                             const splam::host::SplamConfig& cfg) {
  auto scan = std::make_unique<LaserScan>();
  splam::host::features::ScanFileInfo info;
  std::string error;
  REQUIRE(splam::host::features::load_scan_file(scan_file, index, *scan, info, error, cfg.carmen));
  FeatureExtractor fx(cfg.features);
  auto set = std::make_unique<FeatureSet>();
  REQUIRE(fx.extract(*scan, *set) == ExtractStatus::kOk);
  const auto& features = doc.at("features");
  REQUIRE(features.size() == static_cast<std::size_t>(set->count));
  for (int i = 0; i < set->count; ++i) {
    const auto cps = set->items[i].curve.control_points();
    REQUIRE(features[i].at("control_points").size() == cps.size());
    for (std::size_t k = 0; k < cps.size(); ++k) {
      CHECK(features[i]["control_points"][k][0].get<double>() == Approx(cps[k].x()).margin(1e-9));
      CHECK(features[i]["control_points"][k][1].get<double>() == Approx(cps[k].y()).margin(1e-9));
    }
  }
}

}  // namespace

TEST_CASE("splam-features on a CARMEN log, gzip or not, uses carmen.toml and writes map.json features",
          "[features][tool]") {
  tool_or_skip();
  const auto dir = temp_dir("features_tool_carmen");
  const std::string log = splam::test::box_room_log();
  splam::test::write_file(dir / "box.clf", log);
  splam::test::write_gzip(dir / "box.clf.gz", log);
  const auto carmen = splam::host::load_config(splam::test::source_dir() / "config" / "carmen.toml");
  for (const char* file : {"box.clf", "box.clf.gz"}) {
    for (int index : {0, 1}) {
      INFO(file << " index " << index);
      REQUIRE(run("--scan " + (dir / file).string() + " --index " + std::to_string(index) + " --json " +
                      (dir / "f.json").string() + " --svg " + (dir / "f.svg").string(),
                  dir) == 0);
      const auto doc = read_json(dir / "f.json");
      check_map_json_features(doc);
      CHECK(fs::path(doc.at("config").get<std::string>()).filename() == "carmen.toml");
      // The box: the front wall and the two side walls, as lines.
      CHECK(doc.at("features").size() >= 3u);
      check_same_as_extractor(doc, dir / file, index, carmen);
      const std::string svg = splam::test::read_bytes(dir / "f.svg");
      CHECK(svg.find("<svg") != std::string::npos);
      CHECK(svg.find("features") != std::string::npos);
    }
  }
  // --config FILE overrides: min_points 100 leaves no feature of the 1 deg box's walls.
  splam::test::write_file(dir / "strict.toml", "[features]\nmin_points = 100\n");
  REQUIRE(run("--scan " + (dir / "box.clf").string() + " --config " + (dir / "strict.toml").string() + " --json " +
                  (dir / "f.json").string(),
              dir) == 0);
  const auto strict = read_json(dir / "f.json");
  CHECK(strict.at("config") == (dir / "strict.toml").string());
  CHECK(strict.at("features").empty());
  // A bad config, a missing file, an index past the end: refused, naming what is wrong, with the
  // exit codes of firmware_host/common/exit_codes.hpp.
  splam::test::write_file(dir / "bad.toml", "[features]\nmin_points = 1\n");
  CHECK(run("--scan " + (dir / "box.clf").string() + " --config " + (dir / "bad.toml").string(), dir) ==
        splam::host::kExitConfig);
  CHECK(splam::test::read_bytes(dir / "err.txt").find("min_points") != std::string::npos);
  CHECK(run("--scan " + (dir / "box.clf").string() + " --config " + (dir / "absent.toml").string(), dir) ==
        splam::host::kExitConfig);
  CHECK(run("--scan " + (dir / "missing.clf").string(), dir) == splam::host::kExitData);
  CHECK(splam::test::read_bytes(dir / "err.txt").find("missing.clf") != std::string::npos);
  CHECK(run("--scan " + (dir / "box.clf").string() + " --index 2", dir) == splam::host::kExitData);
  CHECK(splam::test::read_bytes(dir / "err.txt").find("no index 2") != std::string::npos);
  splam::test::write_file(dir / "malformed.clf", "FLASER 181 1.0 2.0\nFLASER x\n");
  CHECK(run("--scan " + (dir / "malformed.clf").string(), dir) == splam::host::kExitData);
  CHECK(run("--index 0", dir) == splam::host::kExitUsage);
  CHECK(run("--scan " + (dir / "box.clf").string() + " --bogus", dir) == splam::host::kExitUsage);
  CHECK(run("--scan " + (dir / "box.clf").string() + " --index", dir) == splam::host::kExitUsage);
  CHECK(run("--scan " + (dir / "box.clf").string() + " --json " + (dir / "no-dir" / "f.json").string(), dir) ==
        splam::host::kExitConfig);
  fs::remove_all(dir);
}

TEST_CASE("splam-features on the real URG-04LX capture, gzip or not, uses splamd.toml", "[features][tool][shared]") {
  const auto capture = splam::test::shared_file_or_skip("scip/urg04lx-ug01-gd-0044-0725-01.bin");
  tool_or_skip();
  const auto dir = temp_dir("features_tool_scip");
  splam::test::write_gzip(dir / "capture.bin.gz", splam::test::read_bytes(capture));
  const auto robot = splam::host::load_config(splam::test::source_dir() / "config" / "splamd.toml");
  for (const fs::path& file : {capture, dir / "capture.bin.gz"}) {
    INFO(file);
    REQUIRE(run("--scan " + file.string() + " --svg " + (dir / "f.svg").string() + " --json " +
                    (dir / "f.json").string(),
                dir) == 0);
    const auto doc = read_json(dir / "f.json");
    check_map_json_features(doc);
    CHECK(fs::path(doc.at("config").get<std::string>()).filename() == "splamd.toml");
    REQUIRE(doc.at("features").size() >= 3u);
    check_same_as_extractor(doc, file, 0, robot);
    CHECK(splam::test::read_bytes(dir / "out.txt").find("URG-04LX defaults") != std::string::npos);
    CHECK(splam::test::read_bytes(dir / "f.svg").find("<svg") != std::string::npos);
  }
  fs::remove_all(dir);
}
