// The [arcos] config section: defaults, every key read, ranges and cross-checks named with file
// and key, and the merge with [serial.arcos].
#include <catch2/catch.hpp>

#include "firmware_host/config/config.hpp"

using namespace splam;

TEST_CASE("arcos config: absent section keeps the defaults, port from serial.arcos", "[drivers][arcos]") {
  const host::SplamConfig c = host::load_config_string("[serial.arcos]\npath = \"/tmp/p3dx\"\nbaud = 38400\n", "t.toml");
  const auto p = host::arcos_params(c);
  CHECK(p.port == "/tmp/p3dx");
  CHECK(p.baud == 38400);
  CHECK(p.cmd_timeout_ms == 600);
  CHECK(p.pulse_period_ms <= 500);
  CHECK(p.link_loss_ms <= 500);
  CHECK(p.subclass.empty());
  CHECK(p.validate().empty());
}

TEST_CASE("arcos config: every key is read", "[drivers][arcos]") {
  const host::SplamConfig c = host::load_config_string(R"(
[arcos]
subclass = "p3dx"
dist_conv_mm = 0.5
angle_conv_rad = 0.0015
max_vel_mps = 0.5
max_rotvel_dps = 45.0
cmd_timeout_ms = 800
pulse_period_ms = 200
link_loss_ms = 350
sync_reply_timeout_ms = 500
handshake_max_tries = 9
request_config = false
enable_motors = false
use_vel2 = true
sonar = false
autobaud = true
switch_to_baud = 38400
)", "t.toml");
  const auto& a = c.arcos;
  CHECK(a.subclass == "p3dx");
  CHECK(a.dist_conv_mm == 0.5);
  CHECK(a.angle_conv_rad == 0.0015);
  CHECK(a.max_vel_mps == 0.5);
  CHECK(a.max_rotvel_dps == 45.0);
  CHECK(a.cmd_timeout_ms == 800);
  CHECK(a.pulse_period_ms == 200);
  CHECK(a.link_loss_ms == 350);
  CHECK(a.sync_reply_timeout_ms == 500);
  CHECK(a.handshake_max_tries == 9);
  CHECK_FALSE(a.request_config);
  CHECK_FALSE(a.enable_motors);
  CHECK(a.use_vel2);
  CHECK_FALSE(a.sonar);
  CHECK(a.autobaud);
  CHECK(a.switch_to_baud == 38400);
}

TEST_CASE("arcos config: bad values are refused naming the key", "[drivers][arcos]") {
  auto error_of = [](const std::string& toml) -> std::string {
    try {
      host::load_config_string(toml, "bad.toml");
    } catch (const host::ConfigError& e) {
      return e.what();
    }
    return "";
  };
  CHECK(error_of("[arcos]\nsubclass = \"box\"\n").find("arcos.subclass") != std::string::npos);
  CHECK(error_of("[arcos]\npulse_period_ms = 1500\n").find("arcos.pulse_period_ms") != std::string::npos);
  CHECK(error_of("[arcos]\nlink_loss_ms = 2000\n").find("arcos.link_loss_ms") != std::string::npos);
  CHECK(error_of("[arcos]\ncmd_timeout_ms = 100\npulse_period_ms = 200\n").find("cmd_timeout_ms") != std::string::npos);
  CHECK(error_of("[arcos]\nswitch_to_baud = 12345\n").find("arcos.switch_to_baud") != std::string::npos);
  CHECK(error_of("[arcos]\nmax_vel_mps = 9.0\n").find("bad.toml") != std::string::npos);
  CHECK(error_of("[arcos]\nmax_vel = 0.5\n").find("arcos.max_vel") != std::string::npos);  // typo
}
