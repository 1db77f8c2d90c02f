#pragma once
// The daemon's configuration: one member per TOML section, each a plain struct of the layer it
// configures, each read by read_section() in its own file section_<name>.cpp.
//
// To add a section: an include and a member here, its read_section() declaration here, one
// read_into() line in config.cpp. Keep each list alphabetical (fewer merge conflicts).
#include <filesystem>
#include <string>
#include <string_view>

#include "core/control/control_params.hpp"
#include "core/features/feature_params.hpp"
#include "core/localization/graph_mapper.hpp"
#include "core/localization/localizer.hpp"
#include "core/localization/loss_detector.hpp"
#include "core/map/feature_map.hpp"
#include "core/planner/planner_params.hpp"
#include "drivers/arcos/arcos_params.hpp"
#include "drivers/scip/urg_config.hpp"
#include "drivers/serial/serial_config.hpp"
#include "firmware_host/config/toml_reader.hpp"
#include "firmware_host/io/carmen_log.hpp"
#include "firmware_host/io/run_store.hpp"
#include "hil_mocks/sim/sim_config.hpp"
#include "rt/log_config.hpp"
#include "rt/rt_config.hpp"

namespace splam::host {

struct SplamConfig {
  drivers::arcos::ArcosParams arcos;  // [arcos] (port/baud from [serial.arcos])
  io::CarmenSettings carmen;          // [carmen] (splam-offline's log reading)
  core::ControlParams control;        // [control] (the motion controller and its safety zone)
  core::FeatureParams features;       // [features]
  core::GraphMapperParams graph;      // [graph] (loop closure)
  core::LocalizerParams localization;  // [localization]
  rt::LogConfig log;              // [log]
  core::MapParams map;            // [map]
  io::OutputConfig output;        // [output] (runs without --out, and how much of them is kept)
  core::PlannerParams planner;    // [planner] (the SRT explorer)
  core::LossDetectorParams relocalization;  // [relocalization] (lost, and found again)
  rt::RtConfig rt;                // [rt]
  drivers::scip::UrgConfig scip;  // [scip] (device/baud/reconnect from [serial.scip])
  drivers::SerialConfig serial;   // [serial]
  hil::sim::SimConfig sim;        // [sim] (the simulated robot: config/sim.toml)
};

void read_section(TableReader& t, drivers::arcos::ArcosParams& out);  // section_arcos.cpp
void read_section(TableReader& t, io::CarmenSettings& out);  // io/section_carmen.cpp
void read_section(TableReader& t, core::ControlParams& out);  // section_control.cpp
void read_section(TableReader& t, core::FeatureParams& out);  // section_features.cpp
void read_section(TableReader& t, core::GraphMapperParams& out);  // section_graph.cpp
void read_section(TableReader& t, core::LocalizerParams& out);   // section_localization.cpp
void read_section(TableReader& t, rt::LogConfig& out);          // section_log.cpp
void read_section(TableReader& t, core::MapParams& out);        // section_map.cpp
void read_section(TableReader& t, io::OutputConfig& out);       // section_output.cpp
void read_section(TableReader& t, core::PlannerParams& out);    // section_planner.cpp
void read_section(TableReader& t, core::LossDetectorParams& out);  // section_relocalization.cpp
void read_section(TableReader& t, rt::RtConfig& out);           // section_rt.cpp
void read_section(TableReader& t, drivers::scip::UrgConfig& out);  // section_scip.cpp
void read_section(TableReader& t, drivers::SerialConfig& out);  // section_serial.cpp
void read_section(TableReader& t, hil::sim::SimConfig& out);    // section_sim.cpp

/// The ARCOS driver's parameters: [arcos] plus the device of [serial.arcos].
drivers::arcos::ArcosParams arcos_params(const SplamConfig& c);  // section_arcos.cpp
/// The planner's parameters: [planner] with the localizer's figures it scores against
/// (degenerate_eig, end_weight, point_sigma_m, rotation_scale_m from [localization]).
core::PlannerParams planner_params(const SplamConfig& c);  // section_planner.cpp
/// The URG client's parameters: [scip] plus the device of [serial.scip].
drivers::scip::UrgConfig urg_config(const SplamConfig& c);  // section_scip.cpp

/// Loads and validates a config file; throws ConfigError naming file, line and key.
SplamConfig load_config(const std::filesystem::path& file);
/// The same from a string; `name` stands for the file name in messages (tests).
SplamConfig load_config_string(std::string_view toml, std::string name);

}  // namespace splam::host
