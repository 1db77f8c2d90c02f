#include "drivers/scip/urg_client.hpp"

#include <algorithm>
#include <charconv>
#include <cmath>
#include <numbers>
#include <thread>

namespace splam::drivers::scip {

namespace {

constexpr rt::TimeNs kHalfTickNs = rt::kNsPerMs / 2;
constexpr int kMaxDrainMs = 2000;

int to_int(std::string_view s, int fallback) {
  int v = 0;
  const auto r = std::from_chars(s.data(), s.data() + s.size(), v);
  return (r.ec == std::errc() && r.ptr == s.data() + s.size()) ? v : fallback;
}

rt::TimeNs ms_to_ns(int ms) { return static_cast<rt::TimeNs>(ms) * rt::kNsPerMs; }

}  // namespace

std::string_view config_error_text(ConfigError e) {
  switch (e) {
    case ConfigError::kOk: return "ok";
    case ConfigError::kNoDevice: return "scip.device is empty";
    case ConfigError::kBadSteps: return "scip.start_step/end_step must be -1 (from PP) or 0..1023 with start <= end";
    case ConfigError::kBadCluster: return "scip.cluster must be 1..99";
    case ConfigError::kBadInterval: return "scip.scan_interval must be 0..9";
    case ConfigError::kBadTimeouts: return "scip timeouts and back-off must be > 0 (stream timeout > 100 ms)";
  }
  return "?";
}

ConfigError validate(const UrgConfig& c) {
  if (c.device_path.empty()) return ConfigError::kNoDevice;
  auto step_ok = [](int s) { return s == -1 || (s >= 0 && s <= 1023); };
  if (!step_ok(c.start_step) || !step_ok(c.end_step)) return ConfigError::kBadSteps;
  if (c.start_step >= 0 && c.end_step >= 0 && c.end_step < c.start_step) return ConfigError::kBadSteps;
  if (c.cluster < 1 || c.cluster > 99) return ConfigError::kBadCluster;
  if (c.scan_interval < 0 || c.scan_interval > 9) return ConfigError::kBadInterval;
  if (c.reply_timeout_ms <= 0 || c.drain_quiet_ms <= 0 || c.stream_timeout_ms <= 100 || c.backoff_initial_ms <= 0 ||
      c.backoff_max_ms < c.backoff_initial_ms || c.tm_samples < 0 || c.drift_window_scans < 1 ||
      c.max_consecutive_errors < 1)
    return ConfigError::kBadTimeouts;
  return ConfigError::kOk;
}

std::string_view client_state_text(ClientState s) {
  switch (s) {
    case ClientState::kUnconfigured: return "unconfigured";
    case ClientState::kInactive: return "inactive";
    case ClientState::kActive: return "active";
    case ClientState::kRecovering: return "recovering";
    case ClientState::kDisconnected: return "disconnected";
  }
  return "?";
}

std::string_view urg_error_text(UrgError e) {
  switch (e) {
    case UrgError::kNone: return "none";
    case UrgError::kOpenFailed: return "cannot open the device";
    case UrgError::kDisconnected: return "disconnected";
    case UrgError::kTimeout: return "no reply from the sensor";
    case UrgError::kNotScip2: return "sensor refused SCIP2.0";
    case UrgError::kBadParameters: return "PP parameters unreadable or configured steps outside them";
    case UrgError::kCommandRefused: return "command refused by the sensor";
    case UrgError::kHardwareTrouble: return "sensor reports hardware trouble (status 50..97)";
    case UrgError::kStalled: return "scan stream stalled";
    case UrgError::kRepeatedErrors: return "repeated bad frames or error statuses";
    case UrgError::kWriteFailed: return "write to the sensor failed";
  }
  return "?";
}

std::int64_t TimestampUnwrapper::unwrap(std::uint32_t raw_ms) {
  raw_ms &= kTimestampModulus - 1;
  if (have_ && raw_ms < last_ && last_ - raw_ms > kTimestampModulus / 2) ++wraps_;
  have_ = true;
  last_ = raw_ms;
  return wraps_ * static_cast<std::int64_t>(kTimestampModulus) + raw_ms;
}

void SensorClockFilter::add_tm_sample(rt::TimeNs host_send_ns, rt::TimeNs host_recv_ns, std::int64_t sensor_ms) {
  const rt::TimeNs rtt = host_recv_ns - host_send_ns;
  if (have_offset_ && rtt >= best_rtt_ns_) return;
  // The reply was made somewhere in the round trip; the middle is the best guess, and the
  // sensor's tick started on average half a tick before the instant it was read.
  const rt::TimeNs mid = host_send_ns + rtt / 2;
  offset_ns_ = mid - sensor_ms * rt::kNsPerMs - kHalfTickNs;
  best_rtt_ns_ = rtt;
  have_offset_ = true;
}

void SensorClockFilter::add_frame(std::int64_t sensor_ms, rt::TimeNs arrival_ns, int window, double gain) {
  const rt::TimeNs obs = arrival_ns - sensor_ms * rt::kNsPerMs;
  window_min_ns_ = window_count_ == 0 ? obs : std::min(window_min_ns_, obs);
  if (++window_count_ < window) return;
  window_count_ = 0;
  if (!have_baseline_) {
    baseline_ns_ = window_min_ns_;
    have_baseline_ = true;
    return;
  }
  const rt::TimeNs target = window_min_ns_ - baseline_ns_;
  correction_ns_ += static_cast<rt::TimeNs>(gain * static_cast<double>(target - correction_ns_));
}

rt::TimeNs SensorClockFilter::host_time_ns(std::int64_t sensor_ms) const {
  return sensor_ms * rt::kNsPerMs + offset_ns_ + correction_ns_ + kHalfTickNs;
}

void SensorClockFilter::reset() { *this = SensorClockFilter{}; }

ConfigError UrgClient::configure(const UrgConfig& config) {
  const ConfigError e = validate(config);
  if (e != ConfigError::kOk) return e;
  if (state_ != ClientState::kUnconfigured && state_ != ClientState::kInactive) deactivate();
  config_ = config;
  state_ = ClientState::kInactive;
  return ConfigError::kOk;
}

bool UrgClient::send(const Request& r) {
  const auto t = r.text();
  const IoResult w = port_.write_all({reinterpret_cast<const std::uint8_t*>(t.data()), t.size()}, 200);
  if (w.status == IoStatus::kOk) return true;
  last_error_ = w.status == IoStatus::kDisconnected ? UrgError::kDisconnected : UrgError::kWriteFailed;
  return false;
}

UrgClient::Pull UrgClient::pull(int wait_ms, Reply* out, rt::TimeNs* arrival_ns) {
  const rt::TimeNs deadline = clock_.now_ns() + ms_to_ns(std::max(wait_ms, 0));
  for (;;) {
    if (rx_pos_ < rx_len_) {
      bool got = false;
      rx_pos_ += parser_.push(std::span<const char>(rx_.data() + rx_pos_, rx_len_ - rx_pos_), out, &got);
      if (got) return Pull::kReply;
    }
    const rt::TimeNs left_ns = deadline - clock_.now_ns();
    const int left_ms = left_ns > 0 ? static_cast<int>((left_ns + rt::kNsPerMs - 1) / rt::kNsPerMs) : 0;
    const IoResult r = port_.read_some({reinterpret_cast<std::uint8_t*>(rx_.data()), rx_.size()}, left_ms);
    if (r.status == IoStatus::kOk) {
      rx_len_ = r.bytes;
      rx_pos_ = 0;
      *arrival_ns = clock_.now_ns();
      continue;
    }
    if (r.status == IoStatus::kTimeout) return Pull::kTimeout;
    return Pull::kDisconnected;
  }
}

bool UrgClient::await_reply(Command c, int timeout_ms, Reply* out) {
  const rt::TimeNs deadline = clock_.now_ns() + ms_to_ns(timeout_ms);
  rt::TimeNs arrival = 0;
  for (;;) {
    const rt::TimeNs left = deadline - clock_.now_ns();
    if (left <= 0) break;
    const Pull p = pull(static_cast<int>(left / rt::kNsPerMs) + 1, out, &arrival);
    if (p == Pull::kDisconnected) {
      last_error_ = UrgError::kDisconnected;
      return false;
    }
    if (p == Pull::kReply && out->echo.command == c) return true;
  }
  last_error_ = UrgError::kTimeout;
  return false;
}

bool UrgClient::transact(const Request& r, Command c, Reply* out) {
  return send(r) && await_reply(c, config_.reply_timeout_ms, out);
}

void UrgClient::drain_stream() {
  // A sensor left streaming by a dead client keeps sending MD frames: stop it and discard what is
  // on the line until it is quiet (or the QT echo came and then silence).
  Request qt;
  encode_simple(Command::kQT, "", &qt);
  if (!send(qt)) return;
  const rt::TimeNs give_up = clock_.now_ns() + ms_to_ns(kMaxDrainMs);
  Reply r;
  rt::TimeNs arrival = 0;
  while (clock_.now_ns() < give_up) {
    const Pull p = pull(config_.drain_quiet_ms, &r, &arrival);
    if (p == Pull::kTimeout) break;
    if (p == Pull::kDisconnected) {
      last_error_ = UrgError::kDisconnected;
      return;
    }
  }
  parser_.reset();
  rx_len_ = rx_pos_ = 0;
}

bool UrgClient::parse_parameters(const Reply& pp) {
  info_.model = std::string(pp.value("MODL"));
  info_.dmin_mm = to_int(pp.value("DMIN"), -1);
  info_.dmax_mm = to_int(pp.value("DMAX"), -1);
  info_.ares = to_int(pp.value("ARES"), -1);
  info_.amin = to_int(pp.value("AMIN"), -1);
  info_.amax = to_int(pp.value("AMAX"), -1);
  info_.afrt = to_int(pp.value("AFRT"), -1);
  info_.scan_rpm = to_int(pp.value("SCAN"), -1);
  if (info_.dmin_mm < 0 || info_.dmax_mm <= info_.dmin_mm || info_.ares <= 0 || info_.amin < 0 ||
      info_.amax < info_.amin || info_.afrt < 0 || info_.scan_rpm <= 0)
    return false;
  start_ = config_.start_step >= 0 ? config_.start_step : info_.amin;
  end_ = config_.end_step >= 0 ? config_.end_step : info_.amax;
  if (start_ > end_ || end_ >= info_.ares) return false;
  const int c = config_.cluster;
  if (static_cast<std::size_t>((end_ - start_ + c) / c) > core::kMaxBeams) return false;
  const double res = 2.0 * std::numbers::pi / info_.ares;
  const double step_s = 60.0 / (info_.scan_rpm * static_cast<double>(info_.ares));
  geometry_.angle_min_rad = (start_ + (c - 1) / 2.0 - info_.afrt) * res;
  geometry_.angle_step_rad = c * res;
  geometry_.range_min_m = info_.dmin_mm * 1e-3;
  geometry_.range_max_m = info_.dmax_mm * 1e-3;
  geometry_.beam_period_s = c * step_s;
  return true;
}

bool UrgClient::time_sync() {
  clock_filter_.reset();
  Request rq;
  Reply r;
  encode_tm(0, "", &rq);
  if (!transact(rq, Command::kTM, &r) || !status_success(r.kind)) return false;
  encode_tm(1, "", &rq);
  for (int i = 0; i < config_.tm_samples; ++i) {
    const rt::TimeNs t0 = clock_.now_ns();
    if (!transact(rq, Command::kTM, &r)) break;
    const rt::TimeNs t1 = clock_.now_ns();
    if (r.kind == StatusKind::kOk && r.has_timestamp)
      clock_filter_.add_tm_sample(t0, t1, static_cast<std::int64_t>(r.timestamp_ms));
  }
  encode_tm(2, "", &rq);
  const bool off = transact(rq, Command::kTM, &r) && status_success(r.kind);
  return off && clock_filter_.synced();
}

bool UrgClient::open_sequence() {
  ++counters_.open_attempts;
  last_error_ = UrgError::kNone;
  if (!port_.is_open()) {
    std::string err;
    if (!port_.open(config_.device_path, config_.baud, &err)) {
      last_error_ = UrgError::kOpenFailed;
      return false;
    }
  }
  parser_.reset();
  rx_len_ = rx_pos_ = 0;
  drain_stream();
  if (last_error_ == UrgError::kDisconnected) return false;

  Request rq;
  Reply r;
  // Whatever a SCIP 1.1 sensor said to QT, SCIP2.0 comes next: 0 = switched, 0E = already there.
  encode_simple(Command::kScip20, "", &rq);
  if (!transact(rq, Command::kScip20, &r)) return false;
  if (!status_success(r.kind)) {
    last_error_ = UrgError::kNotScip2;
    return false;
  }
  encode_simple(Command::kVV, "", &rq);
  if (!transact(rq, Command::kVV, &r)) return false;
  if (r.kind == StatusKind::kRejected) {
    // A sensor left in time-adjust mode by an earlier client (TM0 without TM2) refuses all but TM:
    // 0E, or 0A from some emulators (docs/interop.md). QT and RS are refused too, so only TM2 gets
    // it out; then ask again.
    Reply tm;
    Request tm2;
    encode_tm(2, "", &tm2);
    if (!transact(tm2, Command::kTM, &tm)) return false;
    if (tm.kind == StatusKind::kOk) {
      ++counters_.time_adjust_exits;  // in that mode the laser is off: nothing streams
      if (!transact(rq, Command::kVV, &r)) return false;
    }
  }
  if (r.kind != StatusKind::kOk) {
    last_error_ = UrgError::kCommandRefused;
    return false;
  }
  info_.vendor = std::string(r.value("VEND"));
  info_.product = std::string(r.value("PROD"));
  info_.firmware = std::string(r.value("FIRM"));
  info_.protocol = std::string(r.value("PROT"));
  info_.serial = std::string(r.value("SERI"));
  encode_simple(Command::kPP, "", &rq);
  if (!transact(rq, Command::kPP, &r)) return false;
  if (r.kind != StatusKind::kOk || !parse_parameters(r)) {
    last_error_ = UrgError::kBadParameters;
    return false;
  }
  encode_simple(Command::kII, "", &rq);
  if (!transact(rq, Command::kII, &r)) return false;
  if (r.kind == StatusKind::kOk) info_.status = std::string(r.value("STAT"));

  unwrapper_.reset();
  if (!time_sync()) {
    if (last_error_ == UrgError::kDisconnected) return false;
    // Without TM the first frame's arrival sets the offset (less exact, still consistent).
    clock_filter_.reset();
    last_error_ = UrgError::kNone;
  }
  encode_simple(Command::kBM, "", &rq);
  if (!transact(rq, Command::kBM, &r)) return false;
  if (!status_success(r.kind)) {
    last_error_ = r.kind == StatusKind::kParameterError || r.kind == StatusKind::kHardwareTrouble
                      ? UrgError::kHardwareTrouble
                      : UrgError::kCommandRefused;
    return false;
  }
  encode_md(Command::kMD, start_, end_, config_.cluster, config_.scan_interval, 0, "", &md_request_);
  if (!transact(md_request_, Command::kMD, &r)) return false;
  if (r.kind != StatusKind::kOk) {
    if (r.kind == StatusKind::kHardwareTrouble) counters_.last_hardware_status = r.status.number();
    last_error_ = r.kind == StatusKind::kHardwareTrouble ? UrgError::kHardwareTrouble : UrgError::kCommandRefused;
    return false;
  }
  state_ = ClientState::kActive;
  last_frame_ns_ = clock_.now_ns();
  consecutive_errors_ = 0;
  return true;
}

bool UrgClient::activate() {
  if (state_ != ClientState::kInactive) return state_ == ClientState::kActive;
  if (open_sequence()) return true;
  port_.close();
  state_ = ClientState::kInactive;
  return false;
}

void UrgClient::deactivate() {
  if (port_.is_open()) {
    Request qt;
    encode_simple(Command::kQT, "", &qt);
    send(qt);
    port_.close();
  }
  if (state_ != ClientState::kUnconfigured) state_ = ClientState::kInactive;
}

void UrgClient::on_disconnect() {
  port_.close();
  state_ = ClientState::kDisconnected;
  last_error_ = UrgError::kDisconnected;
  ++counters_.disconnects;
  backoff_ms_ = config_.backoff_initial_ms;
  retry_at_ns_ = clock_.now_ns() + ms_to_ns(backoff_ms_);
}

void UrgClient::enter_recovery(UrgError why) {
  last_error_ = why;
  ++counters_.recoveries;
  state_ = ClientState::kRecovering;
  // Stop the stream and reset the sensor (laser off, timer restarted); the open sequence redoes
  // SCIP2.0 .. MD once the back-off has passed.
  Request rq;
  encode_simple(Command::kQT, "", &rq);
  send(rq);
  encode_simple(Command::kRS, "", &rq);
  send(rq);
  backoff_ms_ = backoff_ms_ == 0 ? config_.backoff_initial_ms : std::min(2 * backoff_ms_, config_.backoff_max_ms);
  retry_at_ns_ = clock_.now_ns() + ms_to_ns(backoff_ms_);
}

void UrgClient::try_restart() {
  const bool was_disconnected = state_ == ClientState::kDisconnected;
  if (open_sequence()) {
    if (was_disconnected) ++counters_.reconnects;
    return;
  }
  const UrgError why = last_error_;
  if (why == UrgError::kOpenFailed || why == UrgError::kDisconnected) {
    port_.close();
    state_ = ClientState::kDisconnected;
  } else {
    state_ = ClientState::kRecovering;
    Request rq;
    encode_simple(Command::kRS, "", &rq);
    send(rq);
  }
  last_error_ = why;
  backoff_ms_ = std::min(std::max(2 * backoff_ms_, config_.backoff_initial_ms), config_.backoff_max_ms);
  retry_at_ns_ = clock_.now_ns() + ms_to_ns(backoff_ms_);
}

bool UrgClient::fill_scan(const Reply& r, rt::TimeNs arrival_ns, core::LaserScan* scan) {
  const ScanParams& p = r.echo.scan;
  if (p.start != start_ || p.end != end_ || std::max(p.cluster, 1) != config_.cluster ||
      p.interval != config_.scan_interval)
    return false;
  const std::size_t n = decode_scan_values(r, values_);
  if (n == 0 || n > core::kMaxBeams) return false;
  last_raw_ms_ = r.timestamp_ms;
  last_unwrapped_ms_ = unwrapper_.unwrap(r.timestamp_ms);
  const double step_s = 60.0 / (info_.scan_rpm * static_cast<double>(info_.ares));
  if (!clock_filter_.synced()) {
    const auto to_end = static_cast<rt::TimeNs>((end_ + 1) * step_s * 1e9);
    clock_filter_.add_tm_sample(arrival_ns - to_end, arrival_ns - to_end, last_unwrapped_ms_);
  }
  clock_filter_.add_frame(last_unwrapped_ms_, arrival_ns, config_.drift_window_scans, config_.drift_gain);
  const double first_beam_s = (start_ + (config_.cluster - 1) / 2.0) * step_s;
  scan->geometry = geometry_;
  scan->beam_count = static_cast<std::uint32_t>(n);
  scan->stamp_ns = clock_filter_.host_time_ns(last_unwrapped_ms_) + static_cast<rt::TimeNs>(first_beam_s * 1e9);
  scan->sequence = ++sequence_;
  const auto dmin = static_cast<std::uint32_t>(info_.dmin_mm), dmax = static_cast<std::uint32_t>(info_.dmax_mm);
  for (std::size_t i = 0; i < n; ++i) {
    const std::uint32_t v = values_[i];
    if (v == 0) {
      scan->range_m[i] = 0.0f;
      scan->code[i] = core::kBeamNoReturn;
    } else if (v < dmin) {
      scan->range_m[i] = 0.0f;  // an error code, never a distance
      scan->code[i] = static_cast<std::uint8_t>(v);
    } else {
      scan->range_m[i] = static_cast<float>(v * 1e-3);
      scan->code[i] = v > dmax ? core::kBeamOutOfRange : core::kBeamValid;
    }
  }
  ++counters_.scans;
  return true;
}

ReadResult UrgClient::read(core::LaserScan* scan, int wait_ms) {
  switch (state_) {
    case ClientState::kUnconfigured:
    case ClientState::kInactive:
      return ReadResult::kInactive;
    case ClientState::kDisconnected:
    case ClientState::kRecovering: {
      const rt::TimeNs now = clock_.now_ns();
      if (now < retry_at_ns_) {
        const rt::TimeNs sleep_ns = std::min(retry_at_ns_ - now, ms_to_ns(std::max(wait_ms, 0)));
        if (sleep_ns > 0) {
          if (domain_ != nullptr)
            domain_->sleep_until(now + sleep_ns);
          else
            std::this_thread::sleep_for(std::chrono::nanoseconds(sleep_ns));
        }
        return state_ == ClientState::kDisconnected ? ReadResult::kDisconnected : ReadResult::kRecovering;
      }
      try_restart();
      if (state_ == ClientState::kActive) return ReadResult::kNoScan;
      return state_ == ClientState::kDisconnected ? ReadResult::kDisconnected : ReadResult::kRecovering;
    }
    case ClientState::kActive:
      break;
  }
  const rt::TimeNs deadline = clock_.now_ns() + ms_to_ns(std::max(wait_ms, 0));
  Reply r;
  rt::TimeNs arrival = 0;
  for (;;) {
    const auto dropped_before = parser_.counters().checksum_errors + parser_.counters().malformed;
    const rt::TimeNs left = deadline - clock_.now_ns();
    const Pull p = pull(left > 0 ? static_cast<int>(left / rt::kNsPerMs) : 0, &r, &arrival);
    const auto dropped = parser_.counters().checksum_errors + parser_.counters().malformed - dropped_before;
    if (dropped > 0) {
      counters_.bad_frames += dropped;
      consecutive_errors_ += static_cast<int>(dropped);
    }
    if (p == Pull::kDisconnected) {
      on_disconnect();
      return ReadResult::kDisconnected;
    }
    if (consecutive_errors_ > config_.max_consecutive_errors) {
      enter_recovery(UrgError::kRepeatedErrors);
      return ReadResult::kRecovering;
    }
    if (p == Pull::kTimeout) {
      if (clock_.now_ns() - last_frame_ns_ > ms_to_ns(config_.stream_timeout_ms)) {
        enter_recovery(UrgError::kStalled);
        return ReadResult::kRecovering;
      }
      return ReadResult::kNoScan;
    }
    if (r.echo.command == Command::kMD) {
      if (r.kind == StatusKind::kScanFrame) {
        if (fill_scan(r, arrival, scan)) {
          consecutive_errors_ = 0;
          backoff_ms_ = 0;
          last_frame_ns_ = arrival;
          return ReadResult::kScan;
        }
        ++counters_.bad_frames;
        ++consecutive_errors_;
      } else if (r.kind == StatusKind::kHardwareTrouble) {
        counters_.last_hardware_status = r.status.number();
        ++counters_.error_statuses;
        ++counters_.hardware_troubles;
        enter_recovery(UrgError::kHardwareTrouble);
        return ReadResult::kRecovering;
      } else if (r.kind != StatusKind::kOk && r.kind != StatusKind::kResumed) {
        ++counters_.error_statuses;
        ++consecutive_errors_;
      }
    }
    if (clock_.now_ns() >= deadline) return ReadResult::kNoScan;
  }
}

}  // namespace splam::drivers::scip
