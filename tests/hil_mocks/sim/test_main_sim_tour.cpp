// The sim-tour executable: a run stopped early still writes its outputs (the map of that moment),
// the scan log and summary carry the figures the README's analyses read, and a bad value of an
// option is refused with the value named. Exit codes: firmware_host/common/exit_codes.hpp, and 1
// for a run that ended, its outputs written, without finishing.
#include <catch2/catch.hpp>
#include <sys/wait.h>
#include <unistd.h>

#include <cstdio>
#include <filesystem>
#include <fstream>
#include <nlohmann/json.hpp>
#include <string>

#include "firmware_host/common/exit_codes.hpp"
#include "tests/support/shared_data.hpp"

namespace fs = std::filesystem;

namespace {

struct Run {
  int status = -1;
  std::string out;
};

Run run(const std::string& args) {
  const fs::path exe = splam::test::binary_dir() / "bin" / "sim-tour";
  REQUIRE(fs::exists(exe));
  FILE* pipe = ::popen((exe.string() + " " + args + " 2>&1").c_str(), "r");
  REQUIRE(pipe != nullptr);
  Run r;
  char buf[512];
  while (std::fgets(buf, sizeof buf, pipe) != nullptr) r.out += buf;
  const int st = ::pclose(pipe);
  r.status = WIFEXITED(st) ? WEXITSTATUS(st) : -1;
  return r;
}

fs::path temp_dir(const std::string& name) {
  const fs::path dir = fs::temp_directory_path() / ("splam_test_sim_tour_" + std::to_string(::getpid())) / name;
  fs::remove_all(dir);
  fs::create_directories(dir);
  return dir;
}

}  // namespace

TEST_CASE("sim-tour --stop-at writes the outputs of that moment, with the aligned ATE and the scan log", "[sim]") {
  const fs::path dir = temp_dir("stop");
  const Run r = run("--tour corridors-tour --out " + (dir / "out").string() + " --stop-at 3 --scan-log " +
                    (dir / "scans.csv").string());
  // The tour is not finished: a result, not an error (1, outside the table's 64..78), said by the
  // exit code and by summary.json; every output still written.
  CHECK(r.status == 1);
  CHECK(r.out.find("ate_aligned_rmse_m") != std::string::npos);
  REQUIRE(fs::exists(dir / "out" / "summary.json"));
  CHECK(fs::exists(dir / "out" / "map.json"));
  std::ifstream sf(dir / "out" / "summary.json");
  const nlohmann::json summary = nlohmann::json::parse(sf);
  const std::string text = summary.dump();
  CHECK(text.find("ate_aligned_rmse_m") != std::string::npos);
  CHECK(summary["tour_finished"] == false);
  CHECK(summary["collisions"] == 0);
  std::ifstream lf(dir / "scans.csv");
  std::string header, line;
  std::getline(lf, header);
  CHECK(header.find("rot_per_m") != std::string::npos);
  CHECK(header.find("merged") != std::string::npos);
  int lines = 0;
  while (std::getline(lf, line)) ++lines;
  // 3 s of a 10 Hz laser.
  CHECK(lines >= 25);
  CHECK(lines <= 32);
  fs::remove_all(dir);
}

TEST_CASE("sim-tour refuses a --stop-at that is not a positive number, naming it", "[sim]") {
  for (const std::string v : {"abc", "0", "-2", "3s"}) {
    const Run r = run("--tour corridors-tour --out /nonexistent/never --stop-at " + v);
    CHECK(r.status == splam::host::kExitUsage);
    CHECK(r.out.find("--stop-at") != std::string::npos);
    CHECK(r.out.find("'" + v + "'") != std::string::npos);
  }
}

TEST_CASE("sim-tour exit codes: usage 64, a malformed tour or world file 65, a bad config or output 78", "[sim]") {
  const fs::path dir = temp_dir("exit");
  for (const std::string args : {"--bogus", "--tour corridors-tour", "--explore", "--explore --out x --explorer astar",
                                 "--tour corridors-tour --out x --seed -1"}) {
    INFO(args);
    const Run r = run(args);
    CHECK(r.status == splam::host::kExitUsage);
  }
  {
    std::ofstream t(dir / "broken-tour.json");
    t << "{\"world\": \"corridors\", \"waypoints\": [[0, 0]";
    std::ofstream w(dir / "broken-world.json");
    w << "{\"walls\": 3}";
    std::ofstream c(dir / "bad.toml");
    c << "[carmen]\nbeam_angles = 3\n";
    std::ofstream f(dir / "a-file");
    f << "not a folder\n";
  }
  const Run tour = run("--tour " + (dir / "broken-tour.json").string() + " --out " + (dir / "out").string());
  CHECK(tour.status == splam::host::kExitData);
  CHECK(tour.out.find("broken-tour.json") != std::string::npos);
  const Run world = run("--explore --world " + (dir / "broken-world.json").string() + " --out " + (dir / "out").string());
  CHECK(world.status == splam::host::kExitData);
  CHECK(world.out.find("broken-world.json") != std::string::npos);
  const Run config = run("--tour corridors-tour --config " + (dir / "bad.toml").string() + " --out " + (dir / "out").string());
  CHECK(config.status == splam::host::kExitConfig);
  CHECK(config.out.find("bad.toml") != std::string::npos);
  const Run absent = run("--tour corridors-tour --config " + (dir / "absent.toml").string() + " --out " + (dir / "out").string());
  CHECK(absent.status == splam::host::kExitConfig);
  const Run out = run("--tour corridors-tour --stop-at 0.5 --out " + (dir / "a-file" / "out").string());
  CHECK(out.status == splam::host::kExitConfig);
  CHECK(out.out.find("a-file") != std::string::npos);
  fs::remove_all(dir);
}
