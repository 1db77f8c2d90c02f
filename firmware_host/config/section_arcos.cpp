// [arcos]: the P3DX base driver (drivers/arcos/arcos_client.hpp). The device path, baud and
// reconnect period come from [serial.arcos]; arcos_params() merges the two.
#include "drivers/arcos/arcos_client.hpp"
#include "firmware_host/config/config.hpp"

namespace splam::host {

void read_section(TableReader& t, drivers::arcos::ArcosParams& out) {
  // "" (auto): the factors of the subclass the robot names in its SYNC2 reply.
  t.get_choice("subclass", out.subclass, {"", "p3dx", "p3dx-sh"});
  // 0: the subclass's factor (ARCOS.md 1.7); set only if the robot disagrees.
  t.get("dist_conv_mm", out.dist_conv_mm, 0.0, 10.0);
  t.get("angle_conv_rad", out.angle_conv_rad, 0.0, 0.1);
  t.get("max_vel_mps", out.max_vel_mps, 0.01, 2.2);
  t.get("max_rotvel_dps", out.max_rotvel_dps, 1.0, 500.0);
  // The robot's ramps (0: the firmware's own); decel 0 takes [control] brake_decel_mps2.
  t.get("accel_mmps2", out.accel_mmps2, 0.0, 5000.0);
  t.get("decel_mmps2", out.decel_mmps2, 0.0, 5000.0);
  t.get("rot_accel_dps2", out.rot_accel_dps2, 0.0, 5000.0);
  t.get("rot_decel_dps2", out.rot_decel_dps2, 0.0, 5000.0);
  t.get("cmd_timeout_ms", out.cmd_timeout_ms, 50, 10'000);
  t.get("pulse_period_ms", out.pulse_period_ms, 20, 500);
  t.get("link_loss_ms", out.link_loss_ms, 150, 500);
  t.get("sync_reply_timeout_ms", out.sync_reply_timeout_ms, 10, 5000);
  t.get("handshake_max_tries", out.handshake_max_tries, 1, 1000);
  t.get("request_config", out.request_config);
  t.get("enable_motors", out.enable_motors);
  t.get("use_vel2", out.use_vel2);
  t.get("sonar", out.sonar);
  t.get("autobaud", out.autobaud);
  t.get("switch_to_baud", out.switch_to_baud, 0, 115200);
  if (out.switch_to_baud != 0 && out.switch_to_baud != 9600 && out.switch_to_baud != 19200 &&
      out.switch_to_baud != 38400 && out.switch_to_baud != 57600 && out.switch_to_baud != 115200) {
    t.fail("switch_to_baud", "must be 0 or a HOSTBAUD rate (9600, 19200, 38400, 57600, 115200), got " +
                                 std::to_string(out.switch_to_baud));
  }
  if (out.pulse_period_ms >= out.cmd_timeout_ms) {
    t.fail("pulse_period_ms", "must be below cmd_timeout_ms (" + std::to_string(out.cmd_timeout_ms) +
                                  "), got " + std::to_string(out.pulse_period_ms));
  }
}

drivers::arcos::ArcosParams arcos_params(const SplamConfig& c) {
  drivers::arcos::ArcosParams p = c.arcos;
  p.port = c.serial.arcos.path;
  p.baud = c.serial.arcos.baud;
  p.reconnect_period_ms = c.serial.arcos.reconnect_period_ms;
  // The robot must brake as hard as the controller's safety zone assumes: the P3DX firmware's
  // 300 mm/s^2 against 0.8 m/s^2 planned made a stop 2.7 times longer than the zone.
  if (p.decel_mmps2 <= 0.0) p.decel_mmps2 = c.control.brake_decel_mps2 * 1000.0;
  return p;
}

}  // namespace splam::host
