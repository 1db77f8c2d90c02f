// The runs folder keeps the newest runs within its size: oldest first out, never the current run.
#include <catch2/catch.hpp>

#include <unistd.h>

#include <chrono>
#include <filesystem>
#include <fstream>
#include <string>

#include "firmware_host/config/config.hpp"
#include "firmware_host/io/run_store.hpp"

namespace fs = std::filesystem;
using namespace splam::host;

namespace {

void make_run(const fs::path& dir, std::size_t bytes, int age_s) {
  fs::create_directories(dir);
  std::ofstream(dir / "trajectory.csv") << std::string(bytes, 'x');
  fs::last_write_time(dir, fs::file_time_type::clock::now() - std::chrono::seconds(age_s));
}

}  // namespace

TEST_CASE("run store: the oldest runs and recordings go first until the folder fits, never the current run", "[host]") {
  const fs::path root = fs::temp_directory_path() / ("splam-runs-" + std::to_string(::getpid()));
  fs::remove_all(root);
  make_run(root / "run-a", 4000, 400);  // oldest
  make_run(root / "run-b", 4000, 300);
  {
    std::ofstream(root / "old.splamrec") << std::string(4000, 'r');
    fs::last_write_time(root / "old.splamrec", fs::file_time_type::clock::now() - std::chrono::seconds(200));
  }
  make_run(root / "run-c", 4000, 100);
  make_run(root / "current", 4000, 500);  // older than all, but the run being made
  std::vector<std::string> errors;
  const auto deleted = io::prune_runs(root, 12000, root / "current", &errors);
  CHECK(errors.empty());
  REQUIRE(deleted.size() == 2);
  CHECK(deleted[0].filename() == "run-a");
  CHECK(deleted[1].filename() == "run-b");
  CHECK(fs::exists(root / "current"));
  CHECK(fs::exists(root / "old.splamrec"));
  CHECK(fs::exists(root / "run-c"));
  // Within its size: nothing more goes.
  CHECK(io::prune_runs(root, 12000, root / "current").empty());
  // Even with room for nothing, the current run stays.
  io::prune_runs(root, 0, root / "current");
  CHECK(fs::exists(root / "current"));
  CHECK_FALSE(fs::exists(root / "run-c"));
  fs::remove_all(root);
}

TEST_CASE("run store: [output] sets the runs folder and its size, the default follows systemd's StateDirectory", "[host]") {
  const SplamConfig c = load_config_string("[output]\nruns_dir = \"/data/runs\"\nkeep_mib = 100\n", "t.toml");
  CHECK(c.output.runs_dir == "/data/runs");
  CHECK(c.output.keep_mib == 100);
  CHECK(io::runs_folder(c.output) == fs::path("/data/runs"));
  ::setenv("STATE_DIRECTORY", "/var/lib/splamd", 1);
  CHECK(io::runs_folder(io::OutputConfig{}) == fs::path("/var/lib/splamd/runs"));
  ::unsetenv("STATE_DIRECTORY");
  CHECK_THROWS_WITH(load_config_string("[output]\nkeep_mib = -1\n", "t.toml"), Catch::Contains("keep_mib"));
}
