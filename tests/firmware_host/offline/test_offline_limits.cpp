// The accuracy limits on real data: splam-offline over ACES and FR079 scored with the
// relation metric on the local relations (|t2 - t1| <= 10 s). One parameter set for every log: the
// shipped config/carmen.toml, as splam-offline uses it. A limit not yet met would be hidden
// ("[.limits]": not registered with ctest) behind a regression guard at the figure reached; both
// logs now meet theirs.
#include <catch2/catch.hpp>
#include <filesystem>

#include "firmware_host/config/config.hpp"
#include "firmware_host/eval/offline.hpp"
#include "firmware_host/eval/relations.hpp"
#include "tests/support/shared_data.hpp"

namespace fs = std::filesystem;
using namespace splam::host;

namespace {

eval::RelationsResult run_and_score(const std::string& log, const std::string& relations) {
#ifdef SPLAM_SANITIZED
  // A whole log under Debug + sanitizers takes many minutes; the figures are the Release build's,
  // and tests/firmware_host/offline/test_offline.cpp runs the same code on log excerpts there.
  splam::test::skip_test("a whole log is too slow under sanitizers");
#endif
  const fs::path log_path = splam::test::shared_file_or_skip(log);
  const fs::path rel_path = splam::test::shared_file_or_skip(relations);
  eval::OfflineOptions opt;
  const SplamConfig cfg = load_config(splam::test::source_dir() / "config" / "carmen.toml");
  opt.carmen = cfg.carmen;
  opt.features = cfg.features;
  opt.localizer = cfg.localization;
  opt.map = cfg.map;
  opt.log = log_path;
  opt.out_dir = fs::temp_directory_path() / ("splam_limits_" + std::to_string(::getpid())) / log_path.stem();
  eval::OfflineResult res;
  REQUIRE(eval::run_offline(opt, res));
  std::vector<eval::Relation> rel;
  std::string error;
  REQUIRE(eval::load_relations(rel_path, rel, error));
  const auto r = eval::evaluate_relations(res.estimate, rel);
  WARN(log << ": " << eval::format_relations(r) << "prediction-only scans " << res.prediction_only << " of "
           << res.summary.scans << ", features " << res.summary.features);
  CHECK(r.skipped == 0);
  return r;
}

}  // namespace

TEST_CASE("ACES local relations within 0.035 m and 0.33 deg", "[host][offline][data]") {
  const auto r = run_and_score("carmen/aces.clf.gz", "carmen/relations/aces.relations");
  CHECK(r.local.trans_mean_m <= 0.035);
  CHECK(r.local.rot_mean_deg <= 0.33);
  // Measured 0.0332 m / 0.300 deg. Drift (no loop closure yet): 0.18 m / 0.61 deg (0.23 m /
  // 0.75 deg before the laser latency was learnt).
  CHECK(r.all.trans_mean_m <= 0.45);
}

TEST_CASE("FR079 local relations within 0.030 m and 0.38 deg", "[host][offline][data]") {
  // Measured 0.0247 m / 0.377 deg (0.0255 m / 0.407 deg before the learnt laser latency and the
  // interlaced sweeps of config/carmen.toml).
  const auto r = run_and_score("carmen/fr079.clf.gz", "carmen/relations/fr079.relations");
  CHECK(r.local.trans_mean_m <= 0.030);
  CHECK(r.local.rot_mean_deg <= 0.38);
  // With the odometry repaired (reversing) the drift is 0.032 m / 0.43 deg; 3.97 m / 12.6 deg before.
  CHECK(r.all.trans_mean_m <= 0.3);
}
