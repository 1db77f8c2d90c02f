// The extractor on real scans: the URG-04LX capture and CARMEN logs (including the curved
// buildings of gmapping-corrected/). Skipped where ../shared/data is absent.
#include <catch2/catch.hpp>

#include <unistd.h>

#include <algorithm>
#include <cmath>
#include <cstdlib>
#include <filesystem>
#include <fstream>
#include <iterator>
#include <nlohmann/json.hpp>
#include <memory>
#include <string>
#include <vector>

#include "core/features/feature_extractor.hpp"
#include "firmware_host/features/scan_source.hpp"
#include "tests/support/shared_data.hpp"

using namespace splam::core;

namespace {

struct Judged {
  int scans = 0, features = 0, bad_features = 0;
  long valid = 0, covered = 0;
  double worst_rms = 0.0;
  std::string worst;
};

// Every feature within 3 cm RMS of its own points (the point_count points between its first and
// last that lie nearest to it: the ones its fit kept), and the share of valid beams (no error, no
// no-return, <= 8 m) that belong to some feature.
void judge(const LaserScan& scan, const FeatureSet& fs, const std::string& what, Judged& j) {
  ++j.scans;
  std::vector<char> in(scan.beam_count, 0);
  for (const Feature& f : fs.features()) {
    ++j.features;
    std::vector<double> d2;
    for (int k = f.first_point; k <= f.last_point; ++k)
      d2.push_back(std::pow(f.curve.closest_point(fs.points[k]).distance_m, 2));
    std::sort(d2.begin(), d2.end());
    const int n = std::min<int>(f.point_count, static_cast<int>(d2.size()));
    double s2 = 0.0;
    for (int k = 0; k < n; ++k) s2 += d2[k];
    const double rms = std::sqrt(s2 / std::max(1, n));
    if (rms > 0.03) ++j.bad_features;
    if (rms > j.worst_rms) {
      j.worst_rms = rms;
      j.worst = what + " beams " + std::to_string(f.first_beam) + ".." + std::to_string(f.last_beam) +
                (f.kind == FeatureKind::kLine ? " line" : " curve") + " own rms " + std::to_string(f.residual_rms_m);
    }
    for (int b = f.first_beam; b <= f.last_beam; ++b) in[b] = 1;
  }
  for (std::uint32_t b = 0; b < scan.beam_count; ++b) {
    if (scan.code[b] != kBeamValid || !(scan.range_m[b] <= 8.0f)) continue;
    ++j.valid;
    j.covered += in[b];
  }
}

// On real data a feature noisier than 3 cm RMS is dropped (feature_max_rms_m, not scaled with
// the range noise); the check below recomputes every feature's RMS from its points itself.
FeatureParams real_params() {
  FeatureParams p;
  p.feature_max_rms_sigmas = 0.0;
  return p;
}
// The CARMEN logs come from SICK LMS lasers: about 1 cm of range noise at any range, not the
// URG-04LX's 1% (the defaults), and some logs are quantized to 5 cm (1.4 cm RMS).
FeatureParams sick_params() {
  FeatureParams p = real_params();
  p.range_noise_fraction = 0.002;
  p.range_noise_min_m = 0.015;
  // 1 deg beams: small objects give few points. 3 beams span 3 deg, still more than the
  // default 6 URG-04LX beams (2.1 deg); with 4, a quarter of the valid beams of the crowded
  // halls (acapulco, edmonton: legs, chairs, posts) lie in clusters or pieces too small.
  p.min_points = 3;
  // Beams between two splits or at a corner join a neighbouring piece that still fits.
  p.small_piece_max_rms_sigmas = 3.0;
  // A finer split (0.01 m + 3 sigma instead of 0.03 m + 3 sigma) keeps the pieces of cluttered
  // halls within the 3 cm cap instead of dropping them whole.
  p.split_threshold_m = 0.01;
  return p;
}

void run_file(const std::string& rel, int first, int count, int stride, Judged& j,
              const FeatureParams& params = FeatureParams{}) {
  const auto path = splam::test::shared_file_or_skip(rel);
  FeatureExtractor fx(params);
  auto fs = std::make_unique<FeatureSet>();
  auto scan = std::make_unique<LaserScan>();
  for (int i = 0; i < count; ++i) {
    const int index = first + i * stride;
    splam::host::features::ScanFileInfo info;
    std::string error;
    INFO(rel << " index " << index);
    REQUIRE(splam::host::features::load_scan_file(path, index, *scan, info, error));
    REQUIRE(fx.extract(*scan, *fs) == ExtractStatus::kOk);
    judge(*scan, *fs, rel + " #" + std::to_string(index), j);
  }
}

void check(const Judged& j, bool check_coverage = true) {
  INFO("scans " << j.scans << " features " << j.features << " over 3 cm " << j.bad_features << " (worst "
                << j.worst_rms << " m at " << j.worst << "), coverage " << double(j.covered) / j.valid);
  CHECK(j.features > 0);
  CHECK(j.bad_features == 0);
  if (check_coverage) CHECK(double(j.covered) / j.valid >= 0.80);
}

}  // namespace

