// splamd --sim through faulty links ([sim.faults.*], hil_mocks/faults): pulled cables, byte
// errors and a laser reporting hardware trouble. Each runs the full daemon, shortened with
// --duration; what is checked is the robot's safety and the daemon's recovery, on the simulated
// clock.
#include <catch2/catch.hpp>

#include <cstdlib>
#include <filesystem>
#include <fstream>
#include <string>
#include <vector>

#include "splamd_process.hpp"

namespace fs = std::filesystem;
using splam::test::fresh_dir;
using splam::test::run;
using splam::test::slurp;
using splam::test::summary;

namespace {

/// config/sim.toml plus the given TOML text (fault sections).
std::string config_with(const fs::path& dir, const std::string& name, const std::string& extra) {
  const fs::path p = dir / (name + ".toml");
  std::ofstream(p) << slurp(splam::test::source_dir() / "config" / "sim.toml") << "\n" << extra;
  return p.string();
}

int run_sim(const fs::path& d, const std::string& cfg, const std::string& out, double duration_s) {
  return run({"--sim", "--config", cfg, "--world", "corridors", "--seed", "1", "--duration", std::to_string(duration_s),
              "--quiet", "--out", (d / out).string()},
             d / (out + ".log"));
}

// The robot's braking from the controller's top speed at [control] brake_decel_mps2 (0.8 m/s^2).
constexpr double kBrakeFromTopSpeed_s = 0.6 / 0.8;

}  // namespace

TEST_CASE("splamd --sim: the laser's cable pulled for 5 s: stopped at once, reconnected, exploring again") {
  const fs::path d = fresh_dir("faults-urg-pull");
  REQUIRE(run_sim(d, config_with(d, "pull", "[sim.faults.scip]\noutages_s = [60.0, 65.0]\n"), "out", 110) == 0);
  const nlohmann::json s = summary(d / "out");
  INFO(s.dump(1));
  REQUIRE(s["outages"].size() == 1);
  const nlohmann::json& o = s["outages"][0];
  REQUIRE(o["moving"].get<bool>());  // pulled while driving: the case that matters
  // The stop leaves within 200 ms of the last scan; the robot is at rest within its braking time
  // plus 0.2 s.
  CHECK(o["stop_commanded_s"].get<double>() - o["last_bytes_s"].get<double>() <= 0.2);
  CHECK(o["at_rest_s"].get<double>() - o["stop_commanded_s"].get<double>() <= kBrakeFromTopSpeed_s + 0.2);
  CHECK(s["links"]["scip"]["disconnects"].get<int>() == 1);
  CHECK(s["links"]["scip"]["reconnects"].get<int>() == 1);
  const std::string events = slurp(d / "out" / "events.log");
  CHECK(events.find("urg: disconnected") != std::string::npos);
  CHECK(events.find("urg: streaming again") != std::string::npos);
  CHECK(s["deadline_misses"]["localization"].get<int>() == 0);  // no scans: nothing was late
  CHECK(s["collisions"].get<int>() == 0);
  CHECK(s["ate_rmse_m"].get<double>() <= 0.05);
  // Exploring again: the robot drove on after the laser came back.
  const nlohmann::json r = nlohmann::json::parse(slurp(d / "out" / "sim_robot.json"));
  CHECK(r["last_motion_s"].get<double>() > o["to_s"].get<double>() + 5.0);
  fs::remove_all(d);
}

