// [sim]: the simulated robot's odometry error, and the shipped sim.toml's values.
#include <catch2/catch.hpp>
#include <filesystem>
#include <string>

#include "firmware_host/config/config.hpp"

using splam::host::ConfigError;
using splam::host::load_config;
using splam::host::load_config_string;

TEST_CASE("config: sim odometry error is read, defaults kept for absent keys", "[host]") {
  const auto c = load_config_string("[sim.odometry]\nscale_error = 0.05\nrot_noise_rad_per_sqrt_m = 0.002\n", "t.toml");
  CHECK(c.sim.odometry.scale_error == 0.05);
  CHECK(c.sim.odometry.rot_noise_rad_per_sqrt_m == 0.002);
  CHECK(c.sim.odometry.heading_bias_rad_per_m == splam::hil::sim::OdometryErrorParams{}.heading_bias_rad_per_m);
}

TEST_CASE("config: a malformed sim odometry value names file, line and key", "[host]") {
  auto error_of = [](const std::string& text) -> std::string {
    try {
      load_config_string(text, "sim.toml");
    } catch (const ConfigError& e) {
      CHECK(e.line() > 0);
      return e.what();
    }
    return "";
  };
  const std::string range = error_of("[sim.odometry]\nscale_error = 0.02\nheading_bias_rad_per_m = 3.0\n");
  CHECK(range.find("sim.toml:3") != std::string::npos);
  CHECK(range.find("sim.odometry.heading_bias_rad_per_m") != std::string::npos);
  const std::string type = error_of("[sim.odometry]\n\ntrans_noise_m_per_sqrt_m = \"1 cm\"\n");
  CHECK(type.find("sim.toml:3") != std::string::npos);
  CHECK(type.find("sim.odometry.trans_noise_m_per_sqrt_m") != std::string::npos);
  const std::string unknown = error_of("[sim.odometry]\nscale_eror = 0.02\n");
  CHECK(unknown.find("sim.toml:2") != std::string::npos);
  CHECK(unknown.find("sim.odometry.scale_eror") != std::string::npos);
}

TEST_CASE("config: sim.toml gives the simulated robot the issue's odometry error", "[host]") {
  const auto c = load_config(std::filesystem::path(SPLAM_SOURCE_DIR) / "config" / "sim.toml");
  // At least 2 % of distance and 1 degree per metre, systematic, plus random.
  CHECK(c.sim.odometry.scale_error >= 0.02);
  CHECK(c.sim.odometry.heading_bias_rad_per_m >= 0.0174);
  CHECK(c.sim.odometry.trans_noise_m_per_sqrt_m > 0.0);
  CHECK(c.sim.odometry.rot_noise_rad_per_sqrt_m > 0.0);
  // The same localizer settings as the real robot (same sensor): the sections agree.
  const auto robot = load_config(std::filesystem::path(SPLAM_SOURCE_DIR) / "config" / "splamd.toml");
  CHECK(robot.localization.calibrate_odometry_scale == c.localization.calibrate_odometry_scale);
  CHECK(robot.localization.d_min_m == c.localization.d_min_m);
  CHECK(robot.localization.degenerate_eig == c.localization.degenerate_eig);
  CHECK(robot.features.split_threshold_m == c.features.split_threshold_m);
}

TEST_CASE("config: loop closure is on in the simulator and off on the robot, and [graph] keys are checked", "[host]") {
  const auto sim = load_config(std::filesystem::path(SPLAM_SOURCE_DIR) / "config" / "sim.toml");
  const auto robot = load_config(std::filesystem::path(SPLAM_SOURCE_DIR) / "config" / "splamd.toml");
  CHECK(sim.graph.enabled);
  CHECK_FALSE(robot.graph.enabled);  // costs local accuracy on the real logs (splamd.toml says)
  const auto c = load_config_string("[graph]\nenabled = true\nnode_spacing_m = 0.25\nsubmap_nodes = 4\n", "g.toml");
  CHECK(c.graph.enabled);
  CHECK(c.graph.node_spacing_m == 0.25);
  CHECK(c.graph.submap_nodes == 4);
  const auto error_of = [](const std::string& text) -> std::string {
    try {
      load_config_string(text, "g.toml");
    } catch (const ConfigError& e) {
      return e.what();
    }
    return "";
  };
  const std::string typo = error_of("[graph]\nnode_spacing = 0.5\n");
  CHECK(typo.find("graph.node_spacing") != std::string::npos);
  const std::string range = error_of("[graph]\nsubmap_nodes = 0\n");
  CHECK(range.find("graph.submap_nodes") != std::string::npos);
}
