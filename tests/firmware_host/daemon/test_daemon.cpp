// splamd as users run it: the unchanged daemon against the emulated P3DX and URG-04LX on ptys
// (--sim), its determinism at any speed, record and replay, SIGTERM while moving, the control
// socket, and the exit codes of bad input. Runs the built executable in a child process.
#include <catch2/catch.hpp>

#include <signal.h>
#include <fcntl.h>
#include <sys/wait.h>
#include <unistd.h>

#include <algorithm>
#include <chrono>
#include <cmath>
#include <cstdlib>
#include <filesystem>
#include <fstream>
#include <nlohmann/json.hpp>
#include <sstream>
#include <string>
#include <thread>
#include <vector>

#include "splamd_process.hpp"
#include "tests/support/shared_data.hpp"

namespace fs = std::filesystem;
using splam::test::fresh_dir;
using splam::test::run;
using splam::test::slurp;
using splam::test::spawn;
using splam::test::wait_exit;

using splam::test::estimate_columns;
using splam::test::summary;

namespace {

/// splamd --sim (corridors seed 1) for duration_s with a test-hook stall (THREAD:AT:FOR), its
/// outputs in dir/out: the summary and the simulated robot's log.
struct StalledRun {
  nlohmann::json summary, robot;
};
StalledRun run_stalled(const fs::path& dir, const std::string& duration_s, const std::string& stall) {
  REQUIRE(run({"--sim", "--quiet", "--duration", duration_s, "--stall", stall, "--out", (dir / "out").string()},
              dir / "log") == 0);
  return {summary(dir / "out"), nlohmann::json::parse(slurp(dir / "out" / "sim_robot.json"))};
}

}  // namespace

TEST_CASE("splamd --sim: the run's outputs carry every key of the contract") {
  const fs::path d = fresh_dir("keys");
  REQUIRE(run({"--sim", "--duration", "15", "--quiet", "--out", (d / "out").string()}, d / "log") == 0);
  const nlohmann::json s = summary(d / "out");
  for (const char* k : {"mode", "input", "scans", "distance_m", "duration_s", "wall_s", "features", "srt_nodes",
                        "latency_us", "allocations_after_init", "coverage", "ate_rmse_m", "odom_ate_rmse_m",
                        "max_pos_err_m", "max_heading_err_deg", "collisions", "exploration_complete", "kidnaps",
                        "relocalized", "relocalization_s", "kidnaps_detected", "kidnap_detection_s",
                        "false_kidnap_detections", "loop_closures", "false_loop_closures", "time_to_95_s",
                        "path_to_95_m", "latency_e2e_us"})
    CHECK(s.contains(k));
  CHECK(s["mode"] == "sim");
  CHECK(s["scans"].get<int>() > 100);  // 10 scans/s through the real drivers
  CHECK(s["allocations_after_init"].get<int>() == 0);
  CHECK(s["collisions"].get<int>() == 0);
  CHECK(s["ate_rmse_m"].get<double>() < 0.05);
  // The supervisor's memory samples (a soak's measure), every 60 s from the start.
  REQUIRE(s["rss_kib"].size() == 1);
  CHECK(s["rss_kib"][0][1].get<double>() > 1000.0);
  for (const char* f : {"trajectory.csv", "map.json", "map.svg", "map.pgm", "map.yaml", "events.log"})
    CHECK(fs::file_size(d / "out" / f) > 0);
  CHECK(slurp(d / "out" / "trajectory.csv").rfind("t,est_x,est_y,est_th,odo_x,odo_y,odo_th,true_x,true_y,true_th,matched,quality", 0) == 0);
  const std::string events = slurp(d / "out" / "events.log");
  CHECK(events.find("p3dx: connected") != std::string::npos);
  CHECK(events.find("urg: streaming") != std::string::npos);
  fs::remove_all(d);
}

