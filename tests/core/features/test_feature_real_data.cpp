// The extractor on real scans: the URG-04LX capture and CARMEN logs (including the curved
// buildings of gmapping-corrected/), with the shipped configs. Skipped where ../shared/data is
// absent. The splam-features tool is tested in tests/firmware_host/features.
#include <catch2/catch.hpp>

#include <algorithm>
#include <cmath>
#include <filesystem>
#include <memory>
#include <string>
#include <vector>

#include "core/features/feature_extractor.hpp"
#include "firmware_host/config/config.hpp"
#include "firmware_host/features/scan_source.hpp"
#include "rt/alloc_counter.hpp"
#include "tests/support/shared_data.hpp"

using namespace splam::core;

namespace {

struct Judged {
  int scans = 0, features = 0, bad_features = 0, misreported = 0, thin_features = 0;
  long valid = 0, covered = 0, span_points = 0, kept_points = 0;
  double worst_rms = 0.0, worst_span_rms = 0.0, worst_kept_share = 1.0;
  std::string worst;
  // The same scans with the cap off: what the cap removes.
  long covered_uncapped = 0;
  int uncapped_over_3cm = 0;
  std::uint64_t allocations = 0;  // heap allocations in extract() after each extractor's first scan
  double coverage() const { return double(covered) / std::max(1L, valid); }
  double coverage_uncapped() const { return double(covered_uncapped) / std::max(1L, valid); }
};

// Every feature within 3 cm RMS of its own points, recomputed here from the points and the curve
// (the point_count points between its first and last that lie nearest to it: the ones its fit
// kept), and the share of valid beams (no error, no no-return, <= 8 m) that belong to some
// feature. Also, per feature, how many of the points of its span it kept and their RMS.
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
    double s2 = 0.0, s2_all = 0.0;
    for (int k = 0; k < static_cast<int>(d2.size()); ++k) (k < n ? s2 : s2_all) += d2[k];
    s2_all += s2;
    const double rms = std::sqrt(s2 / std::max(1, n));
    const double span_rms = std::sqrt(s2_all / std::max<std::size_t>(1, d2.size()));
    const double kept_share = double(n) / std::max<std::size_t>(1, d2.size());
    j.span_points += static_cast<long>(d2.size());
    j.kept_points += n;
    if (rms > 0.03) ++j.bad_features;
    if (std::abs(rms - f.residual_rms_m) > 0.001) ++j.misreported;
    if (kept_share < 0.5) ++j.thin_features;
    j.worst_span_rms = std::max(j.worst_span_rms, span_rms);
    j.worst_kept_share = std::min(j.worst_kept_share, kept_share);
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

// The features of the same scan with the RMS cap off: how many exceed 3 cm and what they cover.
void judge_uncapped(const LaserScan& scan, const FeatureSet& fs, Judged& j) {
  std::vector<char> in(scan.beam_count, 0);
  for (const Feature& f : fs.features()) {
    if (f.residual_rms_m > 0.03) ++j.uncapped_over_3cm;
    for (int b = f.first_beam; b <= f.last_beam; ++b) in[b] = 1;
  }
  for (std::uint32_t b = 0; b < scan.beam_count; ++b)
    if (scan.code[b] == kBeamValid && scan.range_m[b] <= 8.0f) j.covered_uncapped += in[b];
}

// What ships: the config the tools use for that laser (config/carmen.toml for the CARMEN logs'
// SICK lasers, config/splamd.toml for the URG-04LX), read from the source tree.
splam::host::SplamConfig shipped(const char* name) {
  return splam::host::load_config(splam::test::source_dir() / "config" / name);
}

void run_file(const std::string& rel, int first, int count, int stride, Judged& j,
              const splam::host::SplamConfig& cfg) {
  const auto path = splam::test::shared_file_or_skip(rel);
  FeatureExtractor fx(cfg.features);
  FeatureParams uncapped = cfg.features;
  uncapped.feature_max_rms_m = 5.0;
  uncapped.feature_max_rms_sigmas = 0.0;
  FeatureExtractor fx_uncapped(uncapped);
  auto fs = std::make_unique<FeatureSet>();
  auto scan = std::make_unique<LaserScan>();
  for (int i = 0; i < count; ++i) {
    const int index = first + i * stride;
    splam::host::features::ScanFileInfo info;
    std::string error;
    INFO(rel << " index " << index);
    REQUIRE(splam::host::features::load_scan_file(path, index, *scan, info, error, cfg.carmen));
    REQUIRE(fx_uncapped.extract(*scan, *fs) == ExtractStatus::kOk);
    judge_uncapped(*scan, *fs, j);
    ExtractStatus st = ExtractStatus::kOk;
    {
      splam::rt::AllocationScope scope;
      st = fx.extract(*scan, *fs);
      if (i > 0) j.allocations += scope.count();
    }
    REQUIRE(st == ExtractStatus::kOk);
    judge(*scan, *fs, rel + " #" + std::to_string(index), j);
  }
}

// With feature_max_rms_sigmas = 0 (carmen.toml) the extractor itself drops every feature whose
// kept points fit worse than feature_max_rms_m = 3 cm RMS, so "every feature within 3 cm" is given
// by the cap as long as the figure the cap examines is the true one: the test recomputes it from
// the points (it must agree with residual_rms_m). What the cap does not give, and is checked:
// - the kept points are nearly all the points of the feature's span (no low RMS by dropping points);
// - the cap is not what makes the features good: with it off, the features over 3 cm that it
//   removes cover at most 5% of the valid beams (measured 0 to 4.9%);
// - coverage >= 80% with the cap as shipped (fr-clinic: see its test).
void check(const Judged& j, double min_coverage = 0.80) {
  INFO("scans " << j.scans << " features " << j.features << " over 3 cm " << j.bad_features << " (worst "
                << j.worst_rms << " m at " << j.worst << "), coverage " << j.coverage() << " (cap off "
                << j.coverage_uncapped() << ", " << j.uncapped_over_3cm << " features over 3 cm), points kept "
                << double(j.kept_points) / std::max(1L, j.span_points) << " (worst feature " << j.worst_kept_share
                << ", under half " << j.thin_features << "), worst span rms " << j.worst_span_rms
                << ", residual misreported " << j.misreported << ", allocations " << j.allocations);
  CHECK(j.features > 0);
  CHECK(j.allocations == 0);
  CHECK(j.bad_features == 0);
  CHECK(j.misreported == 0);
  CHECK(double(j.kept_points) / std::max(1L, j.span_points) >= 0.98);
  CHECK(j.thin_features == 0);
  CHECK(j.coverage() >= min_coverage);
  CHECK(j.coverage_uncapped() - j.coverage() <= 0.05);
}

}  // namespace

