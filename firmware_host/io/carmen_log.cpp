#include "firmware_host/io/carmen_log.hpp"

#include <algorithm>
#include <charconv>
#include <cmath>
#include <cstdio>
#include <cstring>
#include <numbers>

namespace splam::host::io {

namespace {

std::string lower(std::string s) {
  for (char& c : s) c = static_cast<char>(std::tolower(static_cast<unsigned char>(c)));
  return s;
}

bool parse_double(std::string_view t, double& v) {
  // from_chars rejects a leading '+', which some writers emit.
  if (!t.empty() && t.front() == '+') t.remove_prefix(1);
  const auto [p, ec] = std::from_chars(t.data(), t.data() + t.size(), v);
  return ec == std::errc() && p == t.data() + t.size() && std::isfinite(v);
}

}  // namespace

double laser_offset_from_file_name(const std::filesystem::path& path) {
  const std::string name = lower(path.filename().string());
  if (name.find("clinic") != std::string::npos) return 0.22;
  if (name.find("fr079") != std::string::npos || name.find("freiburg-079") != std::string::npos ||
      name.find("fr-079") != std::string::npos || name.find("freiburg079") != std::string::npos)
    return -0.04;
  return 0.0;
}

bool parse_stamp_ns(std::string_view t, std::int64_t& ns) {
  if (t.empty()) return false;
  bool negative = false;
  if (t.front() == '-' || t.front() == '+') {
    negative = t.front() == '-';
    t.remove_prefix(1);
  }
  const std::size_t dot = t.find('.');
  const std::string_view whole = t.substr(0, dot);
  std::string_view frac = dot == std::string_view::npos ? std::string_view() : t.substr(dot + 1);
  if (whole.empty() && frac.empty()) return false;
  std::int64_t s = 0;
  if (!whole.empty()) {
    const auto [p, ec] = std::from_chars(whole.data(), whole.data() + whole.size(), s);
    if (ec != std::errc() || p != whole.data() + whole.size() || s > 9'000'000'000LL) return false;
  }
  std::int64_t f = 0;
  int digits = 0;
  for (char c : frac) {
    if (c < '0' || c > '9') return false;
    if (digits < 9) {
      f = f * 10 + (c - '0');
      ++digits;
    }
  }
  for (; digits < 9; ++digits) f *= 10;
  ns = s * 1'000'000'000LL + f;
  if (negative) ns = -ns;
  return true;
}

std::string CarmenIssue::to_string() const {
  return file + ":" + std::to_string(line_number) + ": " + message;
}

CarmenReader::CarmenReader(CarmenSettings settings) : settings_(std::move(settings)) {
  line_.reserve(16384);
  tokens_.reserve(2048);
}

CarmenReader::~CarmenReader() { close(); }

void CarmenReader::close() {
  if (file_ != nullptr) gzclose(file_);
  file_ = nullptr;
}

bool CarmenReader::open(const std::filesystem::path& path) {
  close();
  path_ = path;
  error_.clear();
  issues_.clear();
  issue_count_ = bad_lines_ = last_bad_line_ = line_number_ = offset_ = line_offset_ = 0;
  refused_ = end_checked_ = false;
  flaser_count_ = odom_count_ = laser_count_ = 0;
  offset_from_param_ = false;
  read_error_ = false;
  if (settings_.laser_offset_x_m) {
    laser_offset_x_m_ = *settings_.laser_offset_x_m;
    laser_offset_source_ = "given";
  } else {
    laser_offset_x_m_ = laser_offset_from_file_name(path);
    laser_offset_source_ = "file name";
  }
  file_ = gzopen(path.c_str(), "rb");
  if (file_ == nullptr) {
    error_ = "cannot open CARMEN log " + path.string() + ": " + std::strerror(errno);
    return false;
  }
  gzbuffer(file_, 256 * 1024);
  return true;
}

std::int64_t CarmenReader::file_offset() const {
  return file_ != nullptr ? static_cast<std::int64_t>(gzoffset(file_)) : 0;
}

bool CarmenReader::read_line() {
  line_.clear();
  line_offset_ = offset_;
  while (true) {
    if (gzgets(file_, chunk_.data(), static_cast<int>(chunk_.size())) == nullptr) {
      int err = 0;
      const char* msg = gzerror(file_, &err);
      if (err != Z_OK && err != Z_STREAM_END && !read_error_) {
        // A truncated gzip stream: keep what was read, report once.
        read_error_ = true;
        issue(std::string("read error after line ") + std::to_string(line_number_) + ": " + msg);
      }
      return !line_.empty();
    }
    const std::size_t n = std::strlen(chunk_.data());
    line_.append(chunk_.data(), n);
    offset_ += n;
    if (n > 0 && chunk_[n - 1] == '\n') return true;
  }
}

void CarmenReader::tokenize() {
  tokens_.clear();
  const std::size_t n = line_.size();
  std::size_t i = 0;
  while (i < n) {
    while (i < n && std::isspace(static_cast<unsigned char>(line_[i]))) ++i;
    if (i >= n) break;
    const std::size_t b = i;
    while (i < n && !std::isspace(static_cast<unsigned char>(line_[i]))) ++i;
    tokens_.push_back({static_cast<std::uint32_t>(b), static_cast<std::uint32_t>(i)});
  }
}

void CarmenReader::issue(const std::string& message) {
  ++issue_count_;
  if (bad_lines_ == 0 || last_bad_line_ != line_number_) {  // a line's issues count once
    ++bad_lines_;
    last_bad_line_ = line_number_;
  }
  if (issues_.size() < kMaxIssues) issues_.push_back({path_.string(), line_number_, message});
}

bool CarmenReader::number(std::size_t token, double& v, const char* what) {
  if (token >= tokens_.size()) {
    issue(std::string("missing ") + what);
    return false;
  }
  const auto [b, e] = tokens_[token];
  const std::string_view t(line_.data() + b, e - b);
  if (!parse_double(t, v)) {
    issue(std::string("bad ") + what + " '" + std::string(t) + "' (field " + std::to_string(token + 1) + ")");
    return false;
  }
  return true;
}

bool CarmenReader::stamp(std::size_t token, CarmenStamp& s) {
  if (token >= tokens_.size()) {
    issue("missing ipc_timestamp");
    return false;
  }
  const auto [b, e] = tokens_[token];
  const std::string_view t(line_.data() + b, e - b);
  if (t.size() >= s.text.size() || !parse_stamp_ns(t, s.ns) || !parse_double(t, s.s)) {
    // Exponent notation ("1.57774e-52", seen in GMapping-corrected ODOM lines): via the double.
    if (t.size() < s.text.size() && parse_double(t, s.s) && std::abs(s.s) < 9.0e9 &&
        t.find_first_of("eE") != std::string_view::npos) {
      s.ns = std::llround(s.s * 1e9);
      std::memcpy(s.text.data(), t.data(), t.size());
      s.text[t.size()] = '\0';
      return true;
    }
    issue("bad ipc_timestamp '" + std::string(t) + "' (field " + std::to_string(token + 1) + ")");
    return false;
  }
  std::memcpy(s.text.data(), t.data(), t.size());
  s.text[t.size()] = '\0';
  return true;
}

void CarmenReader::fill_scan(core::LaserScan& scan, std::size_t first, std::size_t n, double angle_min_rad,
                             double step_rad) {
  scan.beam_count = static_cast<std::uint32_t>(n);
  scan.geometry.angle_min_rad = angle_min_rad;
  scan.geometry.angle_step_rad = step_rad;
  scan.geometry.range_min_m = settings_.range_min_m;
  scan.geometry.range_max_m = settings_.no_return_threshold_m;
  scan.geometry.beam_period_s = 0.0;
  constexpr double kHalfDegreeRad = 0.75 * std::numbers::pi / 180.0;  // between 0.5 and 1 deg
  scan.geometry.interlace_delay_s = std::abs(step_rad) < kHalfDegreeRad ? settings_.half_degree_interlace_s : 0.0;
  for (std::size_t i = 0; i < n; ++i) {
    const auto [b, e] = tokens_[first + i];
    double r = 0.0;
    parse_double(std::string_view(line_.data() + b, e - b), r);  // validated by the caller
    scan.range_m[i] = static_cast<float>(r);
    if (r >= settings_.no_return_threshold_m)
      scan.code[i] = core::kBeamNoReturn;
    else if (r < settings_.range_min_m)
      scan.code[i] = core::kBeamOutOfRange;
    else
      scan.code[i] = core::kBeamValid;
  }
}

bool CarmenReader::parse_flaser(CarmenRecord& out) {
  double nd = 0.0;
  if (!number(1, nd, "beam count")) return false;
  if (nd < 1 || nd > static_cast<double>(core::kMaxBeams) || nd != std::floor(nd)) {
    issue("FLASER beam count " + std::to_string(nd) + " outside 1.." + std::to_string(core::kMaxBeams));
    return false;
  }
  const std::size_t n = static_cast<std::size_t>(nd);
  // FLASER n r1..rn x y th ox oy oth ipc_timestamp host logger_timestamp
  if (tokens_.size() < 2 + n + 6 + 3) {
    issue("FLASER with " + std::to_string(n) + " beams needs " + std::to_string(2 + n + 9) + " fields, has " +
          std::to_string(tokens_.size()));
    return false;
  }
  for (std::size_t i = 0; i < n; ++i) {
    double r;
    if (!number(2 + i, r, "range")) return false;
  }
  double p[6];
  static const char* kNames[6] = {"x", "y", "theta", "odom_x", "odom_y", "odom_theta"};
  for (int k = 0; k < 6; ++k)
    if (!number(2 + n + k, p[k], kNames[k])) return false;
  if (!stamp(2 + n + 6, out.ipc_timestamp)) return false;
  double logger = 0.0;
  if (!number(2 + n + 8, logger, "logger_timestamp")) return false;

  const double fov = settings_.fov_rad;
  const double step = (n % 2 == 1 || settings_.angles == BeamAngleConvention::kEvenSpread)
                          ? (n > 1 ? fov / static_cast<double>(n - 1) : 0.0)
                          : fov / static_cast<double>(n);
  fill_scan(out.scan, 2, n, -fov / 2.0, step);
  out.kind = CarmenKind::kFlaser;
  out.pose = {p[0], p[1], core::wrap_angle(p[2])};
  out.odom = {p[3], p[4], core::wrap_angle(p[5])};
  out.logger_timestamp_s = logger;
  out.pose_fields_begin = tokens_[2 + n][0];
  out.pose_fields_end = tokens_[2 + n + 5][1];
  out.scan.stamp_ns = out.ipc_timestamp.ns;
  out.scan.sequence = laser_count_++;
  ++flaser_count_;
  return true;
}

bool CarmenReader::parse_robotlaser(CarmenRecord& out) {
  // ROBOTLASER1 type start_angle fov resolution max_range accuracy remission_mode n r1..rn
  //   m rem1..remm laser_x laser_y laser_th robot_x robot_y robot_th tv rv fwd_safety side_safety
  //   turn_axis ipc_timestamp host logger_timestamp
  double head[7];
  static const char* kNames[7] = {"laser_type", "start_angle", "field_of_view", "angular_resolution",
                                  "maximum_range", "accuracy", "remission_mode"};
  for (int k = 0; k < 7; ++k)
    if (!number(1 + k, head[k], kNames[k])) return false;
  double nd = 0.0;
  if (!number(8, nd, "beam count")) return false;
  if (nd < 1 || nd > static_cast<double>(core::kMaxBeams) || nd != std::floor(nd)) {
    issue("ROBOTLASER1 beam count outside 1.." + std::to_string(core::kMaxBeams));
    return false;
  }
  const std::size_t n = static_cast<std::size_t>(nd);
  for (std::size_t i = 0; i < n; ++i) {
    double r;
    if (!number(9 + i, r, "range")) return false;
  }
  double md = 0.0;
  if (!number(9 + n, md, "remission count")) return false;
  if (md < 0 || md != std::floor(md) || md > 100000) {
    issue("bad ROBOTLASER1 remission count");
    return false;
  }
  const std::size_t base = 10 + n + static_cast<std::size_t>(md);
  if (tokens_.size() < base + 14) {
    issue("ROBOTLASER1 needs " + std::to_string(base + 14) + " fields, has " + std::to_string(tokens_.size()));
    return false;
  }
  double p[11];
  for (int k = 0; k < 11; ++k)
    if (!number(base + k, p[k], "pose/velocity field")) return false;
  if (!stamp(base + 11, out.ipc_timestamp)) return false;
  double logger = 0.0;
  if (!number(base + 13, logger, "logger_timestamp")) return false;
  fill_scan(out.scan, 9, n, head[1], head[3]);
  out.kind = CarmenKind::kRobotLaser;
  out.pose = {p[0], p[1], core::wrap_angle(p[2])};
  out.odom = {p[3], p[4], core::wrap_angle(p[5])};
  out.tv_mps = p[6];
  out.rv_radps = p[7];
  out.logger_timestamp_s = logger;
  out.scan.stamp_ns = out.ipc_timestamp.ns;
  out.scan.sequence = laser_count_++;
  return true;
}

bool CarmenReader::parse_odom(CarmenRecord& out) {
  // ODOM x y theta tv rv accel ipc_timestamp host logger_timestamp
  if (tokens_.size() < 10) {
    issue("ODOM needs 10 fields, has " + std::to_string(tokens_.size()));
    return false;
  }
  double p[6];
  static const char* kNames[6] = {"x", "y", "theta", "tv", "rv", "accel"};
  for (int k = 0; k < 6; ++k)
    if (!number(1 + k, p[k], kNames[k])) return false;
  if (!stamp(7, out.ipc_timestamp)) return false;
  double logger = 0.0;
  if (!number(9, logger, "logger_timestamp")) return false;
  out.kind = CarmenKind::kOdom;
  out.odom = {p[0], p[1], core::wrap_angle(p[2])};
  out.pose = out.odom;
  out.tv_mps = p[3];
  out.rv_radps = p[4];
  out.accel_mps2 = p[5];
  out.logger_timestamp_s = logger;
  ++odom_count_;
  return true;
}

bool CarmenReader::parse_param(CarmenRecord& out) {
  if (tokens_.size() < 3) {
    issue("PARAM needs a name and a value");
    return false;
  }
  out.kind = CarmenKind::kParam;
  out.param_name.assign(line_, tokens_[1][0], tokens_[1][1] - tokens_[1][0]);
  out.param_value.assign(line_, tokens_[2][0], tokens_[2][1] - tokens_[2][0]);
  if (out.param_name == "robot_frontlaser_offset" && !settings_.laser_offset_x_m && !offset_from_param_) {
    double v = 0.0;
    if (parse_double(out.param_value, v)) {
      laser_offset_x_m_ = v;
      laser_offset_source_ = "PARAM";
      offset_from_param_ = true;
    } else {
      issue("bad robot_frontlaser_offset '" + out.param_value + "'");
    }
  }
  return true;
}

bool CarmenReader::next(CarmenRecord& out) {
  if (file_ == nullptr || refused_) return false;
  while (read_line()) {
    ++line_number_;
    const bool got = parse_line(out);
    // The share is checked at every line once enough have been read, before the line's record is
    // handed out: a refused log gives nothing more.
    if (line_number_ >= kMinLinesForShare && check_share()) return false;
    if (!got) continue;
    out.line_number = line_number_;
    out.line_offset = line_offset_;
    out.line_length = static_cast<std::uint32_t>(line_.size());
    return true;
  }
  if (!end_checked_) {  // the end: the whole log's share, a short log's too
    end_checked_ = true;
    check_share();
  }
  return false;
}

bool CarmenReader::parse_line(CarmenRecord& out) {
  tokenize();
  if (tokens_.empty()) return false;
  const std::string_view head(line_.data() + tokens_[0][0], tokens_[0][1] - tokens_[0][0]);
  if (head.front() == '#') return false;
  out.pose_fields_begin = out.pose_fields_end = 0;
  if (head == "FLASER") return parse_flaser(out);
  if (head == "ODOM") return parse_odom(out);
  if (head == "ROBOTLASER1") return parse_robotlaser(out);
  if (head == "PARAM") return parse_param(out);
  return false;  // other messages (NEFF, SYNC, RLASER, TRUEPOS, ...) are not used
}

bool CarmenReader::check_share() {
  if (refused_) return true;
  if (bad_lines_ == 0) return false;
  const std::uint64_t lines = std::max(line_number_, bad_lines_);  // a read error before any line
  const double share = static_cast<double>(bad_lines_) / static_cast<double>(lines);
  if (!(share > settings_.max_bad_line_share)) return false;
  refused_ = true;
  char buf[200];
  std::snprintf(buf, sizeof buf, "%llu of %llu lines malformed (%.1f %%), more than max_bad_line_share %g",
                static_cast<unsigned long long>(bad_lines_), static_cast<unsigned long long>(lines), 100.0 * share,
                settings_.max_bad_line_share);
  error_ = path_.string() + ": " + buf;
  if (!issues_.empty())
    error_ += "; first at line " + std::to_string(issues_.front().line_number) + ": " + issues_.front().message;
  return true;
}

}  // namespace splam::host::io
