#pragma once
// An offline run of the core localizer over a CARMEN log (what splam-offline does), as a library
// call so tests can run it in-process. Odometry is the FLASER odometry slot (the logs' FLASER
// odometry is interpolated at the scan time; mit-csail has no other). GMapping-corrected logs
// (detected by NEFF lines or "corrected" in the name, or forced) have no raw odometry: they are
// mapped from their given poses with process_known_pose().
#include <cstdint>
#include <filesystem>
#include <optional>
#include <string>
#include <vector>

#include "core/features/feature_params.hpp"
#include "core/localization/graph_mapper.hpp"
#include "core/localization/localizer.hpp"
#include "core/map/feature_map.hpp"
#include "firmware_host/eval/relations.hpp"
#include "firmware_host/io/carmen_log.hpp"
#include "firmware_host/io/run_outputs.hpp"

namespace splam::host::eval {

struct OfflineOptions {
  std::filesystem::path log;
  std::filesystem::path out_dir;    // empty: no files written
  io::CarmenSettings carmen;
  core::FeatureParams features;
  core::LocalizerParams localizer;  // T_base_laser is set from the laser offset in force
  core::MapParams map;
  core::GraphMapperParams graph;    // loop closure (not with given poses)
  std::optional<bool> known_poses;  // nullopt: detect
  bool progress = false;            // a progress line on stderr
  std::uint64_t max_scans = 0;      // 0: all
  std::string config_source;        // for summary.json
  bool repair_odometry = true;      // reverse ODOM steps that advance while tv < 0 (odometry_repair.hpp)
};

struct OfflineResult {
  // What made the run fail (splam-offline's exit code): the log (missing, unreadable, refused for
  // its share of malformed lines, no laser line) or the output folder (cannot be created or written).
  enum class Failure { kNone, kLog, kOutput };
  std::string error;                // set when the run failed
  Failure failure = Failure::kNone;
  io::RunSummary summary;
  bool known_poses = false;
  double laser_offset_x_m = 0.0;
  std::string laser_offset_source;
  std::uint64_t issues = 0;         // malformed lines
  std::uint64_t prediction_only = 0;  // scans that kept the prediction
  std::uint64_t odometry_steps_reversed = 0;  // OdometryRepair
  double realtime_factor = 0.0;     // duration_s / wall time of the processing loop
  double realtime_factor_cpu = 0.0; // duration_s / CPU time of the loop (what a loaded machine
                                    // does not change)
  std::vector<TimedPose> estimate;  // one per scan (for scoring against relations in-process)
  std::vector<std::string> notes;   // what the run said (also in events.log)
};

/// True when the log looks GMapping-corrected (NEFF lines in its first lines, or "corrected" in
/// the file name).
bool looks_gmapping_corrected(const std::filesystem::path& log);

/// Runs the localizer over the log and, when out_dir is set, writes the run-output files. False
/// with error and failure set when it fails; a log refused for its malformed lines
/// (CarmenSettings::max_bad_line_share) leaves events.log (its notes, the malformed lines, the
/// refusal) and no other output.
bool run_offline(const OfflineOptions& options, OfflineResult& result);

}  // namespace splam::host::eval
