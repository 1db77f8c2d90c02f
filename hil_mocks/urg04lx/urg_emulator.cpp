#include "hil_mocks/urg04lx/urg_emulator.hpp"

#include <algorithm>
#include <cmath>
#include <cstdio>
#include <limits>
#include <numbers>

#include "hil_mocks/world/world.hpp"

namespace splam::hil {

namespace {

constexpr std::uint32_t kTimerModulus = 1u << 24;
constexpr double kStepRad = 2.0 * std::numbers::pi / UrgEmulator::kAres;
constexpr int kCodeOthers = 6;       // URG-04LX error code "others" (used for grazing beams)

}  // namespace

namespace {
/// A real wall's end is a face the beam meets head on; the world's walls have no thickness, so
/// seen end on they would give only grazing beams and stand invisible in front of the robot (it
/// touched such ends in office and corridors). Hits this close to an open wall's end count as the
/// end face: measured, not dropped.
constexpr double kWallEndFace_m = 0.05;
}  // namespace

bool UrgEmulator::near_wall_end(const RayHit& hit, const core::Vec2& origin, double angle_rad) const {
  if (world_ == nullptr || hit.element < 0 || hit.element >= static_cast<int>(world_->elements().size())) return false;
  const WallElement& e = world_->elements()[static_cast<std::size_t>(hit.element)];
  if ((e.type != WallType::kSegment && e.type != WallType::kPolyline) || e.closed || e.points.size() < 2) return false;
  const core::Vec2 p = origin + hit.range_m * core::Vec2(std::cos(angle_rad), std::sin(angle_rad));
  return (p - e.points.front()).norm() < kWallEndFace_m || (p - e.points.back()).norm() < kWallEndFace_m;
}

namespace {
constexpr int kCodeNeighbours = 7;   // "preceding and succeeding steps have errors"
constexpr int kCodeNotMeasurable = 19;  // steps outside AMIN..AMAX
constexpr std::size_t kMaxCommandLine = 128;
constexpr std::size_t kMaxBacklogFrames = 10;

bool all_digits(std::string_view s) {
  if (s.empty()) return false;
  for (char c : s)
    if (c < '0' || c > '9') return false;
  return true;
}

int to_int(std::string_view s) {
  int v = 0;
  for (char c : s) v = v * 10 + (c - '0');
  return v;
}

// The emulator's own SCIP character encoder: n chars of 6 bits, most significant first.
void put_encoded(std::string& out, std::uint32_t value, int n) {
  for (int i = n - 1; i >= 0; --i) out.push_back(static_cast<char>(((value >> (6 * i)) & 0x3F) + 0x30));
}

void put_sum_line(std::string& out, std::string_view content) {
  out.append(content);
  out.push_back(urg_sum(content));
  out.push_back('\n');
}

// VV/PP/II line: the sum covers KEY:value, not the ';'.
void put_key_value(std::string& out, std::string_view kv) {
  out.append(kv);
  out.push_back(';');
  out.push_back(urg_sum(kv));
  out.push_back('\n');
}

std::string two_digits(int v) {
  char b[4];
  std::snprintf(b, sizeof b, "%02d", v);
  return b;
}

bool tag_chars_ok(std::string_view tag) {
  for (char c : tag) {
    const bool ok = (c >= '0' && c <= '9') || (c >= 'A' && c <= 'Z') || (c >= 'a' && c <= 'z') || c == ' ' ||
                    c == '.' || c == '_' || c == '+' || c == '@';
    if (!ok) return false;
  }
  return true;
}

}  // namespace

char urg_sum(std::string_view bytes) {
  unsigned s = 0;
  for (unsigned char c : bytes) s += c;
  return static_cast<char>((s & 0x3F) + 0x30);
}

UrgEmulator::UrgEmulator(UrgEmulatorConfig config, const World* world, PoseAt pose_at, rt::TimeNs power_on_ns)
    : config_(std::move(config)), world_(world), pose_at_(std::move(pose_at)), rng_(config_.seed) {
  if (!pose_at_) pose_at_ = [](rt::TimeNs) { return core::Pose2{}; };
  power_cycle(power_on_ns);
}

void UrgEmulator::power_cycle(rt::TimeNs now_ns) {
  power_on_ns_ = now_ns;
  last_now_ns_ = now_ns;
  timer_zero_ns_ = now_ns - config_.timer_phase_ns % rt::kNsPerMs;
  timer_base_ms_ = config_.timer_start_ms % kTimerModulus;
  scip2_ = !config_.boot_in_scip11;
  laser_on_ = false;
  tm_adjust_ = false;
  md_ = Stream{};
  gets_.clear();
  in_line_.clear();
  out_.clear();
  bit_rate_ = 19200;
  motor_level_ = 0;
  sensitivity_ = 0;
  if (hw_cleared_by_reset_) hw_status_ = 0;
  hw_reported_ = false;
}

std::uint32_t UrgEmulator::timer_ms(rt::TimeNs t_ns) const {
  const double elapsed_ms = static_cast<double>(t_ns - timer_zero_ns_) * (1.0 + config_.clock_drift_ppm * 1e-6) /
                            static_cast<double>(rt::kNsPerMs);
  const auto ticks = static_cast<std::int64_t>(std::floor(elapsed_ms));
  const std::int64_t v = (static_cast<std::int64_t>(timer_base_ms_) + ticks) % kTimerModulus;
  return static_cast<std::uint32_t>(v < 0 ? v + kTimerModulus : v);
}

rt::TimeNs UrgEmulator::step_time_ns(std::uint64_t k, int step) const {
  return scan_start_ns(k) + kScanPeriodNs * step / kAres;
}

rt::TimeNs UrgEmulator::frame_due_ns(std::uint64_t k, int end_step) const {
  return step_time_ns(k, end_step + 1) + config_.output_latency_ns;
}

std::uint64_t UrgEmulator::first_scan_after(rt::TimeNs t_ns) const {
  if (t_ns <= power_on_ns_) return 0;
  return static_cast<std::uint64_t>((t_ns - power_on_ns_ + kScanPeriodNs - 1) / kScanPeriodNs);
}

bool UrgEmulator::firmware_at_least(int major, int minor) const {
  int ma = 0, mi = 0;
  if (std::sscanf(config_.firmware.c_str(), "%d.%d", &ma, &mi) != 2) return false;
  return ma > major || (ma == major && mi >= minor);
}

void UrgEmulator::inject_hardware_trouble(int status, bool cleared_by_reset) {
  hw_status_ = std::clamp(status, 50, 97);
  hw_cleared_by_reset_ = cleared_by_reset;
  hw_reported_ = false;
}

void UrgEmulator::clear_hardware_trouble() {
  hw_status_ = 0;
  hw_cleared_by_reset_ = true;
}

void UrgEmulator::receive(std::string_view bytes, rt::TimeNs now_ns) {
  // Frames due before the command arrived go out first, as on the wire.
  step(now_ns);
  for (char c : bytes) {
    if (c == '\n' || c == '\r') {
      if (!in_line_.empty()) {
        const std::string line = std::move(in_line_);
        in_line_.clear();
        execute(line, now_ns);
      }
      continue;
    }
    if (in_line_.size() < kMaxCommandLine) in_line_.push_back(c);
  }
}

std::string UrgEmulator::take_output() {
  std::string out;
  out.swap(out_);
  return out;
}

void UrgEmulator::reply(std::string_view echo, std::string_view status, std::string_view body) {
  if (stalled_) return;
  out_.append(echo);
  out_.push_back('\n');
  put_sum_line(out_, status);
  out_.append(body);
  out_.push_back('\n');
}

void UrgEmulator::stop_stream() {
  md_.active = false;
  gets_.clear();
}

void UrgEmulator::execute(std::string_view line, rt::TimeNs now_ns) {
  ++commands_;
  if (stalled_) return;
  const std::string_view echo = line;
  std::string_view body = line, tag;
  if (const auto semi = line.find(';'); semi != std::string_view::npos) {
    body = line.substr(0, semi);
    tag = line.substr(semi + 1);
  }
  if (!scip2_) {
    // SCIP 1.1 knows nothing of SCIP 2.0 commands; it answers with a one-char status.
    if (body == "SCIP2.0") {
      scip2_ = true;
      out_.append("SCIP2.0\n0\n\n");
    } else {
      out_.append(echo);
      out_.append("\nE\n\n");
    }
    return;
  }
  if (!tag.empty() || line.find(';') != std::string_view::npos) {
    if (tag.size() > 16) return reply(echo, "0G");
    if (!tag_chars_ok(tag)) return reply(echo, "0H");
  }
  if (body == "SCIP2.0") return reply(echo, "0E");  // already in SCIP 2.0
  if (body.size() < 2) return reply(echo, "0E");
  const std::string_view cmd = body.substr(0, 2), params = body.substr(2);
  // In time-adjust mode only TM is accepted (the refusal's code: docs/interop.md).
  if (tm_adjust_ && cmd != "TM") return reply(echo, config_.time_adjust_refusal);

  if (cmd == "VV" || cmd == "PP" || cmd == "II") {
    if (!params.empty()) return reply(echo, "0C");
    return cmd_key_values(echo, cmd);
  }
  if (cmd == "BM") {
    if (!params.empty()) return reply(echo, "0C");
    if (hw_status_ != 0) return reply(echo, "01");
    if (laser_on_) return reply(echo, "02");
    laser_on_ = true;
    return reply(echo, "00");
  }
  if (cmd == "QT") {
    if (!params.empty()) return reply(echo, "0C");
    stop_stream();
    laser_on_ = false;
    return reply(echo, "00");
  }
  if (cmd == "RS") {
    if (!params.empty()) return reply(echo, "0C");
    stop_stream();
    laser_on_ = false;
    tm_adjust_ = false;
    timer_zero_ns_ = now_ns;
    timer_base_ms_ = 0;
    bit_rate_ = 19200;
    motor_level_ = 0;
    sensitivity_ = 0;
    if (hw_status_ != 0 && hw_cleared_by_reset_) hw_status_ = 0;
    hw_reported_ = false;
    return reply(echo, "00");
  }
  if (cmd == "TM") return cmd_tm(echo, params, now_ns);
  if (cmd == "SS") return cmd_ss(echo, params);
  if (cmd == "CR") return cmd_cr(echo, params);
  if (cmd == "HS") return cmd_hs(echo, params);
  if (cmd == "DB") return cmd_db(echo, params);
  if (cmd == "MD" || cmd == "MS" || cmd == "GD" || cmd == "GS") return cmd_scan(echo, cmd, params, now_ns);
  return reply(echo, "0E");
}

void UrgEmulator::cmd_key_values(std::string_view echo, std::string_view cmd) {
  std::string b;
  if (cmd == "VV") {
    put_key_value(b, "VEND:Hokuyo Automatic Co.,Ltd.");
    put_key_value(b, "PROD:SOKUIKI Sensor URG-04LX");
    put_key_value(b, "FIRM:" + config_.firmware);
    put_key_value(b, "PROT:SCIP 2.0");
    put_key_value(b, "SERI:" + config_.serial);
  } else if (cmd == "PP") {
    put_key_value(b, "MODL:URG-04LX(Hokuyo Automatic Co.,Ltd.)");
    put_key_value(b, "DMIN:" + std::to_string(kDminMm));
    put_key_value(b, "DMAX:" + std::to_string(kDmaxMm));
    put_key_value(b, "ARES:" + std::to_string(kAres));
    put_key_value(b, "AMIN:" + std::to_string(kAmin));
    put_key_value(b, "AMAX:" + std::to_string(kAmax));
    put_key_value(b, "AFRT:" + std::to_string(kAfrt));
    put_key_value(b, "SCAN:600");
  } else {
    // The clock is not moved here: II reports the time of the last step() / receive().
    char time_hex[16];
    std::snprintf(time_hex, sizeof time_hex, "%06X", static_cast<unsigned>(timer_ms(last_now_ns_)));
    put_key_value(b, "MODL:URG-04LX(Hokuyo Automatic Co.,Ltd.)");
    put_key_value(b, laser_on_ ? "LASR:ON" : "LASR:OFF");
    put_key_value(b, motor_level_ == 0 ? std::string("SCSP:Initial(600[rpm])<-Default setting by user")
                                       : "SCSP:Level " + std::to_string(motor_level_));
    put_key_value(b, md_.active ? "MESM:Measuring" : "MESM:IDLE");
    put_key_value(b, bit_rate_ == 19200 ? std::string("SBPS:19200[bps]<-Default setting by user")
                                        : "SBPS:" + std::to_string(bit_rate_) + "[bps]");
    put_key_value(b, std::string("TIME:") + time_hex);
    put_key_value(b, hw_status_ == 0 ? "STAT:Sensor works well." : "STAT:Hardware trouble.");
  }
  reply(echo, "00", b);
}

void UrgEmulator::cmd_tm(std::string_view echo, std::string_view params, rt::TimeNs now_ns) {
  if (params.size() != 1) return reply(echo, "0C");
  if (params[0] < '0' || params[0] > '2') return reply(echo, "01");
  if (params[0] == '0') {
    if (tm_adjust_) return reply(echo, "02");
    tm_adjust_ = true;
    stop_stream();
    laser_on_ = false;
    return reply(echo, "00");
  }
  if (params[0] == '1') {
    if (!tm_adjust_) return reply(echo, "04");
    std::string t;
    put_encoded(t, timer_ms(now_ns), 4);
    std::string b;
    put_sum_line(b, t);
    return reply(echo, "00", b);
  }
  if (!tm_adjust_) return reply(echo, "03");
  tm_adjust_ = false;
  return reply(echo, "00");
}

void UrgEmulator::cmd_ss(std::string_view echo, std::string_view params) {
  if (params.size() != 6) return reply(echo, "0C");
  if (!all_digits(params)) return reply(echo, "01");
  const int rate = to_int(params);
  static constexpr int kRates[] = {19200, 38400, 57600, 115200, 250000, 500000, 750000};
  if (std::find(std::begin(kRates), std::end(kRates), rate) == std::end(kRates)) return reply(echo, "02");
  if (rate == bit_rate_) return reply(echo, "03");
  bit_rate_ = rate;  // over USB the line speed does not change
  reply(echo, "00");
}

void UrgEmulator::cmd_cr(std::string_view echo, std::string_view params) {
  if (params.size() != 2) return reply(echo, "0C");
  if (!all_digits(params)) return reply(echo, "01");
  int level = to_int(params);
  if (!(level <= 10 || level == 99)) return reply(echo, "02");
  if (level == 99) level = 0;
  if (level == motor_level_) return reply(echo, "03");
  motor_level_ = level;  // the emulated motor keeps 600 rpm at every level
  reply(echo, "00");
}

void UrgEmulator::cmd_hs(std::string_view echo, std::string_view params) {
  if (!firmware_at_least(3, 2)) return reply(echo, "03");  // FW < 3.2.00: not supported
  if (params.size() != 1) return reply(echo, "0C");
  if (params[0] != '0' && params[0] != '1') return reply(echo, "01");
  const int mode = params[0] - '0';
  if (mode == sensitivity_) return reply(echo, "02");
  sensitivity_ = mode;
  reply(echo, "00");
}

void UrgEmulator::cmd_db(std::string_view echo, std::string_view params) {
  if (!firmware_at_least(3, 3)) return reply(echo, "0E");  // DB exists from FW 3.3.00
  if (params.size() != 2) return reply(echo, "0C");
  if (!all_digits(params)) return reply(echo, "01");
  const int code = to_int(params);
  if (code == 10) {
    clear_hardware_trouble();
    return reply(echo, "00");
  }
  if (code < 1 || code > 5) return reply(echo, "01");
  reply(echo, "00");
  inject_hardware_trouble(50, true);
}

void UrgEmulator::cmd_scan(std::string_view echo, std::string_view cmd, std::string_view params,
                           rt::TimeNs now_ns) {
  const bool stream = cmd[0] == 'M';
  const bool two_char = cmd[1] == 'S';
  const std::size_t need = stream ? 13 : 10;
  if (params.size() != need) return reply(echo, "0C");
  const auto s_start = params.substr(0, 4), s_end = params.substr(4, 4), s_cluster = params.substr(8, 2);
  if (!all_digits(s_start)) return reply(echo, "01");
  if (!all_digits(s_end)) return reply(echo, "02");
  if (!all_digits(s_cluster)) return reply(echo, "03");
  const int start = to_int(s_start), end = to_int(s_end), cluster = std::max(1, to_int(s_cluster));
  if (end > kStepMax) return reply(echo, "04");
  if (end < start) return reply(echo, "05");
  if (stream) {
    if (!all_digits(params.substr(10, 1))) return reply(echo, "06");
    if (!all_digits(params.substr(11, 2))) return reply(echo, "07");
  }
  if (hw_status_ != 0) return reply(echo, two_digits(hw_status_));
  if (!stream) {
    if (!laser_on_) return reply(echo, "10");
    PendingGet g;
    g.echo = std::string(echo);
    g.two_char = two_char;
    g.start = start;
    g.end = end;
    g.cluster = cluster;
    g.scan = first_scan_after(now_ns);
    gets_.push_back(std::move(g));
    return;
  }
  reply(echo, "00");
  laser_on_ = true;
  md_ = Stream{};
  md_.active = true;
  md_.two_char = two_char;
  md_.echo_base = std::string(body_without_count(echo));
  const auto semi = echo.find(';');
  md_.tag = semi == std::string_view::npos ? std::string() : std::string(echo.substr(semi));
  md_.start = start;
  md_.end = end;
  md_.cluster = cluster;
  md_.interval = to_int(params.substr(10, 1));
  md_.remaining = to_int(params.substr(11, 2));
  md_.unlimited = md_.remaining == 0;
  md_.next_scan = first_scan_after(now_ns);
}

std::string_view UrgEmulator::body_without_count(std::string_view echo) {
  // "MD" + 4 + 4 + 2 + 1 = 13 chars before the two-digit count.
  return echo.substr(0, 13);
}

UrgTruthScan UrgEmulator::measure(std::uint64_t k, int start, int end, int cluster, bool two_char) {
  UrgTruthScan s;
  s.scan_index = k;
  s.step0_time_ns = scan_start_ns(k);
  s.timestamp_ms = timer_ms(s.step0_time_ns);
  s.start_step = start;
  s.end_step = end;
  s.cluster = cluster;
  s.two_char = two_char;
  const int n = end - start + 1;
  std::vector<std::uint32_t> raw(static_cast<std::size_t>(n));
  std::vector<double> truth(static_cast<std::size_t>(n), 0.0);
  // A real end face is several beams wide (a wall is 10 cm or more thick), so the sensor's
  // rule against lone valid steps must not erase the one beam a zero-thickness end gives here.
  std::vector<std::uint8_t> end_face(static_cast<std::size_t>(n), 0);
  const double max_cast_m = kDmaxMm * 1e-3 * 1.2;
  for (int i = 0; i < n; ++i) {
    const int step = start + i;
    if (step < kAmin || step > kAmax) {
      raw[i] = kCodeNotMeasurable;
      continue;
    }
    const core::Pose2 T_world_laser = pose_at_(step_time_ns(k, step)) * config_.T_base_laser;
    const double angle = T_world_laser.th_rad + (step - kAfrt) * kStepRad;
    const std::optional<RayHit> hit =
        world_ ? world_->ray_cast(T_world_laser.translation(), angle, max_cast_m) : std::nullopt;
    // The noise draw happens for every measurable beam, so the sequence does not depend on hits.
    const double z = gauss_(rng_);
    if (!hit) {
      raw[i] = 0;  // nothing within range: "possibly at 22 m"
      continue;
    }
    truth[i] = hit->range_m;
    if (hit->incidence_rad > config_.grazing_incidence_rad) {
      if (!near_wall_end(*hit, T_world_laser.translation(), angle)) {
        raw[i] = kCodeOthers;
        continue;
      }
      end_face[static_cast<std::size_t>(i)] = 1;
    }
    const double measured_m =
        hit->range_m * (1.0 + (config_.noise_enabled ? config_.noise_sd_fraction * z : 0.0));
    const long mm = std::lround(measured_m * 1000.0);
    if (mm > kDmaxMm) raw[i] = 0;
    else if (mm < kDminMm) raw[i] = kCodeOthers;
    else raw[i] = static_cast<std::uint32_t>(mm);
  }
  // A valid step between two error steps is reported as code 7.
  std::vector<std::uint32_t> marked = raw;
  for (int i = 1; i + 1 < n; ++i)
    if (raw[i] >= kDminMm && raw[i - 1] < kDminMm && raw[i + 1] < kDminMm && !end_face[static_cast<std::size_t>(i)])
      marked[i] = kCodeNeighbours;
  for (int g = 0; g < n; g += cluster) {
    std::uint32_t best = 0;
    double best_truth = 0.0;
    bool any_valid = false;
    for (int i = g; i < std::min(n, g + cluster); ++i) {
      if (marked[i] < kDminMm) continue;
      if (!any_valid || marked[i] < best) {
        best = marked[i];
        best_truth = truth[i];
        any_valid = true;
      }
    }
    if (!any_valid) best = marked[g];
    if (two_char && best > 4095) best = 0;  // 12 bits cannot carry it
    s.values.push_back(best);
    s.true_range_m.push_back(any_valid ? best_truth : 0.0);
  }
  return s;
}

std::string UrgEmulator::frame_body(const UrgTruthScan& s) const {
  std::string b;
  std::string ts;
  put_encoded(ts, s.timestamp_ms, 4);
  put_sum_line(b, ts);
  std::string data;
  data.reserve(s.values.size() * 3);
  for (auto v : s.values) put_encoded(data, v, s.two_char ? 2 : 3);
  for (std::size_t i = 0; i < data.size(); i += 64)
    put_sum_line(b, std::string_view(data).substr(i, 64));
  return b;
}

rt::TimeNs UrgEmulator::next_due_ns() const {
  rt::TimeNs due = std::numeric_limits<rt::TimeNs>::max();
  if (md_.active) due = std::min(due, frame_due_ns(md_.next_scan, md_.end));
  for (const auto& g : gets_) due = std::min(due, frame_due_ns(g.scan, g.end));
  return due;
}

void UrgEmulator::step(rt::TimeNs now_ns) {
  last_now_ns_ = std::max(last_now_ns_, now_ns);
  if (hw_status_ != 0 && md_.active && !hw_reported_) {
    // The stream ends with the trouble status in place of a data frame.
    hw_reported_ = true;
    const std::string echo = md_.echo_base + two_digits(md_.unlimited ? 0 : md_.remaining) + md_.tag;
    stop_stream();
    laser_on_ = false;
    reply(echo, two_digits(hw_status_));
    return;
  }
  while (md_.active && frame_due_ns(md_.next_scan, md_.end) <= now_ns) {
    // A client that does not read for a long time does not make the sensor queue hours of scans.
    if (frame_due_ns(md_.next_scan, md_.end) + static_cast<rt::TimeNs>(kMaxBacklogFrames) * kScanPeriodNs < now_ns)
      md_.next_scan = first_scan_after(now_ns - static_cast<rt::TimeNs>(kMaxBacklogFrames) * kScanPeriodNs);
    const std::uint64_t k = md_.next_scan;
    if (!md_.unlimited) --md_.remaining;
    UrgTruthScan s = measure(k, md_.start, md_.end, md_.cluster, md_.two_char);
    const std::string echo = md_.echo_base + two_digits(md_.unlimited ? 0 : md_.remaining) + md_.tag;
    if (!stalled_) {
      reply(echo, "99", frame_body(s));
      truth_.push_back(std::move(s));
      if (truth_.size() > truth_capacity()) truth_.pop_front();
    }
    md_.next_scan = k + 1 + static_cast<std::uint64_t>(md_.interval);
    if (!md_.unlimited && md_.remaining <= 0) {
      md_.active = false;
      laser_on_ = false;
    }
  }
  for (auto it = gets_.begin(); it != gets_.end();) {
    if (frame_due_ns(it->scan, it->end) > now_ns) {
      ++it;
      continue;
    }
    UrgTruthScan s = measure(it->scan, it->start, it->end, it->cluster, it->two_char);
    reply(it->echo, "00", frame_body(s));
    truth_.push_back(std::move(s));
    if (truth_.size() > truth_capacity()) truth_.pop_front();
    it = gets_.erase(it);
  }
}

}  // namespace splam::hil
