#include <catch2/catch.hpp>
#include <filesystem>
#include <string>

#include "firmware_host/config/config.hpp"
#include "firmware_host/config/toml_reader.hpp"

using splam::host::ConfigError;
using splam::host::load_config;
using splam::host::load_config_string;
using splam::host::TableReader;

namespace {
// The message of the ConfigError that load_config_string throws for text.
std::string error_of(const std::string& text, const std::string& name = "t.toml") {
  try {
    load_config_string(text, name);
  } catch (const ConfigError& e) {
    return e.what();
  }
  return "";
}
}  // namespace

TEST_CASE("config: every shipped config loads", "[host]") {
  const std::filesystem::path dir = std::filesystem::path(SPLAM_SOURCE_DIR) / "config";
  int n = 0;
  for (const auto& entry : std::filesystem::directory_iterator(dir)) {
    if (entry.path().extension() != ".toml") continue;
    INFO(entry.path());
    CHECK_NOTHROW(load_config(entry.path()));
    ++n;
  }
  CHECK(n >= 2);
}

TEST_CASE("config: the robot and sim configs say what they should", "[host]") {
  const std::filesystem::path dir = std::filesystem::path(SPLAM_SOURCE_DIR) / "config";
  const auto robot = load_config(dir / "splamd.toml");
  CHECK(robot.rt.lock_memory);
  CHECK(robot.rt.control.priority > robot.rt.localization.priority);
  CHECK(robot.rt.planner.priority == 0);
  CHECK(robot.serial.arcos.path == "/dev/p3dx");  // the udev links of systemd/
  CHECK(robot.serial.scip.path == "/dev/urg");
  CHECK(robot.serial.arcos.baud == 9600);
  const auto sim = load_config(dir / "sim.toml");
  CHECK_FALSE(sim.rt.lock_memory);
  CHECK(sim.rt.control.priority == 0);
  CHECK(sim.serial.scip.path == "/tmp/splamd-sim/urg");
}

TEST_CASE("config: the copy beside the executables loads too", "[host]") {
  const std::filesystem::path copy =
      std::filesystem::path(SPLAM_BINARY_DIR) / "share/splamd/config/splamd.toml";
  if (!std::filesystem::exists(copy)) {
    WARN("no build-tree copy of config/ at " << copy.string());
    return;
  }
  CHECK_NOTHROW(load_config(copy));
}

TEST_CASE("config: empty text gives every default", "[host]") {
  const auto c = load_config_string("", "empty.toml");
  const splam::host::SplamConfig d;
  CHECK(c.rt.control.priority == d.rt.control.priority);
  CHECK(c.serial.scip.path == d.serial.scip.path);
  CHECK(c.log.level == d.log.level);
}

TEST_CASE("config: values are read into the structs", "[host]") {
  const auto c = load_config_string(
      "[log]\nlevel = \"debug\"\nring_capacity = 1024\n"
      "[rt]\nlock_memory = false\n[rt.threads.scip]\npriority = 42\ncpu = 1\n"
      "[serial.arcos]\npath = \"/dev/p3dx\"\nbaud = 38400\n",
      "v.toml");
  CHECK(c.log.level == "debug");
  CHECK(c.log.ring_capacity == 1024);
  CHECK_FALSE(c.rt.lock_memory);
  CHECK(c.rt.scip.priority == 42);
  CHECK(c.rt.scip.cpu == 1);
  CHECK(c.serial.arcos.path == "/dev/p3dx");
  CHECK(c.serial.arcos.baud == 38400);
}

TEST_CASE("config: an unknown key names file, line and key", "[host]") {
  const std::string e = error_of("[rt]\nlock_memory = true\n\nlock_memroy = false\n", "robot.toml");
  CHECK(e == "robot.toml:4: unknown key 'rt.lock_memroy'");
}

TEST_CASE("config: unknown keys are found at any depth, every one is listed", "[host]") {
  const std::string e = error_of(
      "[serial.arcos]\npath = \"/dev/x\"\nspeed = 9600\n[rt.threads.vision]\npriority = 3\n"
      "[nonsense]\na = 1\n");
  CHECK(e.find("t.toml:3: unknown key 'serial.arcos.speed'") != std::string::npos);
  CHECK(e.find("t.toml:4: unknown key 'rt.threads.vision'") != std::string::npos);
  CHECK(e.find("t.toml:6: unknown key 'nonsense'") != std::string::npos);
}

