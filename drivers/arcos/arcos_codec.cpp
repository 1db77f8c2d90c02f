#include "drivers/arcos/arcos_codec.hpp"

#include <algorithm>
#include <cmath>
#include <cstring>

namespace splam::drivers::arcos {

std::uint16_t checksum(std::span<const std::uint8_t> body) {
  std::uint32_t c = 0;
  std::size_t i = 0;
  for (; i + 1 < body.size(); i += 2) {
    c = (c + ((static_cast<std::uint32_t>(body[i]) << 8) | body[i + 1])) & 0xFFFFu;
  }
  if (i < body.size()) c ^= body[i];
  return static_cast<std::uint16_t>(c);
}

namespace {

// Writes header, N, type and data, then the checksum; data_len already validated.
void finish_frame(std::uint8_t type, const std::uint8_t* data, std::size_t data_len, Frame& out) {
  out.bytes[0] = kHeader0;
  out.bytes[1] = kHeader1;
  out.bytes[2] = static_cast<std::uint8_t>(data_len + 3);
  out.bytes[3] = type;
  if (data_len > 0) std::memcpy(&out.bytes[4], data, data_len);
  const std::uint16_t ck = checksum({&out.bytes[3], data_len + 1});
  out.bytes[4 + data_len] = static_cast<std::uint8_t>(ck >> 8);
  out.bytes[5 + data_len] = static_cast<std::uint8_t>(ck & 0xFF);
  out.size = data_len + 6;
}

}  // namespace

EncodeStatus encode_raw(std::uint8_t type, std::span<const std::uint8_t> data, Frame& out) {
  if (data.size() > kMaxDataBytes) return EncodeStatus::kTooLong;
  finish_frame(type, data.data(), data.size(), out);
  return EncodeStatus::kOk;
}

EncodeStatus encode(Cmd cmd, Frame& out) {
  finish_frame(static_cast<std::uint8_t>(cmd), nullptr, 0, out);
  return EncodeStatus::kOk;
}

EncodeStatus encode_int(Cmd cmd, int value, Frame& out) {
  if (value > 32767 || value < -32767) return EncodeStatus::kValueOutOfRange;
  const bool neg = value < 0;
  const unsigned mag = static_cast<unsigned>(neg ? -value : value);
  const std::uint8_t data[3] = {static_cast<std::uint8_t>(neg ? ArgType::kNegInt : ArgType::kInt),
                                static_cast<std::uint8_t>(mag & 0xFF),
                                static_cast<std::uint8_t>((mag >> 8) & 0xFF)};
  finish_frame(static_cast<std::uint8_t>(cmd), data, 3, out);
  return EncodeStatus::kOk;
}

EncodeStatus encode_str(Cmd cmd, std::string_view text, Frame& out) {
  if (text.size() > 199) return EncodeStatus::kTooLong;
  std::array<std::uint8_t, 201> data{};
  data[0] = static_cast<std::uint8_t>(ArgType::kStr);
  data[1] = static_cast<std::uint8_t>(text.size());
  std::memcpy(&data[2], text.data(), text.size());
  finish_frame(static_cast<std::uint8_t>(cmd), data.data(), text.size() + 2, out);
  return EncodeStatus::kOk;
}

int vel2_value(double left_mmps, double right_mmps, double vel2_divisor_mmps) {
  auto to_byte = [&](double v) {
    const double u = std::round(v / vel2_divisor_mmps);
    return static_cast<int>(std::clamp(u, -127.0, 127.0));
  };
  const int left = to_byte(left_mmps), right = to_byte(right_mmps);
  // A 16-bit pattern: left in the high byte, right's two's complement in the low byte; as a
  // signed 16-bit number, so the int encoding carries the sign (§1.10 note on VEL2).
  const std::uint16_t bits = static_cast<std::uint16_t>(((left & 0xFF) << 8) | (right & 0xFF));
  return static_cast<std::int16_t>(bits);
}

// ---------------------------------------------------------------- parser

void PacketParser::drop_front(std::size_t count) {
  if (count >= len_) {
    len_ = 0;
    return;
  }
  std::memmove(buf_.data(), buf_.data() + count, len_ - count);
  len_ -= count;
}

bool PacketParser::try_extract(Packet& out) {
  for (;;) {
    if (len_ == 0) return false;
    if (buf_[0] != kHeader0) {
      // Skip to the next candidate header byte in one move.
      std::size_t i = 1;
      while (i < len_ && buf_[i] != kHeader0) ++i;
      stats_.junk_bytes += i;
      drop_front(i);
      continue;
    }
    if (len_ < 2) return false;
    if (buf_[1] != kHeader1) {
      ++stats_.junk_bytes;
      drop_front(1);
      continue;
    }
    if (len_ < 3) return false;
    const std::size_t n = buf_[2];  // unsigned: N = 137 is legal
    if (n < kMinN || n > kMaxN) {
      ++stats_.bad_lengths;
      ++stats_.junk_bytes;
      drop_front(1);
      continue;
    }
    if (len_ < 3 + n) return false;
    const std::size_t body = n - 2;  // TYPE + DATA
    const std::uint16_t want = checksum({&buf_[3], body});
    const std::uint16_t got = static_cast<std::uint16_t>((buf_[3 + body] << 8) | buf_[4 + body]);
    if (want != got) {
      ++stats_.bad_checksums;
      drop_front(1);
      continue;
    }
    out.type = buf_[3];
    out.n = static_cast<std::uint8_t>(n);
    out.size = body - 1;
    if (out.size > 0) std::memcpy(out.data.data(), &buf_[4], out.size);
    ++stats_.packets;
    drop_front(3 + n);
    return true;
  }
}

std::size_t PacketParser::feed(std::span<const std::uint8_t> in, Packet& out, bool& got) {
  got = false;
  // Bytes left in the buffer from a previous call may already hold a packet (after a resync).
  if (try_extract(out)) {
    got = true;
    return 0;
  }
  std::size_t used = 0;
  while (used < in.size()) {
    // Fast path while idle: skip junk without copying it.
    if (len_ == 0 && in[used] != kHeader0) {
      ++stats_.junk_bytes;
      ++used;
      continue;
    }
    // Copy as much as can complete the current frame, then examine.
    std::size_t want = 1;
    if (len_ >= 3) {
      const std::size_t n = buf_[2];
      if (n >= kMinN && n <= kMaxN && len_ < 3 + n) want = 3 + n - len_;
    }
    const std::size_t take = std::min(want, in.size() - used);
    std::memcpy(&buf_[len_], &in[used], take);
    len_ += take;
    used += take;
    if (try_extract(out)) {
      got = true;
      return used;
    }
  }
  return used;
}

// ---------------------------------------------------------------- decoders

namespace {

// Bounded little-endian reader over a packet's data.
struct Reader {
  std::span<const std::uint8_t> d;
  std::size_t pos = 0;
  std::size_t left() const { return d.size() - pos; }
  std::uint8_t u8() { return d[pos++]; }
  std::uint16_t u16() {
    const std::uint16_t v = static_cast<std::uint16_t>(d[pos] | (d[pos + 1] << 8));
    pos += 2;
    return v;
  }
  std::int16_t s16() { return static_cast<std::int16_t>(u16()); }
  std::uint32_t u32() {
    const std::uint32_t v = static_cast<std::uint32_t>(d[pos]) | (static_cast<std::uint32_t>(d[pos + 1]) << 8) |
                            (static_cast<std::uint32_t>(d[pos + 2]) << 16) |
                            (static_cast<std::uint32_t>(d[pos + 3]) << 24);
    pos += 4;
    return v;
  }
  // A NUL-terminated string; false if no NUL before the end.
  bool cstr(std::string& s) {
    const std::size_t start = pos;
    while (pos < d.size() && d[pos] != 0) ++pos;
    if (pos >= d.size()) return false;
    s.assign(reinterpret_cast<const char*>(d.data() + start), pos - start);
    ++pos;
    return true;
  }
};

}  // namespace

DecodeStatus decode_sync_reply(const Packet& p, SyncReply& out) {
  if (p.type > 2) return DecodeStatus::kWrongType;
  out.seq = p.type;
  out.name.clear();
  out.robot_class.clear();
  out.subclass.clear();
  if (p.type < 2) return DecodeStatus::kOk;
  Reader r{p.view()};
  if (!r.cstr(out.name) || !r.cstr(out.robot_class) || !r.cstr(out.subclass)) {
    return DecodeStatus::kTruncated;
  }
  return DecodeStatus::kOk;
}

DecodeStatus decode_sip(const Packet& p, Sip& out) {
  if (p.type != kTypeSipStopped && p.type != kTypeSipMoving) return DecodeStatus::kWrongType;
  Reader r{p.view()};
  if (r.left() < 19) return DecodeStatus::kTruncated;
  out.moving = p.type == kTypeSipMoving;
  out.xpos_raw = r.u16() & 0x7FFF;
  out.ypos_raw = r.u16() & 0x7FFF;
  out.thpos_raw = r.s16();
  out.lvel_raw = r.s16();
  out.rvel_raw = r.s16();
  out.battery_dv = r.u8();
  out.stall_bumpers = r.u16();
  out.control_raw = r.s16();
  out.flags = r.u16();
  out.compass = r.u8();
  out.sonar_count = r.u8();
  if (out.sonar_count > kMaxSonars) return DecodeStatus::kBadValue;
  if (r.left() < 3u * out.sonar_count) return DecodeStatus::kTruncated;
  for (std::size_t i = 0; i < out.sonar_count; ++i) {
    out.sonars[i].number = r.u8();
    out.sonars[i].range_raw = r.u16();
  }
  // Trailing fields: each read only if all its bytes remain (ARIA reads them the same way).
  static constexpr std::uint8_t kWidth[] = {1, 1, 1, 1, 1, 2, 1, 2, 2, 2, 1, 1, 4, 4};
  static_assert(sizeof(kWidth) == static_cast<std::size_t>(SipTail::kCount));
  out.tail_count = 0;
  for (std::uint8_t f = 0; f < static_cast<std::uint8_t>(SipTail::kCount); ++f) {
    if (r.left() < kWidth[f]) break;
    switch (static_cast<SipTail>(f)) {
      case SipTail::kGripState: out.grip_state = r.u8(); break;
      case SipTail::kAnPort: out.anport = r.u8(); break;
      case SipTail::kAnalog: out.analog = r.u8(); break;
      case SipTail::kDigIn: out.digin = r.u8(); break;
      case SipTail::kDigOut: out.digout = r.u8(); break;
      case SipTail::kBatteryX10: out.battery_x10 = r.u16(); break;
      case SipTail::kChargeState: out.charge_state = r.u8(); break;
      case SipTail::kRotVel: out.rotvel_raw = r.s16(); break;
      case SipTail::kFaultFlags: out.fault_flags = r.u16(); break;
      case SipTail::kLatVel: out.latvel_raw = r.s16(); break;
      case SipTail::kTemperature: out.temperature_c = static_cast<std::int8_t>(r.u8()); break;
      case SipTail::kStateOfCharge: out.state_of_charge = r.u8(); break;
      case SipTail::kMicroTime: out.micro_time = r.u32(); break;
      case SipTail::kFlags3: out.flags3 = r.u32(); break;
      case SipTail::kCount: break;
    }
    out.tail_count = static_cast<std::uint8_t>(f + 1);
  }
  out.ignored_bytes = static_cast<std::uint8_t>(r.left());
  return DecodeStatus::kOk;
}

DecodeStatus decode_encoder(const Packet& p, EncoderPacket& out) {
  if (p.type != kTypeEncoder) return DecodeStatus::kWrongType;
  Reader r{p.view()};
  if (r.left() < 8) return DecodeStatus::kTruncated;
  out.left = static_cast<std::int32_t>(r.u32());
  out.right = static_cast<std::int32_t>(r.u32());
  return DecodeStatus::kOk;
}

DecodeStatus decode_config(const Packet& p, ConfigPacket& out) {
  if (p.type != kTypeConfig) return DecodeStatus::kWrongType;
  out = ConfigPacket{};
  Reader r{p.view()};
  if (!r.cstr(out.robot_type) || !r.cstr(out.subtype) || !r.cstr(out.serial)) {
    return DecodeStatus::kTruncated;
  }
  int& k = out.fields_present;
  auto u8 = [&](std::uint8_t& v) { if (r.left() < 1) return false; v = r.u8(); ++k; return true; };
  auto u16 = [&](std::uint16_t& v) { if (r.left() < 2) return false; v = r.u16(); ++k; return true; };
  auto s16 = [&](std::int16_t& v) { if (r.left() < 2) return false; v = r.s16(); ++k; return true; };
  if (!u8(out.four_mots) || !s16(out.rotvel_top_dps) || !s16(out.transvel_top_mmps) ||
      !s16(out.rotaccel_top_dps2) || !s16(out.transaccel_top_mmps2) || !s16(out.pwm_max)) {
    return DecodeStatus::kOk;
  }
  if (!r.cstr(out.name)) return DecodeStatus::kOk;
  ++k;
  auto s8 = [&](std::int8_t& v) { if (r.left() < 1) return false; v = static_cast<std::int8_t>(r.u8()); ++k; return true; };
  auto u32 = [&](std::uint32_t& v) { if (r.left() < 4) return false; v = r.u32(); ++k; return true; };
  auto str = [&](std::string& v) { if (r.left() < 1 || !r.cstr(v)) return false; ++k; return true; };
  (void)(u8(out.sip_cycle_ms) && u8(out.host_baud) && u8(out.aux_baud) && u16(out.has_gripper) &&
         u16(out.front_sonar) && u8(out.rear_sonar) && u16(out.low_battery_dv) &&
         u16(out.rev_count) && u16(out.watchdog_ms) && u8(out.normal_mpacs) &&
         u16(out.stall_val) && u16(out.stall_count) && u16(out.joy_vel) && u16(out.joy_rotvel) &&
         u16(out.rotvel_max_dps) && u16(out.transvel_max_mmps) && u16(out.rot_accel) &&
         u16(out.rot_decel) && u16(out.rot_kp) && u16(out.rot_kv) && u16(out.rot_ki) &&
         u16(out.trans_accel) && u16(out.trans_decel) && u16(out.trans_kp) &&
         u16(out.trans_kv) && u16(out.trans_ki) && u8(out.front_bumps) && u8(out.rear_bumps) &&
         u8(out.has_charger) && u8(out.sonar_cycle) && u8(out.autobaud) &&
         u8(out.gyro_type) && s16(out.drift_factor) && u8(out.aux2_baud) && u8(out.aux3_baud) &&
         u16(out.ticks_mm) && u16(out.shutdown_voltage) && str(out.firmware_version) &&
         u16(out.gyro_cw) && u16(out.gyro_ccw) && u8(out.kinematics_delay) && u16(out.latvel_top) &&
         u16(out.lataccel_top) && u16(out.latvel_max) && u16(out.lat_accel) && u16(out.lat_decel) &&
         u16(out.charge_threshold) && u8(out.pdb_port) && u16(out.gyro_rate_limit) &&
         s8(out.high_temperature_shutdown) && u16(out.power_bits) && u8(out.battery_type) &&
         u16(out.soc_low) && u16(out.soc_shutdown) && str(out.bootloader_version) &&
         u32(out.config_flags) && s16(out.gyro_fw_version));
  return DecodeStatus::kOk;
}

}  // namespace splam::drivers::arcos
