#pragma once
// Streaming reader of CARMEN logs (gzip or plain, told by content: zlib reads both), one record at
// a time: FLASER, ROBOTLASER1, ODOM and PARAM lines; comments and other messages are skipped.
// Conventions (see ../shared/data/README.md):
//  - beam 0 points at -90 deg; n odd (181, 361) spans -90..+90 evenly; n even (180, 360) follows
//    BeamAngleConvention (default kCarmenStep: 180/n deg steps, as CARMEN and GMapping do);
//  - a range >= no_return_threshold_m is "nothing hit" (kBeamNoReturn);
//  - the laser sits laser_offset_x_m ahead of the base along x: given, else a PARAM
//    robot_frontlaser_offset line, else detected from the file name (FR079 -0.04, FR clinic 0.22);
//  - the ipc_timestamp is kept as text (full precision) and as integer nanoseconds parsed from
//    that text (no double rounding), plus the line's byte range in the decompressed stream and the
//    byte range of the pose fields inside it, so corrected.clf can rewrite only those.
// The reader reuses its buffers: after the first lines it reads without heap allocation (errors
// and PARAM lines excepted).
#include <zlib.h>

#include <array>
#include <cstddef>
#include <cstdint>
#include <filesystem>
#include <optional>
#include <string>
#include <string_view>
#include <vector>

#include "core/geometry/pose2.hpp"
#include "core/scan/laser_scan.hpp"

namespace splam::host::io {

enum class BeamAngleConvention {
  kCarmenStep,  // n even: step 180/n deg from -90 deg (CARMEN, GMapping)
  kEvenSpread,  // n even: step 180/(n-1) deg from -90 to +90 (Censi's CSM)
};

struct CarmenSettings {
  BeamAngleConvention angles = BeamAngleConvention::kCarmenStep;
  double fov_rad = 3.14159265358979323846;  // FLASER beams span 180 deg
  double no_return_threshold_m = 50.0;       // >= this: kBeamNoReturn
  double range_min_m = 0.01;                 // below: kBeamOutOfRange
  // A laser line stamped t was measured at the odometry's time t - this (the laser's stamp comes
  // after the scan's transfer and processing): splam-offline looks the odometry up there.
  double laser_latency_s = 0.0;
  // > 0: splam-offline learns the latency in [0, this] from the run (eval/laser_latency.hpp),
  // starting from laser_latency_s.
  double laser_latency_max_s = 0.0;
  // Scans of 0.5 deg steps or finer are two interlaced sweeps (a SICK LMS 2xx makes its 0.5 deg
  // mode from two 1 deg sweeps one revolution apart): the odd beams' delay (0 = one sweep).
  double half_degree_interlace_s = 0.0;
  std::optional<double> laser_offset_x_m;    // nullopt: PARAM line, else file name
  // A log whose malformed lines are more than this share of the lines read is refused (next()
  // returns false, error() says why): checked at every line once kMinLinesForShare lines have been
  // read (a few bad lines at the start do not refuse a log), and at the end. 1: never refused.
  double max_bad_line_share = 0.05;
};

/// The offset along x the data README gives for a log, from its file name (0 when unknown).
double laser_offset_from_file_name(const std::filesystem::path& path);

enum class CarmenKind : std::uint8_t { kFlaser, kRobotLaser, kOdom, kParam };

/// Timestamp as written in the log: text kept for output, ns parsed exactly from the text.
struct CarmenStamp {
  std::array<char, 40> text{};  // NUL-terminated
  std::int64_t ns = 0;
  double s = 0.0;
  std::string_view view() const { return std::string_view(text.data()); }
};

struct CarmenRecord {
  CarmenKind kind = CarmenKind::kFlaser;
  std::uint64_t line_number = 0;   // 1-based
  std::uint64_t line_offset = 0;   // byte offset of the line start in the decompressed stream
  std::uint32_t line_length = 0;   // bytes including the line end
  // Byte range (relative to the line start) of the six pose fields of a FLASER line, from the first
  // character of the first field to one past the last of the sixth; 0,0 for other records.
  std::uint32_t pose_fields_begin = 0;
  std::uint32_t pose_fields_end = 0;

