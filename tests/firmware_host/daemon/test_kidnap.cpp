// Kidnap recovery in splamd --sim (issue 18): --kidnap-at teleports the true robot (odometry
// untouched) to a seeded random covered pose at least 3 m and 45 deg away; the daemon must say it
// is lost within 1 s, find itself again with the global matcher within 10 s, never touch a wall,
// and never think itself lost on a normal run. Runs the built executable in a child process.
#include <catch2/catch.hpp>

#include <fcntl.h>
#include <sys/wait.h>
#include <unistd.h>

#include <cmath>
#include <filesystem>
#include <fstream>
#include <nlohmann/json.hpp>
#include <numbers>
#include <sstream>
#include <string>
#include <vector>

#include "splamd_process.hpp"
#include "tests/support/shared_data.hpp"

namespace fs = std::filesystem;
using splam::test::fresh_dir;
using splam::test::run;
using splam::test::slurp;

namespace {

/// config/sim.toml with [relocalization] enabled (it is off by default).
std::string reloc_config(const fs::path& dir) {
  const fs::path p = dir / "sim-reloc.toml";
  std::ofstream(p) << slurp(splam::test::source_dir() / "config" / "sim.toml") << "\n[relocalization]\nenabled = true\n";
  return p.string();
}

}  // namespace

TEST_CASE("splamd --sim --kidnap-at: detected within 1 s, relocalized within 10 s, no contact") {
  const fs::path d = fresh_dir("kidnap-corridors");
  REQUIRE(run({"--sim", "--config", reloc_config(d), "--world", "corridors", "--seed", "1", "--quiet",
                      "--duration", "60", "--kidnap-at", "40", "--out", (d / "out").string()},
                     d / "log") == 0);
  const nlohmann::json s = nlohmann::json::parse(slurp(d / "out" / "summary.json"));
  const std::string events = slurp(d / "out" / "events.log");
  INFO(events);
  INFO(s.dump(1));
  REQUIRE(s["kidnaps"] == 1);
  // Where it was put: at least 3 m and 45 deg from where it was.
  const auto& k = s["kidnap_poses"][0];
  const double dx = k["to"][0].get<double>() - k["from"][0].get<double>();
  const double dy = k["to"][1].get<double>() - k["from"][1].get<double>();
  const double dth = std::remainder(k["to"][2].get<double>() - k["from"][2].get<double>(), 2.0 * std::numbers::pi);
  CHECK(std::hypot(dx, dy) >= 3.0);
  CHECK(std::abs(dth) >= std::numbers::pi / 4 - 1e-9);
  CHECK(k["t_s"].get<double>() == Approx(40.0).margin(0.01));
  CHECK(s["kidnaps_detected"] == 1);
  const double detect_s = s["kidnap_detection_s"][0].get<double>();
  CHECK(detect_s >= 0.0);
  CHECK(detect_s <= 1.0);
  CHECK(s["relocalized"] == 1);
  const double reloc_s = s["relocalization_s"][0].get<double>();
  CHECK(reloc_s >= 0.0);
  CHECK(reloc_s <= 10.0);
  CHECK(s["false_kidnap_detections"] == 0);
  CHECK(s["collisions"] == 0);
  CHECK(events.find("lost: ") != std::string::npos);
  CHECK(events.find("relocalized at ") != std::string::npos);
  // Back on track: the end of the run is localized again (the last row within 0.3 m of the truth).
  std::istringstream tr(slurp(d / "out" / "trajectory.csv"));
  std::string line, last;
  while (std::getline(tr, line)) last = line;
  std::vector<double> v;
  std::istringstream ls(last);
  for (std::string f; std::getline(ls, f, ',');) v.push_back(std::stod(f));
  REQUIRE(v.size() >= 10);
  CHECK(std::hypot(v[1] - v[7], v[2] - v[8]) <= 0.3);
}

TEST_CASE("splamd --sim: a normal run segment is never taken for a kidnap") {
  const fs::path d = fresh_dir("kidnap-normal");
  REQUIRE(run({"--sim", "--config", reloc_config(d), "--world", "corridors", "--seed", "1", "--quiet",
                      "--duration", "300", "--out", (d / "out").string()},
                     d / "log") == 0);
  const nlohmann::json s = nlohmann::json::parse(slurp(d / "out" / "summary.json"));
  INFO(slurp(d / "out" / "events.log"));
  CHECK(s["kidnaps"] == 0);
  CHECK(s["kidnaps_detected"] == 0);
  CHECK(s["false_kidnap_detections"] == 0);
  CHECK(s["losses"] == 0);
  CHECK(s["collisions"] == 0);
}
