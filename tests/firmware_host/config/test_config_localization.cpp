#include <catch2/catch.hpp>
#include <string>

#include "firmware_host/config/config.hpp"

using splam::host::ConfigError;
using splam::host::load_config_string;

namespace {

// The message of the ConfigError a config text raises ("" when it loads).
std::string error_of(const std::string& text) {
  try {
    load_config_string(text, "bad.toml");
  } catch (const ConfigError& e) {
    return e.what();
  }
  return "";
}

}  // namespace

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
  CHECK_THAT(error_of("[localization]\nd_min_m = -1\n"), Catch::Contains("localization.d_min_m"));
  CHECK_THAT(error_of("[map]\ncapacity = 10\ncurve_capacity = 20\n"), Catch::Contains("map.curve_capacity"));
  CHECK_THAT(error_of("[localization]\npoint_gate_m = 0.1\npoint_gate_min_m = 0.2\n"),
             Catch::Contains("point_gate_min_m"));
  CHECK_THAT(error_of("[map]\ncapasity = 10\n"), Catch::Contains("capasity"));
}

TEST_CASE("config: the wall-end keys of features, localization and map are read and checked", "[host]") {
  const auto c = load_config_string(R"(
[features]
wall_end_margin_m = 0.07
wall_end_max_gap_m = 0.3
wall_end_min_sin = 0.4
wall_end_sigma_floor_m = 0.02
wall_end_min_length_m = 0.8
wall_end_min_radius_m = 1.5
corner_min_angle_rad = 0.6
corner_max_offset_m = 0.2
[localization]
end_weight = 0.3
end_gate_m = 0.2
end_gate_min_m = 0.05
end_huber_sigmas = 3.0
reshape_max_length_m = 1.5
[map]
end_mark_tolerance_m = 0.15
end_mark_observations_cap = 20.0
)", "ends.toml");
  CHECK(c.features.wall_end_margin_m == Approx(0.07));
  CHECK(c.features.wall_end_max_gap_m == Approx(0.3));
  CHECK(c.features.wall_end_min_sin == Approx(0.4));
  CHECK(c.features.wall_end_sigma_floor_m == Approx(0.02));
  CHECK(c.features.wall_end_min_length_m == Approx(0.8));
  CHECK(c.features.wall_end_min_radius_m == Approx(1.5));
  CHECK(c.features.corner_min_angle_rad == Approx(0.6));
  CHECK(c.features.corner_max_offset_m == Approx(0.2));
  CHECK(c.localization.end_weight == Approx(0.3));
  CHECK(c.localization.end_gate_m == Approx(0.2));
  CHECK(c.localization.end_gate_min_m == Approx(0.05));
  CHECK(c.localization.end_huber_sigmas == Approx(3.0));
  CHECK(c.localization.reshape_max_length_m == Approx(1.5));
  CHECK(c.map.end_mark_tolerance_m == Approx(0.15));
  CHECK(c.map.end_mark_observations_cap == Approx(20.0));
  // Absent: the built-in defaults (ends off in the solve).
  const auto d = load_config_string("", "empty.toml");
  CHECK(d.localization.end_weight == 0.0);
  CHECK(d.features.wall_end_min_length_m == splam::core::FeatureParams{}.wall_end_min_length_m);
  CHECK(d.map.end_mark_tolerance_m == splam::core::MapParams{}.end_mark_tolerance_m);

  CHECK_THAT(error_of("[localization]\nend_weight = -0.1\n"), Catch::Contains("localization.end_weight"));
  CHECK_THAT(error_of("[localization]\nend_gate_m = 0.1\nend_gate_min_m = 0.2\n"), Catch::Contains("end_gate_min_m"));
  CHECK_THAT(error_of("[features]\nwall_end_min_length_m = -1\n"), Catch::Contains("features.wall_end_min_length_m"));
  CHECK_THAT(error_of("[features]\nwall_end_min_sin = 1.5\n"), Catch::Contains("features.wall_end_min_sin"));
  CHECK_THAT(error_of("[features]\ncorner_min_angle_rad = 2.0\n"), Catch::Contains("features.corner_min_angle_rad"));
  CHECK_THAT(error_of("[map]\nend_mark_observations_cap = 0.5\n"), Catch::Contains("map.end_mark_observations_cap"));
}