TEST_CASE("the real URG-04LX capture", "[features][shared]") {
  Judged j;
  run_file("scip/urg04lx-ug01-gd-0044-0725-01.bin", 0, 1, 1, j, real_params());
  check(j);
}

TEST_CASE("CARMEN logs: intel, aces, fr079, mit-csail", "[features][shared]") {
  for (const char* log : {"carmen/intel.clf.gz", "carmen/aces.clf.gz", "carmen/fr079.clf.gz", "carmen/mit-csail.clf.gz"}) {
    Judged j;
    run_file(log, 100, 20, 97, j, sick_params());
    INFO(log);
    check(j);
  }
}

TEST_CASE("CARMEN logs of curved buildings: acapulco, edmonton, fhw", "[features][shared]") {
  for (const char* log : {"carmen/gmapping-corrected/acapulco-corrected.log.gz",
                          "carmen/gmapping-corrected/edmonton-corrected.log.gz",
                          "carmen/gmapping-corrected/fhw-corrected.log.gz"}) {
    Judged j;
    run_file(log, 20, 20, 15, j, sick_params());
    INFO(log);
    WARN(log << " coverage " << double(j.covered) / j.valid);
    check(j);
    REQUIRE(double(j.covered) / j.valid >= 0.80);
  }
}

TEST_CASE("splam-features writes the features of the real scan as map.json features and an SVG", "[features][shared][tool]") {
  const auto capture = splam::test::shared_file_or_skip("scip/urg04lx-ug01-gd-0044-0725-01.bin");
  const auto tool = splam::test::binary_dir() / "bin" / "splam-features";
  if (!std::filesystem::exists(tool)) splam::test::skip_test("splam-features is not built");
  const auto dir = std::filesystem::temp_directory_path() / ("splam_features_test_" + std::to_string(::getpid()));
  std::filesystem::create_directories(dir);
  const std::string cmd = tool.string() + " --scan " + capture.string() + " --svg " + (dir / "f.svg").string() +
                          " --json " + (dir / "f.json").string() + " > " + (dir / "out.txt").string();
  REQUIRE(std::system(cmd.c_str()) == 0);
  std::ifstream in(dir / "f.json");
  const auto doc = nlohmann::json::parse(in);
  CHECK(doc.at("format") == "splam-map/1");
  CHECK(doc.at("frame") == "sensor");
  REQUIRE(doc.at("features").size() >= 3);
  for (const auto& f : doc.at("features")) {
    const std::string kind = f.at("kind");
    const int degree = f.at("degree");
    const auto n = f.at("control_points").size();
    CHECK((kind == "line" || kind == "curve"));
    if (kind == "line") CHECK((degree == 1 && n == 2));
    else CHECK(degree == 3);
    CHECK(f.at("knots").size() == n + degree + 1);
    CHECK(f.at("length_m").get<double>() > 0.0);
  }
  std::ifstream svg(dir / "f.svg");
  const std::string text((std::istreambuf_iterator<char>(svg)), std::istreambuf_iterator<char>());
  CHECK(text.find("<svg") != std::string::npos);
  CHECK(text.find("features") != std::string::npos);
  // A bad file is refused with a message naming it.
  const std::string bad = tool.string() + " --scan " + (dir / "missing.bin").string() + " 2> " +
                          (dir / "err.txt").string();
  CHECK(std::system(bad.c_str()) != 0);
  std::ifstream err(dir / "err.txt");
  const std::string etext((std::istreambuf_iterator<char>(err)), std::istreambuf_iterator<char>());
  CHECK(etext.find("missing.bin") != std::string::npos);
  std::filesystem::remove_all(dir);
}