TEST_CASE("the real URG-04LX capture", "[features][shared]") {
  // splamd.toml as shipped: the real sensor's noise model (about 1 cm, measured on this capture,
  // see the next test) and the 3 cm cap alone. With the simulated sensor's 1% model instead, a
  // 6-beam edge piece at 3.5 m with 3.5 cm RMS passed a cap scaled with the noise.
  const auto cfg = shipped("splamd.toml");
  Judged j;
  run_file("scip/urg04lx-ug01-gd-0044-0725-01.bin", 0, 1, 1, j, cfg);
  check(j);
}

// The capture's range noise along the beam, on its straight walls (line features of 8 points or
// more; beams at under 60 deg incidence, not the two end beams of either side: edges mix ranges),
// against splamd.toml's model sigma(r): measured RMS of residual / sigma 1.04 over 383 beams, and
// 0.93 cm (0.17% of the range) over 10 beams of the wall at 5.4 m, where 1% would be 5.4 cm.
TEST_CASE("the real URG-04LX capture has the range noise of splamd.toml", "[features][shared]") {
  const auto cfg = shipped("splamd.toml");
  const auto path = splam::test::shared_file_or_skip("scip/urg04lx-ug01-gd-0044-0725-01.bin");
  FeatureExtractor fx(cfg.features);
  auto fs = std::make_unique<FeatureSet>();
  auto scan = std::make_unique<LaserScan>();
  splam::host::features::ScanFileInfo info;
  std::string error;
  REQUIRE(splam::host::features::load_scan_file(path, 0, *scan, info, error, cfg.carmen));
  REQUIRE(fx.extract(*scan, *fs) == ExtractStatus::kOk);
  double z2 = 0.0, far2 = 0.0, far_range = 0.0;
  int n = 0, n_far = 0;
  for (const Feature& f : fs->features()) {
    if (f.kind != FeatureKind::kLine || f.point_count < 8) continue;
    const Vec2 a = f.curve.front(), b = f.curve.back();
    const Vec2 d = (b - a).normalized(), nrm(-d.y(), d.x());
    for (int k = f.first_point + 2; k <= f.last_point - 2; ++k) {
      const Vec2 u = fs->points[k].normalized();
      const double cos_inc = std::abs(nrm.dot(u));
      if (cos_inc < 0.5) continue;
      const double r = fs->point_range_m[k];
      const double res = r - nrm.dot(a) / nrm.dot(u);  // measured minus the wall's range on that beam
      z2 += std::pow(res / fx.sigma_m(r), 2);
      ++n;
      if (r > 3.0) {
        far2 += res * res;
        far_range += r;
        ++n_far;
      }
    }
  }
  INFO("beams " << n << " rms residual/sigma " << std::sqrt(z2 / std::max(1, n)) << ", beyond 3 m " << n_far
                << " beams rms " << std::sqrt(far2 / std::max(1, n_far)) << " m at mean range "
                << far_range / std::max(1, n_far) << " m");
  REQUIRE(n >= 100);
  REQUIRE(n_far >= 5);
  CHECK(std::sqrt(z2 / n) >= 0.6);
  CHECK(std::sqrt(z2 / n) <= 1.4);
  // Well below 1% where that matters: a third of it.
  CHECK(std::sqrt(far2 / n_far) <= 0.01 * (far_range / n_far) / 3.0);
}

