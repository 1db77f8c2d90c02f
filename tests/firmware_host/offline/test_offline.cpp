// splam-offline as a library call (run_offline) and as an executable, on a synthetic log and on
// the real logs. The issue's accuracy limits on ACES and FR079 are in test_offline_limits.cpp.
#include <catch2/catch.hpp>
#include <cmath>
#include <cstdio>
#include <filesystem>
#include <fstream>
#include <functional>
#include <nlohmann/json.hpp>
#include <numbers>
#include <sstream>
#include <sys/wait.h>

#include "firmware_host/common/exit_codes.hpp"
#include "firmware_host/config/config.hpp"
#include "firmware_host/eval/offline.hpp"
#include "firmware_host/io/carmen_log.hpp"
#include "rt/alloc_counter.hpp"
#include "tests/support/shared_data.hpp"

namespace fs = std::filesystem;
using namespace splam::host;
using splam::host::ConfigError;
using splam::core::Pose2;

namespace {

fs::path temp_dir(const std::string& name) {
  const fs::path dir = fs::temp_directory_path() / ("splam_test_offline_" + std::to_string(::getpid())) / name;
  fs::create_directories(dir);
  return dir;
}

/// Range from p along angle a to the inside walls of the box [-hx, hx] x [-hy, hy].
double box_range(double px, double py, double a, double hx, double hy) {
  const double c = std::cos(a), s = std::sin(a);
  double t = 1e9;
  if (c > 1e-12) t = std::min(t, (hx - px) / c);
  if (c < -1e-12) t = std::min(t, (-hx - px) / c);
  if (s > 1e-12) t = std::min(t, (hy - py) / s);
  if (s < -1e-12) t = std::min(t, (-hy - py) / s);
  return t;
}

/// A log of a robot driving along a 12 x 8 m box room: 181-beam FLASER lines, odometry with a
/// heading drift, ODOM lines in between; `neff` adds GMapping-style NEFF lines.
std::string synthetic_log(int scans, bool neff) {
  std::ostringstream o;
  o << "# synthetic test log\n";
  char buf[64];
  for (int k = 0; k < scans; ++k) {
    const double t = 100.0 + 0.2 * k;
    const double x = -4.0 + 0.04 * k, y = 0.3 * std::sin(0.05 * k), th = 0.1 * std::sin(0.03 * k);
    const double ox = x, oy = y + 0.001 * k, oth = th + 0.0005 * k;  // drifting odometry
    std::snprintf(buf, sizeof buf, "%.6f", t - 0.1);
    o << "ODOM " << ox << " " << oy << " " << oth << " 0.2 0 0 " << buf << " test " << buf << "\n";
    if (neff) o << "NEFF 30.0 " << buf << " test " << buf << "\n";
    o << "FLASER 181";
    for (int i = 0; i < 181; ++i) {
      const double a = th - std::numbers::pi / 2 + i * std::numbers::pi / 180.0;
      std::snprintf(buf, sizeof buf, " %.3f", box_range(x, y, a, 6.0, 4.0));
      o << buf;
    }
    std::snprintf(buf, sizeof buf, "%.6f", t);
    char poses[200];
    if (neff)
      std::snprintf(poses, sizeof poses, " %.6f %.6f %.6f %.6f %.6f %.6f ", x, y, th, x, y, th);
    else
      std::snprintf(poses, sizeof poses, " %.6f %.6f %.6f %.6f %.6f %.6f ", ox, oy, oth, ox, oy, oth);
    o << poses << buf << " test " << buf << "\n";
  }
  return o.str();
}

/// The log with every line for which bad(line number, from 1) holds made malformed (a FLASER line
/// with too few fields).
std::string corrupt_lines(const std::string& log, const std::function<bool(int)>& bad) {
  std::istringstream in(log);
  std::string line, out;
  for (int n = 1; std::getline(in, line); ++n) out += (bad(n) ? std::string("FLASER 181 1.0 2.0") : line) + "\n";
  return out;
}

struct ExeRun {
  int status = -1;  // the exit code, -1 if it did not exit
  std::string out;  // stdout and stderr
};

ExeRun run_exe(const std::string& args) {
  const fs::path exe = splam::test::binary_dir() / "bin" / "splam-offline";
  REQUIRE(fs::exists(exe));
  FILE* pipe = ::popen((exe.string() + " " + args + " 2>&1").c_str(), "r");
  REQUIRE(pipe != nullptr);
  ExeRun r;
  char buf[512];
  while (std::fgets(buf, sizeof buf, pipe) != nullptr) r.out += buf;
  const int st = ::pclose(pipe);
  r.status = WIFEXITED(st) ? WEXITSTATUS(st) : -1;
  return r;
}

std::string slurp(const fs::path& p) {
  std::ifstream f(p, std::ios::binary);
  std::stringstream ss;
  ss << f.rdbuf();
  return ss.str();
}

}  // namespace

