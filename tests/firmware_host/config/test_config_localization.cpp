#include <catch2/catch.hpp>
#include <string>

#include "firmware_host/config/config.hpp"

using splam::host::ConfigError;
using splam::host::load_config_string;

TEST_CASE("config: localization and map sections override the defaults", "[host]") {
  const auto c = load_config_string(R"(
[localization]
laser_x_m = -0.04
d_min_m = 0.4
use_prior = false
max_points = 300
[map]
capacity = 500
curve_capacity = 100
grid_cell_m = 2.0
)", "loc.toml");
  CHECK(c.localization.T_base_laser.x_m == Approx(-0.04));
  CHECK(c.localization.d_min_m == Approx(0.4));
  CHECK_FALSE(c.localization.use_prior);
  CHECK(c.localization.max_points == 300);
  CHECK(c.localization.l_max_m == Approx(splam::core::LocalizerParams{}.l_max_m));  // untouched
  CHECK(c.map.capacity == 500);
  CHECK(c.map.curve_capacity == 100);
  CHECK(c.map.grid_cell_m == Approx(2.0));
  // Absent sections keep every default.
  const auto d = load_config_string("", "empty.toml");
  CHECK(d.map.capacity == splam::core::MapParams{}.capacity);
  CHECK(d.localization.d_min_m == Approx(splam::core::LocalizerParams{}.d_min_m));
}

TEST_CASE("config: bad localization and map values are named", "[host]") {
  auto error_of = [](const std::string& text) -> std::string {
    try {
      load_config_string(text, "bad.toml");
    } catch (const ConfigError& e) {
      return e.what();
    }
    return "";
  };
  CHECK_THAT(error_of("[localization]\nd_min_m = -1\n"), Catch::Contains("localization.d_min_m"));
  CHECK_THAT(error_of("[map]\ncapacity = 10\ncurve_capacity = 20\n"), Catch::Contains("map.curve_capacity"));
  CHECK_THAT(error_of("[localization]\npoint_gate_m = 0.1\npoint_gate_min_m = 0.2\n"),
             Catch::Contains("point_gate_min_m"));
  CHECK_THAT(error_of("[map]\ncapasity = 10\n"), Catch::Contains("capasity"));
}
