#include "firmware_host/io/run_store.hpp"

#include <unistd.h>

#include <algorithm>
#include <cstdlib>
#include <system_error>

namespace splam::host::io {

namespace fs = std::filesystem;

fs::path runs_folder(const OutputConfig& c) {
  if (!c.runs_dir.empty()) return c.runs_dir;
  const char* state = std::getenv("STATE_DIRECTORY");  // systemd's StateDirectory=
  if (state != nullptr && *state != '\0') return fs::path(state) / "runs";
  if (::geteuid() == 0) return "/var/lib/splamd/runs";
  const char* home = std::getenv("HOME");
  return fs::path(home != nullptr ? home : "/tmp") / ".local/state/splamd/runs";
}

namespace {

std::uint64_t size_of(const fs::path& p) {
  std::error_code ec;
  if (fs::is_regular_file(p, ec)) return fs::file_size(p, ec);
  std::uint64_t n = 0;
  for (auto it = fs::recursive_directory_iterator(p, fs::directory_options::skip_permission_denied, ec);
       !ec && it != fs::recursive_directory_iterator(); it.increment(ec)) {
    std::error_code e2;
    if (it->is_regular_file(e2)) n += it->file_size(e2);
  }
  return n;
}

}  // namespace

std::vector<fs::path> prune_runs(const fs::path& folder, std::uint64_t keep_bytes, const fs::path& keep,
                                 std::vector<std::string>* errors) {
  struct Entry {
    fs::path path;
    fs::file_time_type mtime;
    std::uint64_t bytes = 0;
  };
  std::vector<Entry> entries;
  std::error_code ec;
  std::uint64_t total = 0;
  const fs::path keep_abs = fs::weakly_canonical(keep, ec);
  for (const auto& e : fs::directory_iterator(folder, ec)) {
    std::error_code e2;
    Entry x{e.path(), e.last_write_time(e2), size_of(e.path())};
    total += x.bytes;
    if (fs::weakly_canonical(e.path(), e2) == keep_abs) continue;  // the run being made stays
    entries.push_back(std::move(x));
  }
  std::sort(entries.begin(), entries.end(), [](const Entry& a, const Entry& b) { return a.mtime < b.mtime; });
  std::vector<fs::path> deleted;
  for (const Entry& e : entries) {
    if (total <= keep_bytes) break;
    std::error_code e2;
    fs::remove_all(e.path, e2);
    if (e2) {
      if (errors) errors->push_back(e.path.string() + ": " + e2.message());
      continue;
    }
    total -= std::min(total, e.bytes);
    deleted.push_back(e.path);
  }
  return deleted;
}

}  // namespace splam::host::io