TEST_CASE("offline run over a synthetic log writes every run output", "[host][offline]") {
  const fs::path dir = temp_dir("synthetic");
  const fs::path log = dir / "room.clf";
  {
    std::ofstream f(log);
    f << synthetic_log(150, false);
  }
  eval::OfflineOptions opt;
  opt.log = log;
  opt.out_dir = dir / "out";
  eval::OfflineResult res;
  REQUIRE(eval::run_offline(opt, res));
  CHECK_FALSE(res.known_poses);
  CHECK(res.summary.scans == 150);
  CHECK(res.estimate.size() == 150);
  CHECK(res.issues == 0);
  for (const char* f : {"corrected.clf", "trajectory.csv", "map.json", "map.svg", "map.pgm", "map.yaml",
                        "summary.json", "events.log"})
    CHECK(fs::exists(opt.out_dir / f));
  const auto summary = nlohmann::json::parse(slurp(opt.out_dir / "summary.json"));
  CHECK(summary["mode"] == "offline");
  CHECK(summary["scans"] == 150);
  CHECK(summary["duration_s"].get<double>() == Approx(0.2 * 149));
  CHECK(summary["distance_m"].get<double>() > 5.0);
  if (splam::rt::alloc_hook_installed()) CHECK(summary["allocations_after_init"] == 0);
  const auto map = nlohmann::json::parse(slurp(opt.out_dir / "map.json"));
  CHECK(map["format"] == "splam-map/1");

  // trajectory.csv: a header and one row per scan, stamps as written in the log.
  std::ifstream csv(opt.out_dir / "trajectory.csv");
  std::string line;
  int rows = -1;
  std::string second;
  while (std::getline(csv, line)) {
    if (rows == 0) second = line;
    ++rows;
  }
  CHECK(rows == 150);
  CHECK(second.rfind("100.000000,", 0) == 0);

  // corrected.clf: the same log except the FLASER poses, which are the estimates.
  io::CarmenReader in, out;
  REQUIRE(in.open(log));
  REQUIRE(out.open(opt.out_dir / "corrected.clf"));
  io::CarmenRecord a, b;
  std::size_t k = 0;
  while (in.next(a)) {
    REQUIRE(out.next(b));
    REQUIRE(a.kind == b.kind);
    CHECK(a.ipc_timestamp.view() == b.ipc_timestamp.view());
    if (a.kind != io::CarmenKind::kFlaser) {
      CHECK(a.odom.x_m == b.odom.x_m);
      continue;
    }
    CHECK(a.scan.beam_count == b.scan.beam_count);
    CHECK(a.scan.range_m[90] == b.scan.range_m[90]);
    CHECK(b.pose.x_m == Approx(res.estimate[k].pose.x_m).margin(1e-6));
    CHECK(b.odom.th_rad == Approx(res.estimate[k].pose.th_rad).margin(1e-6));
    ++k;
  }
  CHECK(k == 150);
  CHECK_FALSE(out.next(b));
}