TEST_CASE("splamd --sim: the same seed gives the same trajectory.csv twice and at another speed") {
  const fs::path d = fresh_dir("determinism");
  const std::vector<std::string> base = {"--sim", "--seed", "3", "--duration", "12", "--quiet"};
  auto with = [&](const std::vector<std::string>& extra, const std::string& out) {
    return splam::test::run_with(base, extra, d, out);
  };
  REQUIRE(with({}, "a") == 0);
  REQUIRE(with({}, "b") == 0);
  REQUIRE(with({"--speed", "4"}, "c") == 0);  // 12 s simulated in 3 s of wall time
  const std::string a = slurp(d / "a" / "trajectory.csv");
  REQUIRE(a.size() > 1000);
  CHECK(slurp(d / "b" / "trajectory.csv") == a);
  CHECK(slurp(d / "c" / "trajectory.csv") == a);
  CHECK(summary(d / "c")["wall_s"].get<double>() >= 2.5);
  fs::remove_all(d);
}

TEST_CASE("splamd --record then --replay: the replayed estimate is bit-identical") {
  const fs::path d = fresh_dir("replay");
  const fs::path rec = d / "run.splamrec";
  REQUIRE(run({"--sim", "--duration", "12", "--quiet", "--record", rec.string(), "--out", (d / "live").string()},
              d / "live.log") == 0);
  REQUIRE(fs::file_size(rec) > 10000);
  REQUIRE(run({"--replay", rec.string(), "--quiet", "--out", (d / "replay").string()}, d / "replay.log") == 0);
  const std::string live = estimate_columns(d / "live"), replay = estimate_columns(d / "replay");
  REQUIRE(std::count(live.begin(), live.end(), '\n') > 100);
  CHECK(replay == live);
  CHECK(summary(d / "replay")["mode"] == "replay");

  SECTION("cut short (a crash): replays to its last whole record with a warning, exit 0") {
    const fs::path cut = d / "cut.splamrec";
    fs::copy_file(rec, cut);
    fs::resize_file(cut, fs::file_size(rec) * 2 / 3 + 7);
    CHECK(run({"--replay", cut.string(), "--quiet", "--out", (d / "cut").string()}, d / "cut.log") == 0);
    const std::string log = slurp(d / "cut.log");
    CHECK(log.find("warning") != std::string::npos);
    CHECK(log.find("byte") != std::string::npos);
    const std::string part = estimate_columns(d / "cut");
    CHECK(std::count(part.begin(), part.end(), '\n') > 20);
    CHECK(live.rfind(part.substr(0, part.size() / 2), 0) == 0);  // the same estimates, as far as they go
  }
  SECTION("corrupted in the middle: refused with the data exit code, naming the record") {
    const fs::path bad = d / "bad.splamrec";
    fs::copy_file(rec, bad);
    {
      std::fstream f(bad, std::ios::in | std::ios::out | std::ios::binary);
      f.seekp(static_cast<std::streamoff>(fs::file_size(bad) / 2));
      const char x = 0x5A;
      f.write(&x, 1);
      f.seekp(static_cast<std::streamoff>(fs::file_size(bad) / 2 + 1));
      f.write(&x, 1);
    }
    CHECK(run({"--replay", bad.string(), "--quiet", "--out", (d / "bad").string()}, d / "bad.log") == 65);
    CHECK(slurp(d / "bad.log").find("record") != std::string::npos);
  }
  fs::remove_all(d);
}

