#pragma once
// The exit codes of every splamd executable (the README's table). The values follow sysexits.h,
// so shells and systemd's RestartPreventExitStatus= can tell them apart.
#include <cstdio>
#include <exception>

namespace splam::host {

enum ExitCode : int {
  kExitOk = 0,
  kExitUsage = 64,     // bad command line
  kExitData = 65,      // bad input data: a corrupt recording, a malformed log or world
  kExitDevice = 69,    // a device fault that a restart cannot cure (the laser's hardware trouble)
  kExitInternal = 70,  // a bug: an invariant broken, an exception escaped
  kExitConfig = 78,    // the config is missing, malformed or inconsistent
};

/// Every executable's main(): run(argc, argv), and an exception that escapes it reported under
/// the tool's name as an internal error.
template <typename Run>
int guarded_main(const char* tool, Run&& run, int argc, char** argv) {
  try {
    return run(argc, argv);
  } catch (const std::exception& e) {
    std::fprintf(stderr, "%s: internal error: %s\n", tool, e.what());
  } catch (...) {
    std::fprintf(stderr, "%s: internal error: an unknown exception\n", tool);
  }
  return kExitInternal;
}

}  // namespace splam::host