TEST_CASE("offline run maps GMapping-corrected logs from their given poses", "[host][offline]") {
  const fs::path dir = temp_dir("known");
  const fs::path log = dir / "room.log";
  {
    std::ofstream f(log);
    f << synthetic_log(60, true);
  }
  CHECK(eval::looks_gmapping_corrected(log));
  eval::OfflineOptions opt;
  opt.log = log;
  opt.out_dir = dir / "out";
  eval::OfflineResult res;
  REQUIRE(eval::run_offline(opt, res));
  CHECK(res.known_poses);
  REQUIRE(res.estimate.size() == 60);
  // The estimate is the given pose (true pose here).
  for (std::size_t k = 0; k < res.estimate.size(); k += 10) {
    CHECK(res.estimate[k].pose.x_m == Approx(-4.0 + 0.04 * static_cast<double>(k)).margin(1e-6));
  }
  const std::string events = slurp(opt.out_dir / "events.log");
  CHECK(events.find("given poses") != std::string::npos);
  const auto summary = nlohmann::json::parse(slurp(opt.out_dir / "summary.json"));
  CHECK(summary["known_poses"] == true);
}

TEST_CASE("offline run reports a missing log clearly", "[host][offline]") {
  eval::OfflineOptions opt;
  opt.log = "/nonexistent/x.clf.gz";
  eval::OfflineResult res;
  CHECK_FALSE(eval::run_offline(opt, res));
  CHECK(res.error.find("/nonexistent/x.clf.gz") != std::string::npos);
}

TEST_CASE("splam-offline over ACES: 100x real time, no allocation per scan, corrected log intact",
          "[host][offline][data]") {
  const fs::path log = splam::test::shared_file_or_skip("carmen/aces.clf.gz");
  const fs::path dir = temp_dir("aces");
  eval::OfflineOptions opt;
  opt.log = log;
  opt.out_dir = dir;
#ifdef SPLAM_SANITIZED
  opt.max_scans = 300;  // Debug + sanitizers: the whole log takes longer than the test timeout
#endif
  eval::OfflineResult res;
  REQUIRE(eval::run_offline(opt, res));
#ifndef SPLAM_SANITIZED
  CHECK(res.summary.scans == 7374);
#endif
  CHECK(res.issues == 0);
  CHECK_FALSE(res.known_poses);
  if (splam::rt::alloc_hook_installed()) CHECK(res.summary.allocations_after_init == 0);
#ifndef SPLAM_SANITIZED
  // On CPU time: two loaded cores slow the wall clock, not the work per scan.
  INFO("real-time factor " << res.realtime_factor << " wall, " << res.realtime_factor_cpu << " cpu");
  CHECK(res.realtime_factor_cpu >= 100.0);
#endif
  // corrected.clf has every FLASER line, the same ranges and stamps.
  io::CarmenReader in, out;
  REQUIRE(in.open(log));
  REQUIRE(out.open(dir / "corrected.clf"));
  io::CarmenRecord a, b;
  std::size_t mismatches = 0, lines = 0;
  while (in.next(a)) {
    if (!out.next(b)) {
      ++mismatches;
      break;
    }
    ++lines;
    if (a.kind != b.kind || a.line_length == 0 || a.ipc_timestamp.ns != b.ipc_timestamp.ns) ++mismatches;
    if (a.kind == io::CarmenKind::kFlaser &&
        (a.scan.beam_count != b.scan.beam_count || a.scan.range_m[7] != b.scan.range_m[7]))
      ++mismatches;
  }
  CHECK(lines == 7374 + 7375);
  CHECK(mismatches == 0);
  CHECK(out.issue_count() == 0);
}

TEST_CASE("splam-offline executable runs and says so for a GMapping-corrected log", "[host][offline][data]") {
  const fs::path log = splam::test::shared_file_or_skip("carmen/gmapping-corrected/fhw-corrected.log.gz");
  const fs::path exe = splam::test::binary_dir() / "bin" / "splam-offline";
  REQUIRE(fs::exists(exe));
  const fs::path dir = temp_dir("fhw");
  const std::string cmd = exe.string() + " --carmen " + log.string() + " --out " + dir.string() + " 2>&1";
  FILE* pipe = ::popen(cmd.c_str(), "r");
  REQUIRE(pipe != nullptr);
  std::string out;
  char buf[512];
  while (std::fgets(buf, sizeof buf, pipe) != nullptr) out += buf;
  CHECK(::pclose(pipe) == 0);
  CHECK(out.find("mapping from the log's given poses") != std::string::npos);
  CHECK(out.find("scans 488") != std::string::npos);
  CHECK(fs::exists(dir / "map.svg"));
}