TEST_CASE("splamd --sim: SIGTERM while moving stops the robot, disables its motors and exits 0") {
  const fs::path d = fresh_dir("sigterm");
  // Paced at 4x real time so the signal lands while the robot drives: 6 s after the P3DX is
  // connected (a sanitized build takes seconds to start; its signal handler is not in yet).
  const pid_t pid = spawn({"--sim", "--speed", "4", "--quiet", "--out", (d / "out").string()}, d / "log");
  for (int i = 0; i < 600 && slurp(d / "out" / "events.log").find("p3dx: connected") == std::string::npos; ++i)
    std::this_thread::sleep_for(std::chrono::milliseconds(100));
  std::this_thread::sleep_for(std::chrono::seconds(6));
  const auto t0 = std::chrono::steady_clock::now();
  ::kill(pid, SIGTERM);
  const int rc = wait_exit(pid);
  const double exit_s = std::chrono::duration<double>(std::chrono::steady_clock::now() - t0).count();
  CHECK(rc == 0);
  CHECK(exit_s < 5.0);
  const nlohmann::json r = nlohmann::json::parse(slurp(d / "out" / "sim_robot.json"));
  INFO(r.dump());
  CHECK(r["last_motion_s"].get<double>() > 5.0);  // it was driving
  CHECK_FALSE(r["motors_enabled_at_end"].get<bool>());
  CHECK(r["v_mmps_at_end"].get<double>() == Approx(0.0).margin(1.0));
  // At rest within the braking time (0.5 m/s at 0.3 m/s^2: 1.7 s) plus 0.2 s, on the simulated clock.
  CHECK(r["stopped_at_s"].get<double>() >= 0.0);
  CHECK(r["stopped_at_s"].get<double>() - r["shutdown_s"].get<double>() <= 1.9);
  CHECK(r["motors_off_s"].get<double>() >= 0.0);
  CHECK(slurp(d / "out" / "events.log").find("shutting down: SIGTERM") != std::string::npos);
  fs::remove_all(d);
}

TEST_CASE("splamd --sim killed mid-run: trajectory.csv holds whole rows up to its last refresh") {
  // trajectory.csv is appended at each 5 s refresh (a wall-clock period) and rewritten only at the
  // end: a run that dies leaves the rows of its refreshes, each line whole, in scan order.
  const fs::path d = fresh_dir("sigkill");
  const pid_t pid = spawn({"--sim", "--speed", "4", "--quiet", "--out", (d / "out").string()}, d / "log");
  for (int i = 0; i < 600 && slurp(d / "out" / "events.log").find("p3dx: connected") == std::string::npos; ++i)
    std::this_thread::sleep_for(std::chrono::milliseconds(100));
  std::this_thread::sleep_for(std::chrono::seconds(12));  // two refreshes at least, with margin
  ::kill(pid, SIGKILL);
  wait_exit(pid);
  std::istringstream in(slurp(d / "out" / "trajectory.csv"));
  std::string line;
  REQUIRE(std::getline(in, line));
  CHECK(line.rfind("t,est_x,est_y,est_th,", 0) == 0);
  int rows = 0;
  double last_t = -1.0;
  while (std::getline(in, line)) {
    INFO(line);
    CHECK(std::count(line.begin(), line.end(), ',') == 11);
    const double t = std::stod(line.substr(0, line.find(',')));
    CHECK(t > last_t);
    last_t = t;
    ++rows;
  }
  CHECK(rows >= 40);  // 4 s of robot time at least, even on a loaded machine
  fs::remove_all(d);
}

