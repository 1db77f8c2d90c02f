#pragma once
// The URG-04LX client's parameters ([scip] of the config; the device and baud come from
// [serial.scip]). Plain data, so the config layer can include it without the client.
#include <cstdint>
#include <string>
#include <string_view>

namespace splam::drivers::scip {

/// The [scip] parameters.
struct UrgConfig {
  std::string device_path = "/dev/urg";  // from [serial.scip].path in the daemon
  int baud = 115200;               // ignored by CDC-ACM, used by a real RS-232 line
  int start_step = -1;             // -1: AMIN from PP
  int end_step = -1;               // -1: AMAX from PP
  int cluster = 1;                 // 1..99
  int scan_interval = 0;           // 0..9 scans skipped between outputs
  int reply_timeout_ms = 1000;     // one command's reply during the open sequence
  int drain_quiet_ms = 150;        // the line counts as quiet after this long without bytes
  int stream_timeout_ms = 600;     // no frame for this long while streaming: a stall
  int max_consecutive_errors = 5;  // bad frames / error statuses in a row before a reset
  // The daemon's policy, not the client's: hardware trouble (status 50..97) is reset and
  // resumed after, but this many within hardware_fault_window_s is a device fault (the robot
  // stops, the daemon exits with the device code, the unit does not restart it).
  int max_hardware_faults = 3;
  double hardware_fault_window_s = 60.0;
  int backoff_initial_ms = 200;    // first retry delay after trouble ([serial.scip] reconnect_period_ms)
  int backoff_max_ms = 5000;
  int tm_samples = 5;              // TM1 round trips at open; the quickest one sets the offset
  int drift_window_scans = 20;     // frames per lower-envelope window of the drift filter
  double drift_gain = 0.2;         // how far each window moves the drift correction
};

enum class ConfigError : std::uint8_t { kOk, kNoDevice, kBadSteps, kBadCluster, kBadInterval, kBadTimeouts };
std::string_view config_error_text(ConfigError e);
/// Checks what can be checked before the sensor is seen (steps against 0..1023).
ConfigError validate(const UrgConfig& c);

}  // namespace splam::drivers::scip
