// [log]: level, destinations and the real-time log ring.
#include "firmware_host/config/config.hpp"

namespace splam::host {

void read_section(TableReader& t, rt::LogConfig& out) {
  t.get_choice("level", out.level, {"trace", "debug", "info", "warn", "error", "critical", "off"});
  t.get("console", out.console);
  t.get("file", out.file);
  t.get("ring_capacity", out.ring_capacity, 64, 1 << 20);
  if ((out.ring_capacity & (out.ring_capacity - 1)) != 0)
    t.fail("ring_capacity", "must be a power of two, got " + std::to_string(out.ring_capacity));
  t.get("pump_period_ms", out.pump_period_ms, 1, 1000);
}

}  // namespace splam::host