TEST_CASE("the [carmen] config section sets the log reading and rejects bad values", "[host][offline]") {
  const auto cfg = load_config_string(
      "[carmen]\nbeam_angles = \"even\"\nno_return_threshold_m = 60.0\nlaser_offset_x_m = -0.04\n", "t.toml");
  CHECK(cfg.carmen.angles == io::BeamAngleConvention::kEvenSpread);
  CHECK(cfg.carmen.no_return_threshold_m == 60.0);
  REQUIRE(cfg.carmen.laser_offset_x_m.has_value());
  CHECK(*cfg.carmen.laser_offset_x_m == -0.04);
  const auto defaults = load_config_string("", "empty.toml");
  CHECK(defaults.carmen.angles == io::BeamAngleConvention::kCarmenStep);
  CHECK(defaults.carmen.no_return_threshold_m == 50.0);
  CHECK_FALSE(defaults.carmen.laser_offset_x_m.has_value());  // detected per log
  CHECK(defaults.carmen.max_bad_line_share == 0.05);
  CHECK(load_config_string("[carmen]\nmax_bad_line_share = 0.2\n", "t.toml").carmen.max_bad_line_share == 0.2);
  CHECK_THROWS_AS(load_config_string("[carmen]\nmax_bad_line_share = 1.5\n", "bad.toml"), ConfigError);
  CHECK(load_config(splam::test::source_dir() / "config" / "carmen.toml").carmen.max_bad_line_share == 0.05);
  CHECK_THROWS_AS(load_config_string("[carmen]\nbeam_angles = \"csm\"\n", "bad.toml"), ConfigError);
  CHECK_THROWS_AS(load_config_string("[carmen]\nno_return_m = 50.0\n", "typo.toml"), ConfigError);
}

TEST_CASE("splam-offline refuses a bad config file naming it", "[host][offline]") {
  const fs::path dir = temp_dir("badcfg");
  {
    std::ofstream f(dir / "bad.toml");
    f << "[carmen]\nbeam_angles = 3\n";
    std::ofstream l(dir / "room.clf");
    l << synthetic_log(5, false);
  }
  const fs::path exe = splam::test::binary_dir() / "bin" / "splam-offline";
  REQUIRE(fs::exists(exe));
  const std::string cmd = exe.string() + " --carmen " + (dir / "room.clf").string() + " --out " +
                          (dir / "out").string() + " --config " + (dir / "bad.toml").string() + " 2>&1";
  FILE* pipe = ::popen(cmd.c_str(), "r");
  REQUIRE(pipe != nullptr);
  std::string out;
  char buf[512];
  while (std::fgets(buf, sizeof buf, pipe) != nullptr) out += buf;
  const int status = ::pclose(pipe);
  CHECK(WIFEXITED(status));
  CHECK(WEXITSTATUS(status) == kExitConfig);  // 78
  CHECK(out.find("bad.toml") != std::string::npos);
  CHECK(out.find("beam_angles") != std::string::npos);
  // A config file that is not there: the same.
  const ExeRun missing = run_exe("--carmen " + (dir / "room.clf").string() + " --out " + (dir / "out").string() +
                                 " --config " + (dir / "absent.toml").string());
  CHECK(missing.status == kExitConfig);
  CHECK(missing.out.find("absent.toml") != std::string::npos);
}