TEST_CASE("splamd --sim: the P3DX's cable pulled for 5 s: its watchdog stops it, the link and the pose come back") {
  const fs::path d = fresh_dir("faults-p3dx-pull");
  REQUIRE(run_sim(d, config_with(d, "pull", "[sim.faults.arcos]\noutages_s = [60.0, 65.0]\n"), "out", 110) == 0);
  const nlohmann::json s = summary(d / "out");
  INFO(s.dump(1));
  REQUIRE(s["outages"].size() == 1);
  const nlohmann::json& o = s["outages"][0];
  REQUIRE(o["moving"].get<bool>());
  // No command reaches the robot: its own watchdog (2 s after the last one) stops it.
  CHECK(o["stop_commanded_s"].get<double>() - o["from_s"].get<double>() <= 2.1);
  CHECK(o["at_rest_s"].get<double>() - o["stop_commanded_s"].get<double>() <= kBrakeFromTopSpeed_s + 0.2);
  CHECK(s["links"]["arcos"]["link_losses"].get<int>() == 1);
  CHECK(s["links"]["arcos"]["reconnects"].get<int>() == 1);
  const std::string events = slurp(d / "out" / "events.log");
  CHECK(events.find("p3dx: reconnected") != std::string::npos);
  CHECK(events.find("odometry again after") != std::string::npos);
  CHECK(s["collisions"].get<int>() == 0);
  // The localizer followed the robot on its scans while the odometry was away.
  CHECK(s["ate_rmse_m"].get<double>() <= 0.05);
  // ... and the controller steers by the same odometry frame after the take-up: dead reckoning
  // from the estimate with the ARCOS thread's raw odometry put the robot 2.2 m off, steering it
  // into walls (blocked goals, a short exploration).
  CHECK(s["control_pose_error_m"]["max"].get<double>() <= 0.15);
  const nlohmann::json r = nlohmann::json::parse(slurp(d / "out" / "sim_robot.json"));
  CHECK(r["last_motion_s"].get<double>() > o["to_s"].get<double>() + 5.0);
  fs::remove_all(d);
}

TEST_CASE("splamd --sim: byte errors on both links are caught and counted, the robot explores on without contact") {
  // The rates: 1 in 10 000 on the laser's link, 1 in 1 000 on the P3DX's.
  const fs::path d = fresh_dir("faults-bytes");
  const std::string cfg = config_with(d, "bytes", "[sim.faults.arcos]\nbit_flip_rate = 0.001\n[sim.faults.scip]\nbit_flip_rate = 0.0001\n");
  REQUIRE(run_sim(d, cfg, "out", 150) == 0);
  const nlohmann::json s = summary(d / "out");
  INFO(s.dump(1));
  const auto& inj = s["faults_injected"];
  REQUIRE(inj["scip"]["to_host"]["flipped"].get<int>() > 50);
  REQUIRE(inj["arcos"]["to_host"]["flipped"].get<int>() > 50);
  // Every flipped SIP byte fails its 16-bit checksum; every flipped SCIP frame fails a line's
  // checksum (a 6-bit sum over a line catches any single-bit error): both dropped and counted.
  CHECK(s["links"]["arcos"]["bad_checksums"].get<int>() >= inj["arcos"]["to_host"]["flipped"].get<int>() / 2);
  CHECK(s["links"]["scip"]["bad_frames"].get<int>() >= inj["scip"]["to_host"]["flipped"].get<int>() / 2);
  CHECK(s["collisions"].get<int>() == 0);
  CHECK(s["ate_rmse_m"].get<double>() <= 0.1);
  CHECK(s["distance_m"].get<double>() > 20.0);
  fs::remove_all(d);
}