TEST_CASE("config: a wrong type names file, line, key and both types", "[host]") {
  CHECK(error_of("[rt]\nlock_memory = \"yes\"\n") ==
        "t.toml:2: key 'rt.lock_memory': expected a boolean (true/false), got a string");
  CHECK(error_of("[serial.scip]\nbaud = 115200.0\n") ==
        "t.toml:2: key 'serial.scip.baud': expected an integer, got a float");
  CHECK(error_of("[serial]\narcos = 3\n") == "t.toml:2: key 'serial.arcos': expected a table, got an integer");
}

TEST_CASE("config: an out-of-range value names file, line, key, range and value", "[host]") {
  CHECK(error_of("\n[rt.threads.control]\npriority = 120\n") ==
        "t.toml:3: key 'rt.threads.control.priority': must be in [0, 99], got 120");
  CHECK(error_of("[serial.arcos]\nbaud = 12345\n").find(
            "t.toml:2: key 'serial.arcos.baud': must be a standard rate") == 0);
  CHECK(error_of("[log]\nring_capacity = 1000\n") ==
        "t.toml:2: key 'log.ring_capacity': must be a power of two, got 1000");
  CHECK(error_of("[log]\nlevel = \"loud\"\n") ==
        "t.toml:2: key 'log.level': must be one of trace, debug, info, warn, error, critical, off, got 'loud'");
  CHECK(error_of("[serial.scip]\npath = \"\"\n") == "t.toml:2: key 'serial.scip.path': must not be empty");
}

TEST_CASE("config: a TOML syntax error names file, line and column", "[host]") {
  const std::string e = error_of("[rt]\nlock_memory = tru\n");
  CHECK(e.rfind("t.toml:2:", 0) == 0);
  CHECK(e.find("TOML syntax error") != std::string::npos);
}

TEST_CASE("config: a missing file is an error naming it", "[host]") {
  try {
    load_config("/nonexistent/dir/splamd.toml");
    FAIL("no error");
  } catch (const ConfigError& e) {
    CHECK(std::string(e.what()).find("/nonexistent/dir/splamd.toml") != std::string::npos);
  }
}

TEST_CASE("toml reader: numbers, arrays, choices, seeds and the error fields", "[host]") {
  const toml::table doc = toml::parse(
      std::string_view("[sec]\nratio = 2\nsigma_m = 0.5\nweights = [1, 2.5]\nseed = 77\nbad = [1, \"x\"]\n"
      "far = [1, 50]\n"), std::string_view("r.toml"));
  TableReader root(doc, "r.toml", "");
  TableReader sec = root.sub("sec");
  double ratio = 0, sigma = 0, untouched = 9.0;
  sec.get("ratio", ratio, 0, 10);  // an integer is a valid double
  sec.get("sigma_m", sigma, 0, 1);
  sec.get("absent_m", untouched, 0, 10);
  CHECK(ratio == 2.0);
  CHECK(sigma == 0.5);
  CHECK(untouched == 9.0);
  std::vector<double> w;
  sec.get("weights", w, 0, 10, 2, 2);
  CHECK(w == std::vector<double>{1.0, 2.5});
  std::uint64_t seed = 0;
  sec.get("seed", seed);
  CHECK(seed == 77);
  std::vector<double> bad;
  try {
    sec.get("bad", bad, 0, 10);
    FAIL("no error");
  } catch (const ConfigError& e) {
    CHECK(std::string(e.what()) == "r.toml:6: key 'sec.bad[1]': expected a number, got a string");
    CHECK(e.file() == "r.toml");
    CHECK(e.line() == 6);
  }
  try {
    sec.get("far", bad, 0, 10);
    FAIL("no error");
  } catch (const ConfigError& e) {
    CHECK(e.key() == "sec.far[1]");
  }
  CHECK_THROWS_WITH(sec.fail("sigma_m", "must be < ratio"), "r.toml:3: key 'sec.sigma_m': must be < ratio");
  root.finish();  // every key was read: no error
}
