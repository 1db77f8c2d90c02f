#pragma once
// [log] of the config: where and how much the daemon logs.
#include <string>

namespace splam::rt {

struct LogConfig {
  std::string level = "info";  // trace, debug, info, warn, error, critical, off
  bool console = true;         // also to stderr
  std::string file;            // "" = no log file
  int ring_capacity = 4096;    // events buffered from real-time threads (power of two)
  int pump_period_ms = 5;      // how often the logger thread drains the ring
};

}  // namespace splam::rt