TEST_CASE("splamd ctl: pause stops the robot, resume goes on", "[paced]") {
  const fs::path d = fresh_dir("ctl");
  const fs::path out = d / "out";
  const pid_t pid = spawn({"--sim", "--speed", "4", "--duration", "80", "--quiet", "--out", out.string()}, d / "log");
  const std::string sock = (out / "ctl.sock").string();
  for (int i = 0; i < 100 && !fs::exists(sock); ++i) std::this_thread::sleep_for(std::chrono::milliseconds(50));
  std::this_thread::sleep_for(std::chrono::seconds(4));
  REQUIRE(run({"ctl", "--socket", sock, "pause"}, d / "pause.log") == 0);
  std::this_thread::sleep_for(std::chrono::seconds(3));
  REQUIRE(run({"ctl", "--socket", sock, "status"}, d / "status.log") == 0);
  CHECK(slurp(d / "status.log").find("paused: yes") != std::string::npos);
  REQUIRE(run({"ctl", "--socket", sock, "resume"}, d / "resume.log") == 0);
  REQUIRE(wait_exit(pid) == 0);
  // The odometry holds still for most of the 12 simulated seconds of the pause, then moves again.
  std::istringstream in(slurp(out / "trajectory.csv"));
  std::string line;
  std::getline(in, line);
  std::vector<std::pair<double, std::pair<double, double>>> odo;
  while (std::getline(in, line)) {
    std::vector<std::string> f;
    std::istringstream ls(line);
    std::string x;
    while (std::getline(ls, x, ',')) f.push_back(x);
    odo.push_back({std::stod(f[0]), {std::stod(f[4]), std::stod(f[5])}});
  }
  const std::string events = slurp(out / "events.log");
  const auto pause_at = std::stod(events.substr(events.rfind('\n', events.find("ctl: pause")) + 1));
  const auto resume_at = std::stod(events.substr(events.rfind('\n', events.find("ctl: resume")) + 1));
  CHECK(resume_at - pause_at > 6.0);
  double moved_during = 0.0, moved_after = 0.0;
  for (std::size_t i = 1; i < odo.size(); ++i) {
    const double step = std::hypot(odo[i].second.first - odo[i - 1].second.first, odo[i].second.second - odo[i - 1].second.second);
    if (odo[i].first > pause_at + 2.0 && odo[i].first < resume_at) moved_during += step;
    if (odo[i].first > resume_at) moved_after += step;
  }
  CHECK(moved_during < 0.01);
  CHECK(moved_after > 0.2);
  fs::remove_all(d);
}

TEST_CASE("splamd --sim: a stalled control thread: the ARCOS thread stops the robot at its deadline") {
  // Corridors seed 1 drives at 0.49 m/s from 7.3 s to 10 s; the control thread does nothing from 8 s.
  const fs::path d = fresh_dir("stall-control");
  const auto [s, r] = run_stalled(d, "10.5", "control:8:5");
  INFO(r.dump() << s["deadline_misses"].dump());
  CHECK(s["deadline_misses"]["control"].get<int>() == 1);
  CHECK(slurp(d / "out" / "events.log").find("control: no command for") != std::string::npos);
  // At rest within the deadline (0.2 s and one 50 ms cycle), the braking time (0.5 m/s at the
  // 0.8 m/s^2 set on the robot: 0.63 s) and 0.1 s; without the deadline it drives on to 10.5 s.
  CHECK(r["stopped_at_s"].get<double>() >= 8.0);
  CHECK(r["stopped_at_s"].get<double>() <= 8.0 + 0.25 + 0.63 + 0.1);
  CHECK(r["last_motion_s"].get<double>() < 9.0);
  fs::remove_all(d);
}

TEST_CASE("splamd --sim: a stalled localization thread: reported, and the robot stops on its stale pose") {
  const fs::path d = fresh_dir("stall-loc");
  const auto [s, r] = run_stalled(d, "10.5", "localization:8:5");
  INFO(r.dump() << s["deadline_misses"].dump());
  CHECK(s["deadline_misses"]["localization"].get<int>() == 1);
  CHECK(slurp(d / "out" / "events.log").find("localization: no pose for") != std::string::npos);
  // The first scan left unlocalized for [control] localization_timeout_s stops the robot, within
  // a scan period and that timeout of the stall; at rest after the braking time and 0.2 s.
  REQUIRE(s["stalls"].size() == 1);
  const nlohmann::json& st = s["stalls"][0];
  REQUIRE(st["moving"].get<bool>());
  CHECK(st["stop_commanded_s"].get<double>() - st["from_s"].get<double>() <= 0.1 + 0.15 + 0.01);
  CHECK(st["at_rest_s"].get<double>() - st["stop_commanded_s"].get<double>() <= 0.63 + 0.2);
  CHECK(s["localization_late_stops"].get<int>() == 1);
  CHECK(r["last_motion_s"].get<double>() < 9.5);
  fs::remove_all(d);
}

