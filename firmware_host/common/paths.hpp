#pragma once
// Where an executable finds the project's files: from its own location, never the working
// directory. Build tree and installed prefix share the layout bin/<exe> + share/splamd/config.
#include <filesystem>

namespace splam::host {

/// The folder of the running executable (/proc/self/exe).
std::filesystem::path executable_dir();
/// The config folder: $SPLAM_CONFIG_DIR if set, else <exe>/../share/splamd/config.
std::filesystem::path config_dir();
/// A file of the config folder, e.g. config_path("worlds/corridors.json").
std::filesystem::path config_path(const std::filesystem::path& relative);

}  // namespace splam::host