TEST_CASE("splam-offline exit codes: usage 64, a missing log 65, an output folder it cannot create 78",
          "[host][offline]") {
  const fs::path dir = temp_dir("exit");
  {
    std::ofstream l(dir / "room.clf");
    l << synthetic_log(5, false);
    std::ofstream f(dir / "a-file");
    f << "not a folder\n";
  }
  const std::string log = (dir / "room.clf").string();
  for (const std::string& args : {std::string("--bogus"), std::string("--out ") + (dir / "out").string(),
                                 "--carmen " + log + " --out " + (dir / "out").string() + " --max-scans x",
                                 "--carmen " + log + " --out"}) {
    INFO(args);
    const ExeRun r = run_exe(args);
    CHECK(r.status == kExitUsage);
  }
  const ExeRun none = run_exe("--carmen " + (dir / "absent.clf").string() + " --out " + (dir / "out").string());
  CHECK(none.status == kExitData);
  CHECK(none.out.find("absent.clf") != std::string::npos);
  const ExeRun garbage_log = [&] {
    std::ofstream g(dir / "garbage.clf");
    g << "# nothing but comments\nNEFF 1 2 3\n";
    g.close();
    return run_exe("--carmen " + (dir / "garbage.clf").string() + " --out " + (dir / "out").string());
  }();
  CHECK(garbage_log.status == kExitData);
  CHECK(garbage_log.out.find("no FLASER or ROBOTLASER1 lines") != std::string::npos);
  const ExeRun out = run_exe("--carmen " + log + " --out " + (dir / "a-file" / "out").string());
  CHECK(out.status == kExitConfig);
  CHECK(out.out.find("a-file") != std::string::npos);
  const ExeRun ok = run_exe("--carmen " + log + " --out " + (dir / "out").string());
  CHECK(ok.status == kExitOk);
  fs::remove_all(dir);
}

TEST_CASE("offline run: a few malformed lines are skipped and counted, more than max_bad_line_share refuse the log",
          "[host][offline]") {
  const fs::path dir = temp_dir("malformed");
  const std::string clean = synthetic_log(300, false);  // a comment, then 600 lines
  {
    std::ofstream f(dir / "few.clf");
    f << corrupt_lines(clean, [](int n) { return n == 40 || n == 301 || n == 500; });  // 0.5 %
    std::ofstream g(dir / "many.clf");
    g << corrupt_lines(clean, [](int n) { return n >= 17 && n % 5 == 2; });  // 20 %, from line 17
  }
  eval::OfflineOptions opt;
  opt.log = dir / "few.clf";
  opt.out_dir = dir / "few";
  eval::OfflineResult res;
  REQUIRE(eval::run_offline(opt, res));
  CHECK(res.issues == 3);
  CHECK(nlohmann::json::parse(slurp(opt.out_dir / "summary.json"))["malformed_lines"] == 3);

  opt.log = dir / "many.clf";
  opt.out_dir = dir / "many";
  REQUIRE_FALSE(eval::run_offline(opt, res));
  CHECK(res.failure == eval::OfflineResult::Failure::kLog);
  INFO(res.error);
  CHECK(res.error.find("37 of 200 lines malformed (18.5 %), more than max_bad_line_share 0.05; first at line 17: ") !=
        std::string::npos);
  // What was written stays readable: events.log with the malformed lines and the refusal.
  const std::string events = slurp(opt.out_dir / "events.log");
  CHECK(events.find("malformed line: ") != std::string::npos);
  CHECK(events.find("refused: " + res.error) != std::string::npos);
  CHECK_FALSE(fs::exists(opt.out_dir / "summary.json"));

  // The executable exits 65 with the message; a [carmen] max_bad_line_share of 0.25 lets it through.
  const ExeRun r = run_exe("--carmen " + (dir / "many.clf").string() + " --out " + (dir / "exe").string());
  CHECK(r.status == kExitData);
  CHECK(r.out.find("splam-offline: " + (dir / "many.clf").string() + ": 37 of 200 lines malformed (18.5 %)") !=
        std::string::npos);
  CHECK(slurp(dir / "exe" / "events.log").find("refused: ") != std::string::npos);
  {
    std::ofstream c(dir / "lax.toml");
    c << "[carmen]\nmax_bad_line_share = 0.25\n";
  }
  const ExeRun lax = run_exe("--carmen " + (dir / "many.clf").string() + " --out " + (dir / "lax").string() +
                             " --config " + (dir / "lax.toml").string());
  CHECK(lax.status == kExitOk);
  CHECK(lax.out.find("malformed lines skipped: 117") != std::string::npos);
  fs::remove_all(dir);
}
