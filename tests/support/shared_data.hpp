#pragma once
// Tests that read ../shared/data find it through SPLAM_SHARED_DATA (default: ../shared/data beside
// the project). Where it is absent they skip: the process prints why and exits with 77, which
// ctest reports as skipped (SKIP_RETURN_CODE; Catch2 2.13 has no SKIP).
#include <filesystem>
#include <string>

namespace splam::test {

inline constexpr int kSkipExitCode = 77;

/// The shared data folder, or exits 77 (skip) naming what is missing.
std::filesystem::path shared_data_or_skip();
/// A file below the shared data folder, or exits 77 (skip) naming it.
std::filesystem::path shared_file_or_skip(const std::string& relative);
/// Skips the running test case with a reason.
[[noreturn]] void skip_test(const std::string& why);

/// The project's source folder and build folder (for config/ and built executables).
std::filesystem::path source_dir();
std::filesystem::path binary_dir();

}  // namespace splam::test
