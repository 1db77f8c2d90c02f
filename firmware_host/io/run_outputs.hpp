#pragma once
// Writers of the files a run leaves behind (/work/shared/specs/run-outputs.md): trajectory.csv,
// map.json (splam-map/1), map.svg, map.pgm + map.yaml (map_server conventions), summary.json,
// events.log and, for offline CARMEN runs, corrected.clf. They take plain data (MapSpline,
// TrajectoryRow), so any run (offline, simulated, live) can use them. Host-side only: they
// allocate and do I/O. Each returns false and sets `error` (naming the file) on failure.
#include <array>
#include <cstdint>
#include <cstdio>
#include <filesystem>
#include <optional>
#include <string>
#include <vector>

#include <nlohmann/json.hpp>

#include "core/geometry/pose2.hpp"

namespace splam::host::io {

/// One map feature as exported: a clamped B-spline (a line is degree 1 with two control points).
struct MapSpline {
  std::uint32_t id = 0;
  bool is_line = false;
  int degree = 3;
  std::vector<double> knots;
  std::vector<core::Vec2> control_points;
  double length_m = 0.0;
  int observations = 0;
};

/// Points along a spline (de Boor), about every step_m and at least 2; lines give their ends.
std::vector<core::Vec2> sample_spline(const MapSpline& s, double step_m = 0.05);

/// One row of trajectory.csv.
struct TrajectoryRow {
  std::array<char, 40> t_text{};  // CARMEN runs: the ipc_timestamp as written; empty: use t_s
  double t_s = 0.0;
  core::Pose2 est, odo;
  bool has_truth = false;
  core::Pose2 truth;
  int matched = 0;
  double quality = 0.0;
  void set_time_text(const char* text);
};

bool write_trajectory_csv(const std::filesystem::path& path, const std::vector<TrajectoryRow>& rows,
                          std::string& error);
/// trajectory.csv piece by piece (a daemon appends its rows as they come): false on a write error.
bool write_trajectory_header(std::FILE* f);
bool write_trajectory_row(std::FILE* f, const TrajectoryRow& r);
bool write_map_json(const std::filesystem::path& path, const std::vector<MapSpline>& splines, std::string& error);

struct SvgLayers {
  std::vector<core::Vec2> estimated_path;
  std::vector<core::Vec2> odometry_path;
  std::vector<core::Vec2> true_path;                               // empty where unknown
  std::vector<std::array<core::Vec2, 2>> srt_edges;                // empty where no planner ran
  std::vector<std::vector<core::Vec2>> world_walls;                // the simulator's true walls, optional
  std::string title;
};
bool write_map_svg(const std::filesystem::path& path, const std::vector<MapSpline>& splines, const SvgLayers& layers,
                   std::string& error);

struct OccupancyParams {
  double resolution_m = 0.05;
  double margin_m = 1.0;
  double free_ray_range_m = 8.0;   // free space: rays from path poses up to the first wall
  double path_step_m = 0.25;       // a path pose every this far (or every 10 deg of turn)
  int rays = 360;
  int max_cells = 40'000'000;      // resolution is coarsened to stay below this
};
/// Renders map.pgm (occupied 0 along the splines, free 254 where rays from the path poses pass,
/// unknown 205) and map.yaml beside it; `stem` is the path without extension (DIR/map).
bool write_occupancy_map(const std::filesystem::path& stem, const std::vector<MapSpline>& splines,
                         const std::vector<core::Pose2>& path, const OccupancyParams& params, std::string& error);

struct Percentiles {
  double p50 = 0.0, p99 = 0.0, max = 0.0;
};
/// Nearest-rank percentiles (the values are sorted in place).
Percentiles percentiles(std::vector<double>& values);
/// As summary.json writes them: {"p50": .., "p99": .., "max": ..}.
nlohmann::json percentiles_json(const Percentiles& p);

struct RunSummary {
  std::string mode;   // "sim", "live", "replay", "offline"
  std::string input;
  std::uint64_t scans = 0;
  double distance_m = 0.0, duration_s = 0.0, wall_s = 0.0;
  int features = 0;
  int srt_nodes = 0;
  Percentiles latency_us;
  std::uint64_t allocations_after_init = 0;
  nlohmann::json extra = nlohmann::json::object();  // further keys (sim figures, settings)
};
nlohmann::json summary_json(const RunSummary& s);
/// The kidnap keys of a simulated run's summary where nothing kidnaps the robot (no kidnap
/// injected, none detected): kidnaps, relocalized, relocalization_s, kidnaps_detected,
/// kidnap_detection_s, false_kidnap_detections.
void set_no_kidnaps(nlohmann::json& extra);
bool write_summary_json(const std::filesystem::path& path, const RunSummary& s, std::string& error);

/// events.log: one event a line, time first ("12.345678 relocalized after 3.2 s").
class EventLog {
 public:
  EventLog() = default;
  ~EventLog();
  EventLog(const EventLog&) = delete;
  EventLog& operator=(const EventLog&) = delete;
  bool open(const std::filesystem::path& path, std::string& error);
  void event(double t_s, const std::string& text);
  void close();
  std::uint64_t count() const { return count_; }

 private:
  std::FILE* f_ = nullptr;
  std::uint64_t count_ = 0;
};

/// A pose to write into one FLASER line of the input: the line's offset in the decompressed stream
/// and the byte range of its six pose fields (as CarmenRecord gives them).
struct ClfPoseEdit {
  std::uint64_t line_offset = 0;
  std::uint32_t pose_fields_begin = 0, pose_fields_end = 0;
  core::Pose2 pose;
};
/// Copies the input log (gzip or plain) to `output` byte for byte, except that the six pose fields
/// of each edited FLASER line become "x y th x y th" of its estimated pose. Edits must be sorted by
/// offset and not overlap.
bool write_corrected_clf(const std::filesystem::path& input, const std::filesystem::path& output,
                         const std::vector<ClfPoseEdit>& edits, std::string& error);

}  // namespace splam::host::io
