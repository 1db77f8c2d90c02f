#pragma once
// Where the daemon's runs go when no --out is given, and the size they may take: a new folder per
// run under the runs folder; the oldest runs and recordings are deleted once the folder holds more
// than the configured size ([output] keep_mib), never the run being made.
#include <cstdint>
#include <filesystem>
#include <string>
#include <vector>

namespace splam::host::io {

/// [output] of the config.
struct OutputConfig {
  std::string runs_dir;          // "": $STATE_DIRECTORY/runs, /var/lib/splamd/runs as root, else ~/.local/state/splamd/runs
  std::uint64_t keep_mib = 4096;  // 0: keep everything
};

/// The runs folder for a config (its runs_dir, or the default above).
std::filesystem::path runs_folder(const OutputConfig& c);

/// Deletes the oldest entries of `folder` (run folders and recording files, oldest by modification
/// time first) until what is left takes at most keep_bytes, never `keep` itself. Returns what was
/// deleted. Errors on single entries are skipped (reported in `errors`), never thrown.
std::vector<std::filesystem::path> prune_runs(const std::filesystem::path& folder, std::uint64_t keep_bytes,
                                              const std::filesystem::path& keep, std::vector<std::string>* errors = nullptr);

}  // namespace splam::host::io