  // FLASER: pose = first triple (CARMEN's laser-pose slot), odom = second (raw odometry slot).
  // ROBOTLASER1: pose = laser_pose, odom = robot_pose. ODOM: odom = the pose; tv/rv/accel.
  core::LaserScan scan;            // FLASER, ROBOTLASER1
  core::Pose2 pose;
  core::Pose2 odom;
  double tv_mps = 0.0, rv_radps = 0.0, accel_mps2 = 0.0;
  CarmenStamp ipc_timestamp;
  double logger_timestamp_s = 0.0;
  std::string param_name, param_value;  // PARAM
};

struct CarmenIssue {
  std::string file;
  std::uint64_t line_number = 0;
  std::string message;
  std::string to_string() const;  // "file:line: message"
};

class CarmenReader {
 public:
  explicit CarmenReader(CarmenSettings settings = {});
  ~CarmenReader();
  CarmenReader(const CarmenReader&) = delete;
  CarmenReader& operator=(const CarmenReader&) = delete;

  /// Opens a log; false (and error()) when it cannot be read.
  bool open(const std::filesystem::path& path);
  /// The next FLASER/ROBOTLASER1/ODOM/PARAM record; false at the end. Malformed lines are recorded in
  /// issues() and skipped; past settings().max_bad_line_share of them the log is refused: false
  /// from then on, refused() and error() ("LOG: 412 of 2000 lines malformed (20.6 %), more than
  /// max_bad_line_share 0.05; first at line 17: <message>").
  bool next(CarmenRecord& out);
  void close();

  /// Why open() failed, or why the log was refused.
  const std::string& error() const { return error_; }
  /// True once the log has been refused for its share of malformed lines.
  bool refused() const { return refused_; }
  const std::vector<CarmenIssue>& issues() const { return issues_; }  // first kMaxIssues kept
  std::uint64_t issue_count() const { return issue_count_; }
  /// Lines with at least one issue (a line's issues count once), the numerator of the share.
  std::uint64_t bad_line_count() const { return bad_lines_; }
  static constexpr std::size_t kMaxIssues = 200;
  static constexpr std::uint64_t kMinLinesForShare = 200;

  /// The laser offset in force and where it came from ("given", "PARAM", "file name").
  double laser_offset_x_m() const { return laser_offset_x_m_; }
  const std::string& laser_offset_source() const { return laser_offset_source_; }
  const CarmenSettings& settings() const { return settings_; }
  const std::filesystem::path& path() const { return path_; }

  /// Counts of records read so far.
  std::uint64_t flaser_count() const { return flaser_count_; }
  std::uint64_t odom_count() const { return odom_count_; }
  std::uint64_t lines() const { return line_number_; }
  /// Bytes of the file consumed so far (compressed bytes for gzip): for progress against the size.
  std::int64_t file_offset() const;

 private:
  bool read_line();
  void tokenize();
  void issue(const std::string& message);
  /// One line into `out`; false for a line that gives no record (skipped or malformed).
  bool parse_line(CarmenRecord& out);
  /// Refuses the log (refused(), error()) when its malformed lines are past the share; true when
  /// refused.
  bool check_share();
  bool parse_flaser(CarmenRecord& out);
  bool parse_robotlaser(CarmenRecord& out);
  bool parse_odom(CarmenRecord& out);
  bool parse_param(CarmenRecord& out);
  bool number(std::size_t token, double& v, const char* what);
  bool stamp(std::size_t token, CarmenStamp& s);
  void fill_scan(core::LaserScan& scan, std::size_t first_token, std::size_t n, double angle_min_rad,
                 double step_rad);

  CarmenSettings settings_;
  gzFile file_ = nullptr;
  std::filesystem::path path_;
  std::string error_;
  std::string line_;
  std::vector<std::array<std::uint32_t, 2>> tokens_;  // [begin, end) into line_
  std::vector<CarmenIssue> issues_;
  std::uint64_t issue_count_ = 0;
  std::uint64_t bad_lines_ = 0;
  std::uint64_t last_bad_line_ = 0;  // line_number_ of the last line counted in bad_lines_
  bool refused_ = false;
  bool end_checked_ = false;
  std::uint64_t line_number_ = 0;
  std::uint64_t offset_ = 0;
  std::uint64_t line_offset_ = 0;
  std::uint64_t flaser_count_ = 0, odom_count_ = 0, laser_count_ = 0;
  double laser_offset_x_m_ = 0.0;
  std::string laser_offset_source_;
  bool offset_from_param_ = false;
  bool read_error_ = false;
  std::array<char, 65536> chunk_{};
};

/// Parses "123.456789" into integer nanoseconds exactly (up to 9 fraction digits; more are cut).
bool parse_stamp_ns(std::string_view text, std::int64_t& ns);

}  // namespace splam::host::io
