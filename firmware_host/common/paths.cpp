#include "firmware_host/common/paths.hpp"

#include <cstdlib>
#include <system_error>

namespace splam::host {

std::filesystem::path executable_dir() {
  std::error_code ec;
  const auto exe = std::filesystem::read_symlink("/proc/self/exe", ec);
  if (ec) return std::filesystem::current_path();
  return exe.parent_path();
}

std::filesystem::path config_dir() {
  if (const char* env = std::getenv("SPLAM_CONFIG_DIR"); env && *env) return env;
  return (executable_dir() / ".." / "share" / "splamd" / "config").lexically_normal();
}

std::filesystem::path config_path(const std::filesystem::path& relative) { return config_dir() / relative; }

}  // namespace splam::host