TEST_CASE("splamd --sim: the localization stalled for 1 s: a stop within 300 ms, then driving on") {
  // The reliability issue's case: every command carries its pose's stamp, and every scan reaches
  // the controller before its pose does; a scan not localized in time is a stop.
  const fs::path d = fresh_dir("stall-loc-1s");
  const auto [s, r] = run_stalled(d, "20", "localization:8:1");
  INFO(s.dump(1));
  REQUIRE(s["stalls"].size() == 1);
  const nlohmann::json& st = s["stalls"][0];
  REQUIRE(st["moving"].get<bool>());
  CHECK(st["stop_commanded_s"].get<double>() - st["from_s"].get<double>() <= 0.3);
  CHECK(s["localization_late_stops"].get<int>() == 1);
  CHECK(s["collisions"].get<int>() == 0);
  CHECK(s["ate_rmse_m"].get<double>() <= 0.05);
  CHECK(r["last_motion_s"].get<double>() > 12.0);  // localized again, driving on
  fs::remove_all(d);
}

TEST_CASE("splamd --sim: a low battery sends the robot back to the root, where it stops") {
  const fs::path d = fresh_dir("battery");
  REQUIRE(run({"--sim", "--quiet", "--duration", "300", "--sim-event", "20:battery=11.0", "--out", (d / "out").string()},
              d / "log") == 0);
  const nlohmann::json s = summary(d / "out");
  INFO(s.dump(1));
  const std::string events = slurp(d / "out" / "events.log");
  CHECK(events.find("battery low (11.0 V): returning to the root") != std::string::npos);
  CHECK(s["ended_by"] == "battery low, back at the root");
  CHECK(s["duration_s"].get<double>() < 300.0);
  // The true pose at the end: corridors' start is (3, 6).
  std::istringstream in(slurp(d / "out" / "trajectory.csv"));
  std::string line, last;
  while (std::getline(in, line)) last = line;
  std::vector<double> f;
  std::istringstream ls(last);
  for (std::string x; std::getline(ls, x, ',');) f.push_back(std::stod(x));
  REQUIRE(f.size() >= 9);
  CHECK(std::hypot(f[7] - 3.0, f[8] - 6.0) < 0.2);
  fs::remove_all(d);
}

TEST_CASE("splamd --sim: the robot's own motors button holds it, the daemon never re-enables the motors") {
  const fs::path d = fresh_dir("button");
  REQUIRE(run({"--sim", "--quiet", "--duration", "40", "--sim-event", "20:motors-button", "--out", (d / "out").string()},
              d / "log") == 0);
  const nlohmann::json r = nlohmann::json::parse(slurp(d / "out" / "sim_robot.json"));
  INFO(r.dump());
  CHECK(slurp(d / "out" / "events.log").find("motors were disabled on the robot") != std::string::npos);
  CHECK(r["last_motion_s"].get<double>() <= 20.1);
  CHECK_FALSE(r["motors_enabled_at_end"].get<bool>());
  fs::remove_all(d);
}

TEST_CASE("splamd --sim: a robot that is not a P3DX is refused by name, with the device exit code") {
  const fs::path d = fresh_dir("p3at");
  std::ofstream(d / "p3at.toml") << slurp(splam::test::source_dir() / "config" / "sim.toml")
                                  << "\n[sim]\nrobot_subclass = \"p3at\"\n";
  CHECK(run({"--sim", "--config", (d / "p3at.toml").string(), "--quiet", "--duration", "20", "--out",
             (d / "out").string()},
            d / "log") == 69);
  const std::string events = slurp(d / "out" / "events.log");
  INFO(events);
  CHECK(events.find("p3at") != std::string::npos);
  CHECK(events.find("shutting down: the robot on the ARCOS link is not a P3DX") != std::string::npos);
  fs::remove_all(d);
}

