// [serial]: device path and line speed of each link.
#include "drivers/serial/serial_port.hpp"
#include "firmware_host/config/config.hpp"

namespace splam::host {
namespace {

void read_device(TableReader& serial, std::string_view name, drivers::SerialDeviceConfig& out) {
  TableReader t = serial.sub(name);
  t.get("path", out.path);
  if (out.path.empty()) t.fail("path", "must not be empty");
  t.get("baud", out.baud, 50, 4'000'000);
  if (!drivers::baud_to_speed(out.baud))
    t.fail("baud", "must be a standard rate (9600, 19200, 38400, 57600, 115200, 230400, "
                   "460800, 500000, ...), got " + std::to_string(out.baud));
  t.get("reconnect_period_ms", out.reconnect_period_ms, 10, 60'000);
}

}  // namespace

void read_section(TableReader& t, drivers::SerialConfig& out) {
  read_device(t, "arcos", out.arcos);
  read_device(t, "scip", out.scip);
}

}  // namespace splam::host
