#include "drivers/arcos/arcos_client.hpp"

#include <algorithm>
#include <cctype>
#include <cmath>
#include <numbers>

namespace splam::drivers::arcos {

namespace {
constexpr TimeNs kMs = 1'000'000;
constexpr double kDegToRad = std::numbers::pi / 180.0;
// The fastest a P3DX drives and turns (its firmware's top speeds: 1.5 m/s is beyond any of them,
// as is 300 deg/s): the bound of a plausible odometry step whatever the command clamps say.
constexpr double kFastestP3dx_mps = 1.5;
constexpr double kFastestP3dxTurn_dps = 300.0;
constexpr TimeNs kEnableConfirmNs = 1000 * kMs;  // a session's ENABLE confirmed within this ...
constexpr TimeNs kEnableRetryNs = 200 * kMs;     // ... sent again this often until its SIPs show it
}  // namespace

std::optional<std::string_view> p3dx_family_base(std::string_view subclass) {
  // ARIA picks a parameter file per subclass; the P3DX's come as the base ("p3dx": the old
  // DistConvFactor 0.485, "p3dx-sh": ARCOS, 1.0) plus accessory suffixes ("p3dx-sh-lms1xx",
  // AMRISim's default P3DX model, "p3dx-sh-lms200", ...) that change the accessories, not the base.
  // Robot names are compared case-insensitively ("P3DX-SH" has been seen in configs).
  std::string lower(subclass.size(), '\0');
  std::transform(subclass.begin(), subclass.end(), lower.begin(),
                 [](char c) { return static_cast<char>(std::tolower(static_cast<unsigned char>(c))); });
  auto suffix_ok = [](std::string_view rest) {
    // Empty, or "-" and then one or more "-"-separated words of letters and digits.
    if (rest.empty()) return true;
    if (rest.front() != '-') return false;
    bool word = false;
    for (char c : rest.substr(1)) {
      if (c == '-') {
        if (!word) return false;
        word = false;
      } else if (std::isalnum(static_cast<unsigned char>(c))) {
        word = true;
      } else {
        return false;
      }
    }
    return word;
  };
  const std::string_view l = lower;
  if (l.substr(0, 7) == "p3dx-sh" && suffix_ok(l.substr(7))) return std::string_view("p3dx-sh");
  if (l.substr(0, 4) == "p3dx" && suffix_ok(l.substr(4))) return std::string_view("p3dx");
  return std::nullopt;
}

bool factors_for_subclass(std::string_view subclass, ConvFactors& out) {
  const auto base = p3dx_family_base(subclass);
  if (!base) return false;
  ConvFactors f;
  f.dist_conv_mm = *base == "p3dx" ? 0.485 : 1.0;
  out = f;
  return true;
}

const char* to_string(ClientState s) {
  switch (s) {
    case ClientState::kUnconfigured: return "unconfigured";
    case ClientState::kInactive: return "inactive";
    case ClientState::kConnecting: return "connecting";
    case ClientState::kActive: return "active";
    case ClientState::kLinkLost: return "link-lost";
  }
  return "?";
}

const char* to_string(ArcosStatus s) {
  switch (s) {
    case ArcosStatus::kOk: return "ok";
    case ArcosStatus::kBadState: return "bad state";
    case ArcosStatus::kBadParams: return "bad parameters";
    case ArcosStatus::kPortError: return "port error";
    case ArcosStatus::kUnknownSubclass: return "unknown robot subclass";
    case ArcosStatus::kWriteFailed: return "write failed";
    case ArcosStatus::kLinkLost: return "link lost";
  }
  return "?";
}

std::string ArcosParams::validate() const {
  auto bad = [](const char* key, const std::string& val, const char* why) {
    return std::string("arcos.") + key + " = " + val + ": " + why;
  };
  if (port.empty()) return bad("port", "\"\"", "must name a device");
  if (!baud_to_speed(baud)) return bad("baud", std::to_string(baud), "not a termios baud rate");
  ConvFactors f;
  if (!subclass.empty() && !factors_for_subclass(subclass, f)) {
    return bad("subclass", "\"" + subclass + "\"",
               "not a P3DX (p3dx or p3dx-sh, any case, with accessory suffixes such as p3dx-sh-lms1xx)");
  }
  if (dist_conv_mm < 0.0 || dist_conv_mm > 10.0) return bad("dist_conv_mm", std::to_string(dist_conv_mm), "must be 0 (subclass) or in (0, 10]");
  if (angle_conv_rad < 0.0 || angle_conv_rad > 0.1) return bad("angle_conv_rad", std::to_string(angle_conv_rad), "must be 0 (subclass) or in (0, 0.1]");
  if (!(max_vel_mps > 0.0 && max_vel_mps <= 2.2)) return bad("max_vel_mps", std::to_string(max_vel_mps), "must be in (0, 2.2]");
  if (!(max_rotvel_dps > 0.0 && max_rotvel_dps <= 500.0)) return bad("max_rotvel_dps", std::to_string(max_rotvel_dps), "must be in (0, 500]");
  for (const auto& [name, v] : {std::pair{"accel_mmps2", accel_mmps2}, std::pair{"decel_mmps2", decel_mmps2},
                                std::pair{"rot_accel_dps2", rot_accel_dps2}, std::pair{"rot_decel_dps2", rot_decel_dps2}})
    if (!(v >= 0.0 && v <= 5000.0)) return bad(name, std::to_string(v), "must be in [0, 5000] (0: the robot's own)");
  if (cmd_timeout_ms < 50 || cmd_timeout_ms > 10000) return bad("cmd_timeout_ms", std::to_string(cmd_timeout_ms), "must be in [50, 10000]");
  if (pulse_period_ms < 20 || pulse_period_ms > 500) return bad("pulse_period_ms", std::to_string(pulse_period_ms), "must be in [20, 500] (robot watchdog 2 s)");
  if (link_loss_ms < 150 || link_loss_ms > 500) return bad("link_loss_ms", std::to_string(link_loss_ms), "must be in [150, 500] (SIPs every 100 ms)");
  if (sync_reply_timeout_ms < 10 || sync_reply_timeout_ms > 5000) return bad("sync_reply_timeout_ms", std::to_string(sync_reply_timeout_ms), "must be in [10, 5000]");
  if (handshake_max_tries < 1) return bad("handshake_max_tries", std::to_string(handshake_max_tries), "must be >= 1");
  if (switch_to_baud != 0 && !baud_to_speed(switch_to_baud)) return bad("switch_to_baud", std::to_string(switch_to_baud), "not a termios baud rate");
  if (switch_to_baud != 0 && switch_to_baud != 9600 && switch_to_baud != 19200 && switch_to_baud != 38400 &&
      switch_to_baud != 57600 && switch_to_baud != 115200) {
    return bad("switch_to_baud", std::to_string(switch_to_baud), "HOSTBAUD knows 9600, 19200, 38400, 57600, 115200");
  }
  if (reconnect_period_ms < 10 || reconnect_period_ms > 10000) return bad("reconnect_period_ms", std::to_string(reconnect_period_ms), "must be in [10, 10000]");
  return {};
}

ArcosClient::~ArcosClient() { port_.close(); }

ArcosStatus ArcosClient::configure(const ArcosParams& params, std::string* error) {
  if (state_ != ClientState::kUnconfigured && state_ != ClientState::kInactive) return ArcosStatus::kBadState;
  const std::string why = params.validate();
  if (!why.empty()) {
    if (error) *error = why;
    return ArcosStatus::kBadParams;
  }
  params_ = params;
  if (!params_.subclass.empty()) factors_for_subclass(params_.subclass, factors_);
  state_ = ClientState::kInactive;
  return ArcosStatus::kOk;
}

ArcosStatus ArcosClient::activate(TimeNs now_ns, std::string* error) {
  if (state_ != ClientState::kInactive) return ArcosStatus::kBadState;
  state_ = ClientState::kConnecting;
  last_error_.clear();
  reconnecting_ = false;
  have_first_sip_ = false;
  have_raw_ = false;
  session_offset_ = {};
  robot_ = {};
  next_port_try_ns_ = now_ns;
  baud_index_ = 0;
  pending_baud_ = 0;
  std::string err;
  if (!port_.open(params_.port, params_.baud, &err)) {
    ++stats_.port_open_failures;
    next_port_try_ns_ = now_ns + params_.reconnect_period_ms * kMs;
    if (error) *error = err;
    return ArcosStatus::kPortError;
  }
  start_handshake(now_ns);
  return ArcosStatus::kOk;
}

int ArcosClient::baud_candidate(int index) const {
  static constexpr int kRates[] = {9600, 38400, 19200, 115200, 57600};  // ARIA's and p2os's order
  if (index == 0) return params_.baud;
  int seen = 0;
  for (int r : kRates) {
    if (r == params_.baud) continue;
    if (++seen == index) return r;
  }
  return 0;
}

void ArcosClient::try_open_port(TimeNs now_ns) {
  if (port_.is_open()) return;
  if (now_ns < next_port_try_ns_) return;
  baud_index_ = 0;
  if (!port_.open(params_.port, params_.baud, nullptr)) {
    ++stats_.port_open_failures;
    next_port_try_ns_ = now_ns + params_.reconnect_period_ms * kMs;
    return;
  }
  start_handshake(now_ns);
}

void ArcosClient::start_handshake(TimeNs now_ns) {
  port_.flush_input();  // stale SIPs or replies from before
  parser_.reset();
  hs_ = Hs::kSync;
  sync_n_ = 0;
  tries_ = 0;
  hs_settle_until_ns_ = -1;
  send_cmd(Cmd::kSync0);
  hs_deadline_ns_ = now_ns + params_.sync_reply_timeout_ms * kMs;
}

void ArcosClient::step(TimeNs now_ns) {
  switch (state_) {
    case ClientState::kUnconfigured:
    case ClientState::kInactive:
      return;
    case ClientState::kConnecting:
    case ClientState::kLinkLost:
      if (!port_.is_open()) {
        try_open_port(now_ns);
        return;
      }
      step_handshake(now_ns);
      return;
    case ClientState::kActive:
      if (pending_baud_ != 0) {
        port_.drain();
        port_.set_baud(pending_baud_);
        pending_baud_ = 0;
        parser_.reset();
      }
      read_input(now_ns);
      if (state_ != ClientState::kActive) return;
      if (now_ns - stats_.last_sip_ns > params_.link_loss_ms * kMs) {
        lose_link(now_ns);
        return;
      }
      write_output(now_ns);
      return;
  }
}

void ArcosClient::begin_settle(TimeNs now_ns) {
  // Replies and SIPs already on the wire would answer the next SYNC0 out of phase, and every
  // out-of-phase answer would trigger another SYNC0 (a livelock seen after a silent link): let the
  // line go quiet, drop what came, then start at SYNC0 with nothing in flight.
  ++stats_.handshake_restarts;
  events_ |= kEventHandshakeRestart;
  hs_ = Hs::kSync;
  sync_n_ = 0;
  hs_settle_until_ns_ = now_ns + kSettleMs * kMs;
}

void ArcosClient::step_handshake(TimeNs now_ns) {
  if (hs_settle_until_ns_ >= 0) {
    for (;;) {  // discard
      const IoResult r = port_.read_some(rx_buf_, 0);
      if (r.status == IoStatus::kDisconnected || r.status == IoStatus::kError) {
        port_.close();
        hs_settle_until_ns_ = -1;
        next_port_try_ns_ = now_ns + params_.reconnect_period_ms * kMs;
        return;
      }
      if (r.status != IoStatus::kOk || r.bytes == 0) break;
    }
    if (now_ns < hs_settle_until_ns_) return;
    hs_settle_until_ns_ = -1;
    parser_.reset();
    send_cmd(Cmd::kSync0);
    hs_deadline_ns_ = now_ns + params_.sync_reply_timeout_ms * kMs;
    return;
  }
  // Read whatever arrived; packets drive the sequence.
  for (;;) {
    const IoResult r = port_.read_some(rx_buf_, 0);
    if (r.status == IoStatus::kDisconnected || r.status == IoStatus::kError) {
      port_.close();
      next_port_try_ns_ = now_ns + params_.reconnect_period_ms * kMs;
      return;
    }
    if (r.status != IoStatus::kOk || r.bytes == 0) break;
    std::span<const std::uint8_t> in(rx_buf_.data(), r.bytes);
    for (;;) {
      bool got = false;
      const std::size_t used = parser_.feed(in, packet_, got);
      in = in.subspan(used);
      if (got) {
        on_handshake_packet(packet_, now_ns);
        if (hs_settle_until_ns_ >= 0) return;  // the rest is dropped while the line settles
        if (state_ == ClientState::kActive || !port_.is_open()) {
          // The rest of this read belongs to the active session (later SIPs): keep parsing.
          if (state_ == ClientState::kActive) {
            while (!in.empty() || got) {
              const std::size_t u = parser_.feed(in, packet_, got);
              in = in.subspan(u);
              if (got) on_packet(packet_, now_ns);
              if (!got && in.empty()) break;
            }
          }
          return;
        }
      }
      if (!got && in.empty()) break;
    }
  }
  stats_.bad_checksums = parser_.stats().bad_checksums;
  stats_.junk_bytes = parser_.stats().junk_bytes;
  if (now_ns < hs_deadline_ns_) return;
  // No (fitting) reply in time: start over, after a CLOSE every third try in case the robot is
  // open but silent; after too many tries, reopen the port.
  ++tries_;
  ++stats_.handshake_restarts;
  events_ |= kEventHandshakeRestart;
  if (tries_ >= params_.handshake_max_tries) {
    port_.close();
    next_port_try_ns_ = now_ns + params_.reconnect_period_ms * kMs;
    return;
  }
  if (tries_ % 3 == 0) {
    send_cmd(Cmd::kClose);
    if (params_.autobaud) {
      // Three silent waits at this rate: the robot may be listening at another one.
      int next = baud_candidate(++baud_index_);
      if (next == 0) {
        baud_index_ = 0;
        next = params_.baud;
      }
      port_.drain();
      port_.set_baud(next);
      port_.flush_input();
      parser_.reset();
    }
  }
  hs_ = Hs::kSync;
  sync_n_ = 0;
  send_cmd(Cmd::kSync0);
  hs_deadline_ns_ = now_ns + params_.sync_reply_timeout_ms * kMs;
}

void ArcosClient::on_handshake_packet(const Packet& p, TimeNs now_ns) {
  const bool is_sip = p.type == kTypeSipStopped || p.type == kTypeSipMoving;
  if (hs_ == Hs::kOpening) {
    if (is_sip) {
      // First SIP of the session: active.
      state_ = ClientState::kActive;
      ++robot_.session;
      if (reconnecting_) {
        ++stats_.reconnects;
        stats_.reconnected_at_ns = now_ns;
        events_ |= kEventReconnected;  // and kEventOdomGap if the counters started again
      } else {
        events_ |= kEventConnected;
      }
      have_first_sip_ = false;  // the new session's counters start the unwrap afresh
      sent_once_ = false;
      enable_confirm_until_ns_ = params_.enable_motors ? now_ns + kEnableConfirmNs : 0;
      last_enable_tx_ns_ = now_ns;
      stats_.last_sip_ns = now_ns;
      on_packet(p, now_ns);
      if (params_.autobaud && params_.switch_to_baud > port_.baud()) {
        static constexpr int kRates[] = {9600, 19200, 38400, 57600, 115200};
        for (int code = 0; code < 5; ++code) {
          if (kRates[code] != params_.switch_to_baud) continue;
          // The robot switches after this packet; a missing SIP at the new rate is a link loss,
          // and the reconnect's autobaud finds the robot's rate again.
          // Our own switch waits for the next cycle, so the robot has read the command at
          // the old rate first.
          if (send_int(Cmd::kHostBaud, code)) pending_baud_ = params_.switch_to_baud;
        }
      }
      return;
    }
    if (p.type == kTypeConfig) on_packet(p, now_ns);
    return;
  }
  if (is_sip) {
    // Already open (streaming from an earlier session): close it and start again.
    send_cmd(Cmd::kClose);
    begin_settle(now_ns);
    return;
  }
  if (p.type != sync_n_) {
    begin_settle(now_ns);  // out of sequence: restart at SYNC0
    return;
  }
  if (sync_n_ < 2) {
    ++sync_n_;
    send_cmd(sync_n_ == 1 ? Cmd::kSync1 : Cmd::kSync2);
    hs_deadline_ns_ = now_ns + params_.sync_reply_timeout_ms * kMs;
    return;
  }
  SyncReply reply;
  if (decode_sync_reply(p, reply) != DecodeStatus::kOk) {
    begin_settle(now_ns);
    return;
  }
  identity_ = reply;
  // Factors: the configured subclass wins (the robot wins on a mismatch only if none is set).
  const std::string& sub = params_.subclass.empty() ? identity_.subclass : params_.subclass;
  if (!factors_for_subclass(sub, factors_)) {
    events_ |= kEventUnknownSubclass;
    last_error_ = "the robot answers \"" + identity_.name + "\", class \"" + identity_.robot_class +
                  "\", subclass \"" + identity_.subclass +
                  "\": not a P3DX (p3dx or p3dx-sh, with accessory suffixes such as p3dx-sh-lms1xx); refused";
    send_cmd(Cmd::kClose);
    port_.close();
    state_ = ClientState::kInactive;  // a configuration problem: retrying will not help
    return;
  }
  if (params_.dist_conv_mm > 0.0) factors_.dist_conv_mm = params_.dist_conv_mm;
  if (params_.angle_conv_rad > 0.0) factors_.angle_conv_rad = params_.angle_conv_rad;
  send_int(Cmd::kOpen, 1);
  send_int(Cmd::kSonar, params_.sonar ? 1 : 0);
  if (params_.request_config) send_int(Cmd::kConfig, 1);
  // SETA and SETRA: a positive argument is the acceleration, a negative one the deceleration.
  if (params_.accel_mmps2 > 0.0) send_int(Cmd::kSetA, static_cast<int>(std::lround(params_.accel_mmps2)));
  if (params_.decel_mmps2 > 0.0) send_int(Cmd::kSetA, -static_cast<int>(std::lround(params_.decel_mmps2)));
  if (params_.rot_accel_dps2 > 0.0) send_int(Cmd::kSetRa, static_cast<int>(std::lround(params_.rot_accel_dps2)));
  if (params_.rot_decel_dps2 > 0.0) send_int(Cmd::kSetRa, -static_cast<int>(std::lround(params_.rot_decel_dps2)));
  if (params_.enable_motors) send_int(Cmd::kEnable, 1);
  hs_ = Hs::kOpening;
  // The first SIP is due within 100 ms of OPEN; a missing one counts against link_loss_ms.
  hs_deadline_ns_ = now_ns + params_.link_loss_ms * kMs;
}

void ArcosClient::read_input(TimeNs now_ns) {
  for (;;) {
    const IoResult r = port_.read_some(rx_buf_, 0);
    if (r.status == IoStatus::kDisconnected || r.status == IoStatus::kError) {
      lose_link(now_ns);
      return;
    }
    if (r.status != IoStatus::kOk || r.bytes == 0) break;
    std::span<const std::uint8_t> in(rx_buf_.data(), r.bytes);
    for (;;) {
      bool got = false;
      const std::size_t used = parser_.feed(in, packet_, got);
      in = in.subspan(used);
      if (got) on_packet(packet_, now_ns);
      if (state_ != ClientState::kActive) return;  // an immediate stop found the link gone
      if (!got && in.empty()) break;
    }
    if (r.bytes < rx_buf_.size()) break;
  }
  stats_.bad_checksums = parser_.stats().bad_checksums;
  stats_.junk_bytes = parser_.stats().junk_bytes;
}

void ArcosClient::on_packet(const Packet& p, TimeNs now_ns) {
  if (p.type == kTypeSipStopped || p.type == kTypeSipMoving) {
    if (decode_sip(p, sip_) == DecodeStatus::kOk) {
      robot_.wire_bytes = static_cast<std::uint16_t>(p.n + 3u);  // FA FB, N, then N bytes
      on_sip(sip_, now_ns);
    }
  } else if (p.type == kTypeConfig) {
    ConfigPacket c;
    if (decode_config(p, c) == DecodeStatus::kOk) config_ = std::move(c);
  }
}

void ArcosClient::on_sip(const Sip& s, TimeNs now_ns) {
  const TimeNs prev_sip_ns = stats_.last_sip_ns;
  ++stats_.sips;
  stats_.last_sip_ns = now_ns;
  if (!have_first_sip_) {
    // Start of a session: sign-extend the 15-bit counters (a robot at -1 mm reports 32767).
    have_first_sip_ = true;
    // A controller that kept counting across the lost link (a P3DX whose power stayed on) gives
    // the travel during the gap too: count on. One that starts again at exactly 0,0,0 was reset
    // (a power cycle; MobileSim at every disconnect): map it onto the last known pose, the gap's
    // travel lost (and reported as an odometry gap).
    const bool kept_counting = have_raw_ && (s.xpos_raw != 0 || s.ypos_raw != 0 || s.thpos_raw != 0);
    if (kept_counting) {
      x_counts_ += delta15(last_x_raw_, s.xpos_raw);
      y_counts_ += delta15(last_y_raw_, s.ypos_raw);
      th_counts_ += delta_th(last_th_raw_, s.thpos_raw);
    } else {
      x_counts_ = s.xpos_raw >= 0x4000 ? s.xpos_raw - 0x8000 : s.xpos_raw;
      y_counts_ = s.ypos_raw >= 0x4000 ? s.ypos_raw - 0x8000 : s.ypos_raw;
      th_counts_ = s.thpos_raw;
    }
    have_raw_ = true;
    if (!kept_counting && (robot_.session > 1 || robot_.sip_count > 0)) {
      events_ |= kEventOdomGap;
      // Continuity across sessions: the new counters' pose maps onto the last known pose.
      const core::Pose2 raw{x_counts_ * factors_.dist_conv_mm * 1e-3, y_counts_ * factors_.dist_conv_mm * 1e-3,
                            th_counts_ * factors_.angle_conv_rad};
      session_offset_ = robot_.odom * raw.inverse();
    }
  } else {
    const std::int64_t dx = delta15(last_x_raw_, s.xpos_raw), dy = delta15(last_y_raw_, s.ypos_raw);
    const std::int64_t dth = delta_th(last_th_raw_, s.thpos_raw);
    // A SIP that passed its 16-bit checksum with a step the robot cannot have driven since the
    // last one (a corruption the sum missed: two errors that cancel) is dropped and counted; the
    // odometry and the robot's state stay as the last good SIP left them. Twice the fastest a
    // P3DX drives or turns, over at least a SIP period, and a margin.
    const double dt_s = std::max(static_cast<double>(now_ns - prev_sip_ns) * 1e-9, 0.1);
    const double step_m = std::hypot(static_cast<double>(dx), static_cast<double>(dy)) * factors_.dist_conv_mm * 1e-3;
    const double turn_rad = std::abs(static_cast<double>(dth) * factors_.angle_conv_rad);
    if (step_m > 2.0 * std::max(params_.max_vel_mps, kFastestP3dx_mps) * dt_s + 0.05 ||
        turn_rad > 2.0 * std::max(params_.max_rotvel_dps, kFastestP3dxTurn_dps) * kDegToRad * dt_s + 0.1) {
      ++stats_.implausible_sips;
      return;
    }
    x_counts_ += dx;
    y_counts_ += dy;
    th_counts_ += dth;
  }
  last_x_raw_ = s.xpos_raw;
  last_y_raw_ = s.ypos_raw;
  last_th_raw_ = s.thpos_raw;
  const core::Pose2 raw{x_counts_ * factors_.dist_conv_mm * 1e-3, y_counts_ * factors_.dist_conv_mm * 1e-3,
                        th_counts_ * factors_.angle_conv_rad};
  robot_.odom = session_offset_ * raw;
  robot_.stamp_ns = now_ns;
  ++robot_.sip_count;
  robot_.left_mps = s.lvel_raw * factors_.vel_conv_mmps * 1e-3;
  robot_.right_mps = s.rvel_raw * factors_.vel_conv_mmps * 1e-3;
  robot_.v_mps = 0.5 * (robot_.left_mps + robot_.right_mps);
  robot_.w_radps = s.has(SipTail::kRotVel)
                       ? s.rotvel_raw * 0.1 * kDegToRad
                       : 0.5 * (s.rvel_raw - s.lvel_raw) * factors_.vel_conv_mmps * factors_.diff_conv;
  robot_.flags = s.flags;
  robot_.motors_enabled = s.motors_enabled();
  robot_.estop_pressed = s.estop_pressed();
  robot_.left_stall = s.left_stalled();
  robot_.right_stall = s.right_stalled();
  robot_.front_bumpers = s.front_bumpers();
  robot_.rear_bumpers = s.rear_bumpers();
  robot_.battery_v = s.has(SipTail::kBatteryX10) ? s.battery_x10 * 0.1 : s.battery_dv * 0.1;
  robot_.sonar_count = s.sonar_count;
  for (std::size_t i = 0; i < s.sonar_count; ++i) {
    const auto& so = s.sonars[i];
    if (so.number < kMaxSonars) robot_.sonar_range_m[so.number] = so.range_raw * factors_.range_conv_mm * 1e-3;
  }
  // Safety events on the rising edge; the stop itself is applied in write_output().
  const bool stall = robot_.left_stall || robot_.right_stall;
  if ((robot_.front_bumpers && !prev_front_) || (robot_.rear_bumpers && !prev_rear_)) events_ |= kEventBumper;
  if (stall && !prev_stall_) {
    events_ |= kEventStall;
    stall_latch_ns_ = now_ns;
  }
  if (robot_.estop_pressed && !prev_estop_) events_ |= kEventEStop;
  const bool new_bump = (robot_.front_bumpers && !prev_front_) || (robot_.rear_bumpers && !prev_rear_);
  prev_front_ = robot_.front_bumpers;
  prev_rear_ = robot_.rear_bumpers;
  prev_stall_ = stall;
  prev_estop_ = robot_.estop_pressed;
  if ((new_bump || (stall && stall_latch_ns_ == now_ns)) && state_ == ClientState::kActive) {
    // Stop at once, not at the next keep-alive.
    sent_once_ = false;
    write_output(now_ns);
  }
}

void ArcosClient::lose_link(TimeNs now_ns) {
  ++stats_.link_losses;
  stats_.link_lost_at_ns = now_ns;
  events_ |= kEventLinkLost;
  state_ = ClientState::kLinkLost;
  reconnecting_ = true;
  pending_baud_ = 0;
  port_.close();
  // Try at once (a port that vanished may already be back), then every reconnect period.
  next_port_try_ns_ = now_ns;
}

void ArcosClient::set_velocity(double v_mps, double w_radps, TimeNs now_ns) {
  const double vmax = params_.max_vel_mps, wmax = params_.max_rotvel_dps * kDegToRad;
  cmd_v_mps_ = std::isfinite(v_mps) ? std::clamp(v_mps, -vmax, vmax) : 0.0;
  cmd_w_radps_ = std::isfinite(w_radps) ? std::clamp(w_radps, -wmax, wmax) : 0.0;
  cmd_stamp_ns_ = now_ns;
  have_cmd_ = true;
  cmd_timed_out_ = false;
}

void ArcosClient::write_output(TimeNs now_ns) {
  double v = 0.0, w = 0.0;
  if (have_cmd_ && now_ns - cmd_stamp_ns_ <= params_.cmd_timeout_ms * kMs) {
    v = cmd_v_mps_;
    w = cmd_w_radps_;
  } else if (have_cmd_ && !cmd_timed_out_) {
    cmd_timed_out_ = true;
    if (cmd_v_mps_ != 0.0 || cmd_w_radps_ != 0.0) events_ |= kEventCmdTimeout;
  }
  // Bumpers: only motion away from the pressed side. Stall: stop until a newer command.
  if (robot_.front_bumpers) v = std::min(v, 0.0);
  if (robot_.rear_bumpers) v = std::max(v, 0.0);
  if (stall_latch_ns_ >= 0) {
    if (cmd_stamp_ns_ > stall_latch_ns_) {
      stall_latch_ns_ = -1;
    } else {
      v = w = 0.0;
    }
  }
  if (enable_confirm_until_ns_ > 0) {
    if (now_ns >= enable_confirm_until_ns_) {
      enable_confirm_until_ns_ = 0;
    } else if (!robot_.motors_enabled && now_ns - last_enable_tx_ns_ >= kEnableRetryNs) {
      if (!send_int(Cmd::kEnable, 1)) {
        lose_link(now_ns);
        return;
      }
      ++stats_.enable_retries;
      last_enable_tx_ns_ = now_ns;
    }
  }
  // A change the wire cannot carry (VEL in mm/s, RVEL in deg/s) is not sent again: at 9600 baud
  // every frame costs the line 7 ms.
  const bool changed = !sent_once_ || wire_velocity(v, w) != wire_velocity(sent_v_mps_, sent_w_radps_);
  const bool due = now_ns - last_tx_ns_ >= params_.pulse_period_ms * kMs;
  if (!changed && !due) return;
  bool ok;
  if (!changed && v == 0.0 && w == 0.0) {
    ok = send_cmd(Cmd::kPulse);
    ++stats_.pulses_tx;
  } else {
    ok = send_velocity(v, w);
    ++stats_.commands_tx;
  }
  if (!ok) {
    lose_link(now_ns);
    return;
  }
  sent_v_mps_ = v;
  sent_w_radps_ = w;
  sent_once_ = true;
  last_tx_ns_ = now_ns;
}

std::pair<int, int> ArcosClient::wire_velocity(double v_mps, double w_radps) const {
  if (params_.use_vel2) {
    const double half_track_mm = 1.0 / factors_.diff_conv;  // (R - L) / 2 * diff = w
    const double vl = v_mps * 1000.0 - w_radps * half_track_mm;
    const double vr = v_mps * 1000.0 + w_radps * half_track_mm;
    return {vel2_value(vl, vr, factors_.vel2_divisor_mmps), 0};
  }
  return {static_cast<int>(std::lround(v_mps * 1000.0 / factors_.vel_conv_mmps)),
          static_cast<int>(std::lround(w_radps / kDegToRad))};
}

bool ArcosClient::send_velocity(double v_mps, double w_radps) {
  const auto [first, second] = wire_velocity(v_mps, w_radps);
  if (params_.use_vel2) return send_int(Cmd::kVel2, first);
  return send_int(Cmd::kVel, first) && send_int(Cmd::kRVel, second);
}

bool ArcosClient::send(const Frame& f) {
  if (!port_.is_open()) return false;
  const IoResult r = port_.write_all(f.view(), 20);
  stats_.bytes_tx += r.bytes;
  if (r.status != IoStatus::kOk) return false;
  ++stats_.frames_tx;
  return true;
}

bool ArcosClient::send_cmd(Cmd c) {
  encode(c, frame_);
  return send(frame_);
}

bool ArcosClient::send_int(Cmd c, int v) {
  if (encode_int(c, v, frame_) != EncodeStatus::kOk) return false;
  return send(frame_);
}

ArcosStatus ArcosClient::deactivate(TimeNs now_ns) {
  (void)now_ns;
  if (state_ == ClientState::kUnconfigured || state_ == ClientState::kInactive) return ArcosStatus::kBadState;
  bool ok = true;
  if (port_.is_open()) {
    if (state_ == ClientState::kActive) {
      ok = send_velocity(0.0, 0.0) && send_int(Cmd::kEnable, 0);
    }
    ok = send_cmd(Cmd::kClose) && ok;
    port_.drain();
    port_.close();
  }
  have_cmd_ = false;
  state_ = ClientState::kInactive;
  return ok ? ArcosStatus::kOk : ArcosStatus::kWriteFailed;
}

}  // namespace splam::drivers::arcos
