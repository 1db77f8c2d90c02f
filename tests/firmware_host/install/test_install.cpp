// `cmake --install` of this build tree into a scratch prefix: the tree a system install gets
// (cmake/packaging.cmake), and the installed splamd runs from there.
#include <catch2/catch.hpp>

#include <sys/wait.h>
#include <unistd.h>

#include <cstdio>
#include <cstdlib>
#include <filesystem>
#include <fstream>
#include <regex>
#include <sstream>
#include <string>

#include "tests/support/shared_data.hpp"

namespace fs = std::filesystem;

namespace {

struct RunResult {
  int exit_code = -1;  // -1: did not exit normally
  std::string output;  // stdout and stderr together
};

std::string shell_quote(const std::string& s) {
  std::string q = "'";
  for (const char c : s) {
    if (c == '\'') q += "'\\''";
    else q += c;
  }
  return q + "'";
}

RunResult run(const std::string& command) {
  RunResult r;
  FILE* p = ::popen((command + " 2>&1").c_str(), "r");
  if (p == nullptr) return r;
  char buf[4096];
  std::size_t n;
  while ((n = std::fread(buf, 1, sizeof(buf), p)) > 0) r.output.append(buf, n);
  const int status = ::pclose(p);
  if (status != -1 && WIFEXITED(status)) r.exit_code = WEXITSTATUS(status);
  return r;
}

std::string read_file(const fs::path& p) {
  std::ifstream in(p, std::ios::binary);
  std::ostringstream ss;
  ss << in.rdbuf();
  return ss.str();
}

// The cmake that configured the build tree (CMakeCache.txt), else the one on PATH.
std::string cmake_command(const fs::path& build) {
  std::ifstream cache(build / "CMakeCache.txt");
  std::string line;
  const std::string key = "CMAKE_COMMAND:INTERNAL=";
  while (std::getline(cache, line)) {
    if (line.rfind(key, 0) == 0) return line.substr(key.size());
  }
  return "cmake";
}

bool on_path(const std::string& tool) { return run("command -v " + tool + " >/dev/null").exit_code == 0; }

// A configure_file() name left unreplaced (@VAR@).
bool has_placeholder(const std::string& text) {
  static const std::regex placeholder("@[A-Za-z_][A-Za-z0-9_]*@");
  return std::regex_search(text, placeholder);
}

// A scratch directory removed at the end of the test.
struct ScratchDir {
  fs::path path;
  ScratchDir() {
    char tmpl[] = "/tmp/splamd-install-XXXXXX";
    REQUIRE(::mkdtemp(tmpl) != nullptr);
    path = tmpl;
  }
  ~ScratchDir() {
    std::error_code ec;
    fs::remove_all(path, ec);
  }
};

}  // namespace

