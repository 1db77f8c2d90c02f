#include <catch2/catch.hpp>

#include "firmware_host/config/config.hpp"

using namespace splam;

TEST_CASE("the scip config section reads the client parameters and merges serial.scip", "[drivers]") {
  const auto c = host::load_config_string(R"(
[scip]
start_step = 100
end_step = 600
cluster = 2
stream_timeout_ms = 800
drift_gain = 0.3

[serial.scip]
path = "/dev/hokuyo-H0614967"
baud = 115200
reconnect_period_ms = 300
)", "test.toml");
  const auto u = host::urg_config(c);
  CHECK(u.device_path == "/dev/hokuyo-H0614967");
  CHECK(u.start_step == 100);
  CHECK(u.end_step == 600);
  CHECK(u.cluster == 2);
  CHECK(u.stream_timeout_ms == 800);
  CHECK(u.drift_gain == Approx(0.3));
  CHECK(u.backoff_initial_ms == 300);
  CHECK(drivers::scip::validate(u) == drivers::scip::ConfigError::kOk);

  // Defaults without a [scip] table: the sensor's own AMIN..AMAX, no clustering.
  const auto d = host::urg_config(host::load_config_string("", "empty.toml"));
  CHECK(d.start_step == -1);
  CHECK(d.end_step == -1);
  CHECK(d.cluster == 1);
  CHECK(drivers::scip::validate(d) == drivers::scip::ConfigError::kOk);
}

TEST_CASE("bad scip config values are rejected naming the key", "[drivers]") {
  auto fails_with = [](const std::string& toml, const std::string& key) {
    try {
      host::load_config_string(toml, "bad.toml");
    } catch (const std::exception& e) {
      return std::string(e.what()).find(key) != std::string::npos;
    }
    return false;
  };
  CHECK(fails_with("[scip]\ncluster = 0\n", "cluster"));
  CHECK(fails_with("[scip]\nstart_step = 500\nend_step = 100\n", "end_step"));
  CHECK(fails_with("[scip]\nscan_interval = 12\n", "scan_interval"));
  CHECK(fails_with("[scip]\nno_such_key = 1\n", "no_such_key"));
  // Shipped configs still load with the section added.
  CHECK_NOTHROW(host::load_config_string("[scip]\n", "x.toml"));
}