TEST_CASE("CARMEN logs: intel, aces, fr079, mit-csail", "[features][shared]") {
  const auto cfg = shipped("carmen.toml");
  for (const char* log : {"carmen/intel.clf.gz", "carmen/aces.clf.gz", "carmen/fr079.clf.gz", "carmen/mit-csail.clf.gz"}) {
    Judged j;
    INFO(log);
    run_file(log, 100, 20, 97, j, cfg);
    check(j);
  }
}

TEST_CASE("CARMEN log of the FR clinic", "[features][shared]") {
  // The clinic's halls are large and sparse: many valid beams within 8 m fall on clutter, things
  // one or two 1 deg beams wide (11% of the valid beams are in clusters of 1 or 2 points), where
  // split-and-merge leaves runs of 1-2 point pieces. Without refill_max_rms_sigmas (carmen.toml:
  // 2) coverage was 0.753 here; with it 0.834 (0.820 over 200 scans of the whole log).
  const auto cfg = shipped("carmen.toml");
  Judged j;
  run_file("carmen/fr-clinic.clf.gz", 100, 20, 97, j, cfg);
  check(j);
}

TEST_CASE("CARMEN logs of curved buildings: acapulco, edmonton, fhw", "[features][shared]") {
  const auto cfg = shipped("carmen.toml");
  for (const char* log : {"carmen/gmapping-corrected/acapulco-corrected.log.gz",
                          "carmen/gmapping-corrected/edmonton-corrected.log.gz",
                          "carmen/gmapping-corrected/fhw-corrected.log.gz"}) {
    Judged j;
    INFO(log);
    run_file(log, 20, 20, 15, j, cfg);
    check(j);
  }
}
