// [scip]: the URG-04LX client (drivers/scip/urg_config.hpp). The device path, baud and first
// reconnect delay come from [serial.scip]; urg_config() merges the two.
#include "drivers/scip/urg_config.hpp"
#include "firmware_host/config/config.hpp"

namespace splam::host {

void read_section(TableReader& t, drivers::scip::UrgConfig& out) {
  // -1: the sensor's own AMIN/AMAX (SCIP PP); otherwise steps of its 1024-step turn.
  t.get("start_step", out.start_step, -1, 1023);
  t.get("end_step", out.end_step, -1, 1023);
  t.get("cluster", out.cluster, 1, 99);
  t.get("scan_interval", out.scan_interval, 0, 9);
  t.get("reply_timeout_ms", out.reply_timeout_ms, 10, 10'000);
  t.get("drain_quiet_ms", out.drain_quiet_ms, 10, 2000);
  t.get("stream_timeout_ms", out.stream_timeout_ms, 150, 10'000);
  t.get("max_consecutive_errors", out.max_consecutive_errors, 1, 1000);
  t.get("max_hardware_faults", out.max_hardware_faults, 1, 1000);
  t.get("hardware_fault_window_s", out.hardware_fault_window_s, 1.0, 86400.0);
  t.get("backoff_max_ms", out.backoff_max_ms, 10, 600'000);
  t.get("tm_samples", out.tm_samples, 0, 100);
  t.get("drift_window_scans", out.drift_window_scans, 1, 1000);
  t.get("drift_gain", out.drift_gain, 0.0, 1.0);
  if (out.start_step >= 0 && out.end_step >= 0 && out.end_step < out.start_step) {
    t.fail("end_step", "must be >= start_step (" + std::to_string(out.start_step) + "), got " +
                           std::to_string(out.end_step));
  }
}

drivers::scip::UrgConfig urg_config(const SplamConfig& c) {
  drivers::scip::UrgConfig u = c.scip;
  u.device_path = c.serial.scip.path;
  u.baud = c.serial.scip.baud;
  u.backoff_initial_ms = c.serial.scip.reconnect_period_ms;
  if (u.backoff_max_ms < u.backoff_initial_ms) u.backoff_max_ms = u.backoff_initial_ms;
  return u;
}

}  // namespace splam::host
