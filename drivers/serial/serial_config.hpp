#pragma once
// [serial] of the config: the device behind each link.
#include <string>

namespace splam::drivers {

struct SerialDeviceConfig {
  std::string path;              // device node or a stable udev/emulator symlink
  int baud = 9600;               // initial line speed (a termios rate)
  int reconnect_period_ms = 1000;  // retry period after the device vanished
};

struct SerialConfig {
  // ARCOS starts at 9600 baud (HOSTBAUD may raise it later).
  SerialDeviceConfig arcos{"/dev/ttyUSB0", 9600, 1000};
  // URG-04LX over USB (cdc_acm): the baud is accepted but does not change the speed.
  SerialDeviceConfig scip{"/dev/ttyACM0", 115200, 1000};
};

}  // namespace splam::drivers
