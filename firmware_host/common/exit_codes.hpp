#pragma once
// The exit codes of every splamd executable (the README's table). The values follow sysexits.h,
// so shells and systemd's RestartPreventExitStatus= can tell them apart.
namespace splam::host {

enum ExitCode : int {
  kExitOk = 0,
  kExitUsage = 64,     // bad command line
  kExitData = 65,      // bad input data: a corrupt recording, a malformed log or world
  kExitDevice = 69,    // a device fault that a restart cannot cure (the laser's hardware trouble)
  kExitInternal = 70,  // a bug: an invariant broken, an exception escaped
  kExitConfig = 78,    // the config is missing, malformed or inconsistent
};

}  // namespace splam::host