TEST_CASE("splamd --sim: laser hardware trouble: reset and resumed after one, three within 60 s stop the robot and exit 69") {
  const fs::path d = fresh_dir("faults-trouble");
  SECTION("one: reset, streaming again, the run goes on") {
    REQUIRE(run_sim(d, config_with(d, "one", "[sim.faults.scip]\nhardware_trouble_s = [40.0]\n"), "one", 70) == 0);
    const std::string events = slurp(d / "one" / "events.log");
    CHECK(events.find("urg: hardware trouble (status 50), 1 within 60 s") != std::string::npos);
    CHECK(events.find("urg: streaming again") != std::string::npos);
    CHECK(summary(d / "one")["ended_by"] == "--duration reached");
  }
  SECTION("three within 60 s: the device fault code, the robot stopped with its motors off") {
    CHECK(run_sim(d, config_with(d, "three", "[sim.faults.scip]\nhardware_trouble_s = [30.0, 45.0, 60.0]\n"), "three", 120) == 69);
    const nlohmann::json s = summary(d / "three");
    CHECK(s["ended_by"] == "the laser keeps reporting hardware trouble");
    const nlohmann::json r = nlohmann::json::parse(slurp(d / "three" / "sim_robot.json"));
    INFO(r.dump());
    // Stopped at once: at rest within the braking time (and 0.2 s) of the third report, then the
    // motors off. (The process's own exit waits on the laser's reply to its last command: not timed.)
    CHECK(r["last_motion_s"].get<double>() <= 60.0 + kBrakeFromTopSpeed_s + 0.2);
    CHECK(r["motors_off_s"].get<double>() >= 60.0);
    CHECK(r["motors_off_s"].get<double>() <= 60.0 + kBrakeFromTopSpeed_s + 0.5);
    CHECK_FALSE(r["motors_enabled_at_end"].get<bool>());
    CHECK(r["v_mmps_at_end"].get<double>() == 0.0);
  }
  SECTION("the limits are config: [scip] max_hardware_faults = 4 lets three pass") {
    REQUIRE(run_sim(d, config_with(d, "four", "[scip]\nmax_hardware_faults = 4\n[sim.faults.scip]\nhardware_trouble_s = [30.0, 45.0, 60.0]\n"),
                    "four", 75) == 0);
  }
  fs::remove_all(d);
}

TEST_CASE("splamd --sim: a faults section with a wrong value is refused, naming it") {
  const fs::path d = fresh_dir("faults-bad");
  CHECK(run_sim(d, config_with(d, "odd", "[sim.faults.scip]\noutages_s = [60.0]\n"), "o1", 5) == 78);
  CHECK(slurp(d / "o1.log").find("outages_s") != std::string::npos);
  CHECK(run_sim(d, config_with(d, "rate", "[sim.faults.arcos]\ndrop_rate = 2.0\n"), "o2", 5) == 78);
  CHECK(slurp(d / "o2.log").find("drop_rate") != std::string::npos);
  fs::remove_all(d);
}

TEST_CASE("splamd --sim: the output disk full: the run goes on, the failure is reported once, the last map stays readable") {
  const fs::path d = fresh_dir("faults-disk-full");
  const fs::path out = d / "out";
  fs::create_directories(out);
  // A small file system of its own (root only: CI runs as root); most of it taken before the run.
  if (std::system(("mount -t tmpfs -o size=1200k tmpfs " + out.string() + " 2>/dev/null").c_str()) != 0) {
    fs::remove_all(d);
    splam::test::skip_test("cannot mount a tmpfs here (needs root): the full-disk case is not run");
  }
  { std::ofstream(out / "filler") << std::string(1050 * 1024, 'x'); }
  const int rc = run({"--sim", "--world", "corridors", "--seed", "1", "--duration", "90", "--quiet", "--out", out.string()},
                     d / "log");
  const std::string log = slurp(d / "log");
  std::size_t reports = 0;
  for (std::size_t at = log.find("cannot write the outputs"); at != std::string::npos; at = log.find("cannot write the outputs", at + 1))
    ++reports;
  const bool map_readable = fs::exists(out / "map.json") && nlohmann::json::accept(slurp(out / "map.json"));
  const bool no_leftovers = !fs::exists(out / "map.svg.tmp") && !fs::exists(out / "trajectory.csv.tmp");
  (void)std::system(("umount " + out.string()).c_str());
  INFO(log);
  CHECK(rc == 0);                 // the run went on to its end
  CHECK(reports == 1);            // said once
  CHECK(map_readable);            // the last whole map.json
  CHECK(no_leftovers);            // no half-written copies taking the space
  fs::remove_all(d);
}
