// The replay's reading of a recording's notes: where the recorded run applied each pose-graph
// optimization (on the robot, the first scan after its solve finished), so the replay applies it
// at the same scan.
#include <catch2/catch.hpp>
#include <filesystem>
#include <string>
#include <unistd.h>

#include "firmware_host/daemon/replay_feeder.hpp"
#include "firmware_host/record/recording.hpp"
#include "rt/time_domain.hpp"

namespace fs = std::filesystem;
using namespace splam::host;
using splam::host::daemon::ReplayFeeder;

namespace {

fs::path write_with_notes(const std::string& name, const std::vector<std::string>& notes) {
  const fs::path p = fs::temp_directory_path() / ("splamd-feeder-" + std::to_string(::getpid()) + "-" + name);
  record::RecordingWriter w;
  record::Header h;
  h.mode = "live";
  h.config_toml = "";
  h.metadata_json = R"({"start_pose": [0, 0, 0]})";
  std::string err;
  REQUIRE(w.open(p.string(), h, &err));
  std::int64_t t = 1000;
  REQUIRE(w.append(record::kArcosRx, t, std::vector<std::uint8_t>{0xFA, 0xFB}, &err));
  for (const std::string& n : notes) {
    t += 1000;
    REQUIRE(w.append(record::kNote, t, std::vector<std::uint8_t>(n.begin(), n.end()), &err));
  }
  REQUIRE(w.finish(&err));
  return p;
}

}  // namespace

TEST_CASE("replay feeder: each optimization is applied at the scan the recording noted", "[host][daemon]") {
  const fs::path p = write_with_notes("notes", {"graph begun=10 applied=14", "graph begun=30 applied=31",
                                                "graph begun=50 applied=never", "scans=60"});
  splam::rt::SimTimeDomain domain;
  ReplayFeeder f(domain, fs::temp_directory_path().string());
  std::string err;
  REQUIRE(f.load(p.string(), &err));
  CHECK(f.graph_applied_at(10) == 14);
  CHECK(f.graph_applied_at(30) == 31);
  CHECK(f.graph_applied_at(50) == ReplayFeeder::kNever);  // the run ended before it was applied
  CHECK(f.graph_applied_at(11) == ReplayFeeder::kNotNoted);
  CHECK(f.recorded_scans() == 60);
  fs::remove(p);
}

TEST_CASE("replay feeder: notes it does not know are left alone", "[host][daemon]") {
  const fs::path p = write_with_notes("odd", {"graph begun=x applied=3", "graph begun=7 applied=soon", "hello"});
  splam::rt::SimTimeDomain domain;
  ReplayFeeder f(domain, fs::temp_directory_path().string());
  std::string err;
  REQUIRE(f.load(p.string(), &err));
  CHECK(f.graph_applied_at(7) == ReplayFeeder::kNotNoted);
  CHECK(f.recorded_scans() == 0);
  fs::remove(p);
}
