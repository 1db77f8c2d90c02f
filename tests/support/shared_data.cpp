#include "tests/support/shared_data.hpp"

#include <cstdio>
#include <cstdlib>

namespace splam::test {

void skip_test(const std::string& why) {
  std::fprintf(stdout, "SKIPPED: %s\n", why.c_str());
  std::fflush(stdout);
  std::fflush(stderr);
  std::_Exit(kSkipExitCode);
}

std::filesystem::path source_dir() { return SPLAM_SOURCE_DIR; }
std::filesystem::path binary_dir() { return SPLAM_BINARY_DIR; }

std::filesystem::path shared_data_or_skip() {
  const char* env = std::getenv("SPLAM_SHARED_DATA");
  std::filesystem::path dir = env && *env ? std::filesystem::path(env) : source_dir() / ".." / "shared" / "data";
  if (!std::filesystem::is_directory(dir)) {
    skip_test("shared data not found at " + dir.string() + " (set SPLAM_SHARED_DATA)");
  }
  return dir;
}

std::filesystem::path shared_file_or_skip(const std::string& relative) {
  const auto path = shared_data_or_skip() / relative;
  if (!std::filesystem::exists(path)) skip_test("shared data file not found: " + path.string());
  return path;
}

}  // namespace splam::test
