// The exit codes of the executables whose own tests live elsewhere (the emulators p3dx-sim,
// robot-sim and urg-sim, and splam-devices): firmware_host/common/exit_codes.hpp's table, a
// usage error and a bad input file each, plus the pty link an emulator cannot make.
#include <catch2/catch.hpp>
#include <sys/wait.h>
#include <unistd.h>

#include <cstdlib>
#include <filesystem>
#include <fstream>
#include <iterator>
#include <string>

#include "firmware_host/common/exit_codes.hpp"
#include "tests/support/shared_data.hpp"

namespace fs = std::filesystem;
using namespace splam::host;

namespace {

struct Tool {
  fs::path dir;
  explicit Tool(const std::string& name)
      : dir(fs::temp_directory_path() / ("splam_test_tool_exit_" + name + "_" + std::to_string(::getpid()))) {
    fs::create_directories(dir);
    std::ofstream(dir / "broken.json") << "{\"walls\": [";
    std::ofstream(dir / "a-file") << "not a folder\n";  // a link below it cannot be made
  }
  ~Tool() { fs::remove_all(dir); }
  /// The tool's exit code (-1 if it did not exit by itself within 20 s); its output in dir/log.txt.
  int run(const std::string& exe, const std::string& args) const {
    const fs::path bin = splam::test::binary_dir() / "bin" / exe;
    REQUIRE(fs::exists(bin));
    const std::string cmd =
        "timeout 20 " + bin.string() + " " + args + " < /dev/null > " + (dir / "log.txt").string() + " 2>&1";
    const int st = std::system(cmd.c_str());
    const int code = WIFEXITED(st) ? WEXITSTATUS(st) : -1;
    return code == 124 ? -1 : code;  // timeout's own code: it had to be killed
  }
  std::string log() const {
    std::ifstream in(dir / "log.txt", std::ios::binary);
    return std::string(std::istreambuf_iterator<char>(in), std::istreambuf_iterator<char>());
  }
};

}  // namespace

TEST_CASE("p3dx-sim exit codes: usage 64, a bad world 65, a link it cannot make 70", "[host][tools]") {
  const Tool t("p3dx");
  CHECK(t.run("p3dx-sim", "--bogus") == kExitUsage);
  CHECK(t.run("p3dx-sim", "--baud 1234") == kExitUsage);
  CHECK(t.run("p3dx-sim", "--world " + (t.dir / "broken.json").string()) == kExitData);
  CHECK(t.log().find("broken.json") != std::string::npos);
  CHECK(t.run("p3dx-sim", "--world /nonexistent/w.json") == kExitData);
  CHECK(t.run("p3dx-sim", "--link " + (t.dir / "a-file" / "p3dx").string()) == kExitInternal);
  CHECK(t.log().find("a-file") != std::string::npos);
}

TEST_CASE("robot-sim exit codes: usage 64, a bad world 65, a link it cannot make 70", "[host][tools]") {
  const Tool t("robot");
  CHECK(t.run("robot-sim", "--bogus") == kExitUsage);
  CHECK(t.run("robot-sim", "--subclass box") == kExitUsage);
  CHECK(t.run("robot-sim", "--world " + (t.dir / "broken.json").string()) == kExitData);
  CHECK(t.log().find("broken.json") != std::string::npos);
  CHECK(t.run("robot-sim", "--link-arcos " + (t.dir / "a-file" / "p3dx").string()) == kExitInternal);
  CHECK(t.run("robot-sim", "--link-scip " + (t.dir / "a-file" / "urg").string()) == kExitInternal);
}

TEST_CASE("urg-sim exit codes: usage 64, a bad world 65", "[host][tools]") {
  const Tool t("urg");
  CHECK(t.run("urg-sim", "--bogus") == kExitUsage);
  CHECK(t.run("urg-sim", "--pose 1,2") == kExitUsage);
  CHECK(t.run("urg-sim", "--world " + (t.dir / "broken.json").string()) == kExitData);
  CHECK(t.log().find("broken.json") != std::string::npos);
  CHECK(t.run("urg-sim", "--world /nonexistent/w.json") == kExitData);
}

TEST_CASE("splam-devices exit codes: usage 64, a node without a serial 69, no device 0", "[host][tools]") {
  const Tool t("devices");
  CHECK(t.run("splam-devices", "--bogus") == kExitUsage);
  CHECK(t.run("splam-devices", "--probe") == kExitUsage);
  CHECK(t.run("splam-devices", "--serial-only --probe /nonexistent/ttyACM0") == kExitDevice);
  CHECK(t.log().find("/nonexistent/ttyACM0") != std::string::npos);
  fs::create_directories(t.dir / "sysfs");
  CHECK(t.run("splam-devices", "--no-libusb --sysfs " + (t.dir / "sysfs").string() + " --dev " + t.dir.string()) ==
        kExitOk);
  CHECK(t.log().find("no Hokuyo URG attached") != std::string::npos);
}
