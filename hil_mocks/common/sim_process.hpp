#pragma once
// What every emulator executable (p3dx-sim, urg-sim, robot-sim) does around its loop: stop cleanly
// on SIGTERM/SIGINT and load its world with an error that names the program.
#include <csignal>
#include <optional>
#include <string>

#include "hil_mocks/world/world.hpp"

namespace splam::hil {

/// Installs SIGTERM and SIGINT handlers that set the returned flag, and ignores SIGPIPE (a client
/// closing its end must not kill the emulator). Call once, from main.
const volatile std::sig_atomic_t& install_stop_signals();

/// Loads the world at path; on failure prints "PROG: <what and where>" to stderr and returns nullopt.
std::optional<World> load_world_or_report(const char* prog, const std::string& path);

}  // namespace splam::hil
