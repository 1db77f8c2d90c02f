#include "hil_mocks/common/sim_process.hpp"

#include <cstdio>
#include <exception>

namespace splam::hil {
namespace {
volatile std::sig_atomic_t g_stop = 0;
void on_stop_signal(int) { g_stop = 1; }
}  // namespace

const volatile std::sig_atomic_t& install_stop_signals() {
  struct sigaction sa {};
  sa.sa_handler = on_stop_signal;
  sigemptyset(&sa.sa_mask);
  sigaction(SIGTERM, &sa, nullptr);
  sigaction(SIGINT, &sa, nullptr);
  std::signal(SIGPIPE, SIG_IGN);
  return g_stop;
}

std::optional<World> load_world_or_report(const char* prog, const std::string& path) {
  try {
    return World::load_file(path);
  } catch (const std::exception& e) {
    std::fprintf(stderr, "%s: %s\n", prog, e.what());
    return std::nullopt;
  }
}

}  // namespace splam::hil