TEST_CASE("splamd: bad input gets the exit code of the README's table and a message naming it") {
  const fs::path d = fresh_dir("bad");
  CHECK(run({"--frobnicate"}, d / "usage.log") == 64);
  CHECK(slurp(d / "usage.log").find("--frobnicate") != std::string::npos);
  CHECK(run({"--sim"}, d / "noout.log") == 64);
  CHECK(run({"--sim", "--patrol-until", "soon", "--out", (d / "o0").string()}, d / "patrol.log") == 64);
  CHECK(slurp(d / "patrol.log").find("--patrol-until") != std::string::npos);
  {
    std::ofstream(d / "bad.toml") << "[planner]\nperception_radius_m = \"far\"\n";
  }
  CHECK(run({"--check-config", (d / "bad.toml").string()}, d / "config.log") == 78);
  CHECK(slurp(d / "config.log").find("perception_radius_m") != std::string::npos);
  CHECK(run({"--sim", "--config", (d / "bad.toml").string(), "--out", (d / "o1").string()}, d / "config2.log") == 78);
  CHECK(run({"--sim", "--world", "no-such-world", "--out", (d / "o2").string()}, d / "world.log") == 65);
  CHECK(slurp(d / "world.log").find("no-such-world") != std::string::npos);
  {
    std::ofstream(d / "junk.splamrec") << "this is not a recording";
  }
  CHECK(run({"--replay", (d / "junk.splamrec").string(), "--out", (d / "o3").string()}, d / "junk.log") == 65);
  CHECK(run({"--version"}, d / "version.log") == 0);
  CHECK(slurp(d / "version.log").rfind("splamd ", 0) == 0);
  fs::remove_all(d);
}

TEST_CASE("splamd on the robot with no devices: waits for them, runs unprivileged when refused, stops on SIGTERM") {
  const fs::path d = fresh_dir("live");
  // No /dev/p3dx, no /dev/urg here: the daemon must keep trying, never simulate, never exit.
  std::ofstream(d / "robot.toml") << slurp(splam::test::source_dir() / "config" / "splamd.toml");
  ::setenv("SPLAM_RT_FORCE_UNPRIVILEGED", "1", 1);  // CI is root: force the refusal
  const pid_t pid = spawn({"--config", (d / "robot.toml").string(), "--socket", (d / "ctl.sock").string(), "--out",
                           (d / "out").string()},
                          d / "log");
  ::unsetenv("SPLAM_RT_FORCE_UNPRIVILEGED");
  std::this_thread::sleep_for(std::chrono::seconds(3));
  int st = 0;
  REQUIRE(::waitpid(pid, &st, WNOHANG) == 0);  // still up
  REQUIRE(run({"ctl", "--socket", (d / "ctl.sock").string(), "status"}, d / "status.log") == 0);
  CHECK(slurp(d / "status.log").find("robot: not connected") != std::string::npos);
  ::kill(pid, SIGTERM);
  CHECK(wait_exit(pid) == 0);
  const std::string events = slurp(d / "out" / "events.log");
  CHECK(events.find("urg: not ready") != std::string::npos);
  CHECK(events.find("unprivileged") != std::string::npos);
  CHECK(summary(d / "out")["mode"] == "live");
  fs::remove_all(d);
}

TEST_CASE("splamd --sim explores corridors through the real drivers: coverage, ATE, no collision, no allocation", "[long]") {
  // The limits for the whole exploration of the default world at full speed (about 70 s).
  const fs::path d = fresh_dir("corridors");
  REQUIRE(run({"--sim", "--quiet", "--out", (d / "out").string()}, d / "log") == 0);
  const nlohmann::json s = summary(d / "out");
  INFO(s.dump(1));
  CHECK(s["exploration_complete"].get<bool>());
  CHECK(s["ended_by"] == "exploration complete, back at the root");
  CHECK(s["coverage"].get<double>() >= 0.98);
  CHECK(s["ate_rmse_m"].get<double>() <= 0.05);
  CHECK(s["odom_ate_rmse_m"].get<double>() >= 10.0 * s["ate_rmse_m"].get<double>());
  CHECK(s["collisions"].get<int>() == 0);
  CHECK(s["allocations_after_init"].get<int>() == 0);
  // A healthy localization is never taken for a stalled one, nor the steered-by pose far off.
  CHECK(s["localization_late_stops"].get<int>() == 0);
  CHECK(s["control_pose_error_m"]["max"].get<double>() <= 0.2);
  fs::remove_all(d);
}