TEST_CASE("install: cmake --install gives a runnable tree with unit, rules, sysusers and /etc config",
          "[host][install]") {
  const fs::path build = splam::test::binary_dir();
  const fs::path source = splam::test::source_dir();
  ScratchDir scratch;
  const fs::path prefix = scratch.path;
  // What a developer's shell may carry must not redirect the install or the config look-up.
  ::unsetenv("DESTDIR");
  ::unsetenv("SPLAM_CONFIG_DIR");

  const std::string install_cmd = shell_quote(cmake_command(build)) + " --install " + shell_quote(build.string()) +
                                  " --prefix " + shell_quote(prefix.string());
  const RunResult install = run(install_cmd);
  INFO(install_cmd << "\n" << install.output);
  REQUIRE(install.exit_code == 0);

  // Executables and the configs they find from their own place (<exe>/../share/splamd/config).
  const fs::path splamd = prefix / "bin" / "splamd";
  REQUIRE(fs::is_regular_file(splamd));
  CHECK(::access(splamd.c_str(), X_OK) == 0);
  CHECK(fs::is_regular_file(prefix / "bin" / "splam-devices"));
  CHECK(fs::is_regular_file(prefix / "share" / "splamd" / "config" / "splamd.toml"));

  // The editable config: <prefix>/etc for a prefix other than /usr, the shipped text.
  const fs::path config = prefix / "etc" / "splamd" / "splamd.toml";
  REQUIRE(fs::is_regular_file(config));
  CHECK(read_file(config) == read_file(source / "config" / "splamd.toml"));

  // The unit, configured for this prefix.
  const fs::path unit = prefix / "lib" / "systemd" / "system" / "splamd.service";
  REQUIRE(fs::is_regular_file(unit));
  const std::string unit_text = read_file(unit);
  CHECK_FALSE(has_placeholder(unit_text));
  CHECK(unit_text.find("\nExecStart=" + splamd.string() + " --config " + config.string() + "\n") != std::string::npos);
  CHECK(unit_text.find("\nType=notify\n") != std::string::npos);
  CHECK(unit_text.find("\nWatchdogSec=5s\n") != std::string::npos);
  CHECK(unit_text.find("\nRestartPreventExitStatus=64 78 69\n") != std::string::npos);
  CHECK(unit_text.find("\nUser=splamd\n") != std::string::npos);

  // The udev rules, configured for this prefix.
  const fs::path rules = prefix / "lib" / "udev" / "rules.d";
  const std::string hokuyo = read_file(rules / "99-splamd-hokuyo.rules");
  const std::string p3dx = read_file(rules / "99-splamd-p3dx.rules");
  REQUIRE_FALSE(hokuyo.empty());
  REQUIRE_FALSE(p3dx.empty());
  CHECK_FALSE(has_placeholder(hokuyo));
  CHECK_FALSE(has_placeholder(p3dx));
  CHECK(hokuyo.find("PROGRAM=\"" + (prefix / "bin" / "splam-devices").string() + " --serial-only") != std::string::npos);
  CHECK(hokuyo.find("SYMLINK+=\"urg\"") != std::string::npos);
  CHECK(p3dx.find("SYMLINK+=\"p3dx\"") != std::string::npos);
  CHECK(p3dx.find("GROUP=\"dialout\"") != std::string::npos);

  // The system user.
  const std::string sysusers = read_file(prefix / "lib" / "sysusers.d" / "splamd.conf");
  CHECK(std::regex_search(sysusers, std::regex("(^|\n)u splamd ")));
  CHECK(sysusers.find("\nm splamd dialout\n") != std::string::npos);
  CHECK(sysusers.find("\nm splamd plugdev\n") != std::string::npos);
  CHECK(fs::is_regular_file(prefix / "share" / "splamd" / "systemd" / "splamd-tcp-arcos.conf"));

  // The installed daemon runs and loads the installed config.
  const RunResult version = run(shell_quote(splamd.string()) + " --version");
  INFO(version.output);
  CHECK(version.exit_code == 0);
  CHECK(version.output.find(std::string("splamd ") + SPLAMD_VERSION) != std::string::npos);
  const RunResult check = run(shell_quote(splamd.string()) + " --check-config " + shell_quote(config.string()));
  INFO(check.output);
  CHECK(check.exit_code == 0);

  // The sandbox's exposure as systemd rates it (0 = locked down, 10 = fully exposed).
  if (on_path("systemd-analyze")) {
    const RunResult security = run("systemd-analyze security --offline=yes " + shell_quote(unit.string()));
    INFO(security.output);
    CHECK(security.exit_code == 0);
    std::smatch m;
    const bool found = std::regex_search(security.output, m, std::regex(R"(Overall exposure level for [^:]*: ([0-9]+(\.[0-9]+)?))"));
    REQUIRE(found);
    const double score = std::stod(m[1].str());
    INFO("exposure " << score);
    CHECK(score <= 2.0);
  } else {
    WARN("systemd-analyze not found: the unit's security exposure was not checked (apt-get install systemd)");
  }

  // Installing again onto an edited config keeps the operator's file and puts the shipped one beside it.
  {
    std::ofstream edit(config, std::ios::app);
    edit << "# edited by the operator\n";
  }
  const std::string edited = read_file(config);
  const RunResult again = run(install_cmd);
  INFO(again.output);
  REQUIRE(again.exit_code == 0);
  CHECK(read_file(config) == edited);
  CHECK(read_file(config.string() + ".new") == read_file(source / "config" / "splamd.toml"));
}
