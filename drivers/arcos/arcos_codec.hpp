#pragma once
// ARCOS (Pioneer controller) wire codec: pure, no I/O, no allocation on the packet path.
// Framing (../shared/protocols/ARCOS.md §1.1-1.3): FA FB | N | TYPE | DATA... | CK_hi CK_lo with
// N = 1 + len(DATA) + 2 (unsigned, up to 249), multi-byte data little-endian, checksum big-endian.
#include <array>
#include <cstddef>
#include <cstdint>
#include <span>
#include <string>
#include <string_view>

namespace splam::drivers::arcos {

inline constexpr std::uint8_t kHeader0 = 0xFA;
inline constexpr std::uint8_t kHeader1 = 0xFB;
inline constexpr std::size_t kMinN = 3;    // TYPE + 2 checksum bytes
inline constexpr std::size_t kMaxN = 249;  // MAN-AROS / MAN-LX maximum
inline constexpr std::size_t kMaxFrameBytes = 3 + kMaxN;
inline constexpr std::size_t kMaxDataBytes = kMaxN - 3;

/// Client command numbers (§1.5). Several share a number (SYNC0 = PULSE, SYNC1 = OPEN, ...).
enum class Cmd : std::uint8_t {
  kSync0 = 0, kPulse = 0,
  kSync1 = 1, kOpen = 1,
  kSync2 = 2, kClose = 2,
  kPolling = 3,
  kEnable = 4,
  kSetA = 5,
  kSetV = 6,
  kSetO = 7,
  kMove = 8,
  kRotate = 9,
  kSetRv = 10,
  kVel = 11,
  kHead = 12,
  kDHead = 13,
  kConfig = 18,
  kEncoder = 19,
  kRVel = 21,
  kSetRa = 23,
  kSonar = 28,
  kStop = 29,
  kVel2 = 32,
  kBumpStall = 44,
  kHostBaud = 50,
  kEStop = 55,
  kBatteryInfo = 62,
};

/// Argument type bytes (§1.3).
enum class ArgType : std::uint8_t { kInt = 0x3B, kNegInt = 0x1B, kStr = 0x2B };

/// Server packet types (§1.5).
inline constexpr std::uint8_t kTypeSipStopped = 0x32;
inline constexpr std::uint8_t kTypeSipMoving = 0x33;
inline constexpr std::uint8_t kTypeConfig = 0x20;
inline constexpr std::uint8_t kTypeEncoder = 0x90;

/// The §1.2 checksum over TYPE..end of DATA.
std::uint16_t checksum(std::span<const std::uint8_t> body);

/// One encoded frame (caller-owned storage, no heap).
struct Frame {
  std::array<std::uint8_t, kMaxFrameBytes> bytes{};
  std::size_t size = 0;
  std::span<const std::uint8_t> view() const { return {bytes.data(), size}; }
};

enum class EncodeStatus : std::uint8_t { kOk, kValueOutOfRange, kTooLong };

/// [rt] A command without argument (SYNC0-2, PULSE, OPEN, CLOSE, SETO, E_STOP, STOP).
EncodeStatus encode(Cmd cmd, Frame& out);
/// [rt] A command with an int argument: 3B|1B then the magnitude LSB first; |value| <= 32767.
EncodeStatus encode_int(Cmd cmd, int value, Frame& out);
/// [rt] A command with a length-prefixed string argument (at most 199 bytes, as ARIA refuses more).
EncodeStatus encode_str(Cmd cmd, std::string_view text, Frame& out);
/// [rt] Any server or client packet from a type byte and raw data (the emulator tests, replies).
EncodeStatus encode_raw(std::uint8_t type, std::span<const std::uint8_t> data, Frame& out);
/// The VEL2 int: high byte left wheel, low byte right wheel, signed, in units of divisor mm/s.
/// Wheel speeds are rounded and clamped to the signed-byte range.
int vel2_value(double left_mmps, double right_mmps, double vel2_divisor_mmps = 20.0);

/// One whole, checksum-verified packet: the type byte and the data after it.
struct Packet {
  std::uint8_t type = 0;
  std::uint8_t n = 0;  // the wire length byte
  std::array<std::uint8_t, kMaxDataBytes> data{};
  std::size_t size = 0;  // data bytes (n - 3)
  std::span<const std::uint8_t> view() const { return {data.data(), size}; }
};

/// Streaming parser with explicit state owned by its caller: feed it any bytes in any chunks and
/// it yields whole checked packets. Junk before FA FB is skipped; a bad N (below 3 or above 249) or
/// a bad checksum drops only the first header byte and the search restarts right after it, so a
/// good packet hidden inside a corrupt one is still found.
class PacketParser {
 public:
  struct Stats {
    std::uint64_t packets = 0;
    std::uint64_t junk_bytes = 0;     // bytes skipped while looking for FA FB
    std::uint64_t bad_checksums = 0;
    std::uint64_t bad_lengths = 0;    // N out of [3, 249]
  };

  /// [rt] Consumes bytes from `in` until one packet is complete or `in` is used up. Returns the
  /// number of bytes consumed; `got` tells whether `out` now holds a packet. Call again with the
  /// rest of the input until it returns 0 bytes and no packet.
  std::size_t feed(std::span<const std::uint8_t> in, Packet& out, bool& got);

  const Stats& stats() const { return stats_; }
  /// Drops any partial packet (e.g. after a reconnect); counters stay.
  void reset() { len_ = 0; }
  /// Bytes held of a partial packet.
  std::size_t pending() const { return len_; }

 private:
  /// Examines the buffer; returns true and fills out when a packet is ready.
  bool try_extract(Packet& out);
  void drop_front(std::size_t count);

  std::array<std::uint8_t, kMaxFrameBytes> buf_{};
  std::size_t len_ = 0;
  Stats stats_;
};

// ---------------------------------------------------------------- decoded server packets

enum class DecodeStatus : std::uint8_t { kOk, kWrongType, kTruncated, kBadValue };

/// SYNC replies: type 0 and 1 are echoes; type 2 carries name, class, subclass (NUL-terminated).
struct SyncReply {
  std::uint8_t seq = 0;
  std::string name, robot_class, subclass;
};
DecodeStatus decode_sync_reply(const Packet& p, SyncReply& out);

inline constexpr std::size_t kMaxSonars = 32;

/// Trailing SIP fields, in wire order; a SIP carries a prefix of them (§1.6).
enum class SipTail : std::uint8_t {
  kGripState, kAnPort, kAnalog, kDigIn, kDigOut, kBatteryX10, kChargeState, kRotVel,
  kFaultFlags, kLatVel, kTemperature, kStateOfCharge, kMicroTime, kFlags3, kCount
};

/// Standard SIP (0x32 / 0x33), raw units as on the wire.
struct Sip {
  bool moving = false;            // type 0x33
  std::uint16_t xpos_raw = 0;     // 15 valid bits
  std::uint16_t ypos_raw = 0;
  std::int16_t thpos_raw = 0;     // AngleConvFactor units
  std::int16_t lvel_raw = 0;      // VelConvFactor units
  std::int16_t rvel_raw = 0;
  std::uint8_t battery_dv = 0;    // 0.1 V
  std::uint16_t stall_bumpers = 0;
  std::int16_t control_raw = 0;
  std::uint16_t flags = 0;
  std::uint8_t compass = 0;       // 2 degree units
  std::uint8_t sonar_count = 0;
  struct Sonar { std::uint8_t number = 0; std::uint16_t range_raw = 0; };
  std::array<Sonar, kMaxSonars> sonars{};
  // Trailing fields: valid where has(field).
  std::uint8_t grip_state = 0, anport = 0, analog = 0, digin = 0, digout = 0;
  std::uint16_t battery_x10 = 0;
  std::uint8_t charge_state = 0;
  std::int16_t rotvel_raw = 0;    // 0.1 deg/s
  std::uint16_t fault_flags = 0;
  std::int16_t latvel_raw = 0;
  std::int8_t temperature_c = 0;
  std::uint8_t state_of_charge = 0;
  std::uint32_t micro_time = 0;
  std::uint32_t flags3 = 0;
  std::uint8_t tail_count = 0;     // how many SipTail fields were present
  std::uint8_t ignored_bytes = 0;  // a partial field at the end, ignored

  bool has(SipTail f) const { return static_cast<std::uint8_t>(f) < tail_count; }
  bool left_stalled() const { return (stall_bumpers & 0x0001) != 0; }
  bool right_stalled() const { return (stall_bumpers & 0x0100) != 0; }
  std::uint8_t rear_bumpers() const { return static_cast<std::uint8_t>((stall_bumpers >> 1) & 0x7F); }
  std::uint8_t front_bumpers() const { return static_cast<std::uint8_t>((stall_bumpers >> 9) & 0x7F); }
  bool motors_enabled() const { return (flags & 0x0001) != 0; }
  bool estop_pressed() const { return (flags & 0x0020) != 0; }
};
/// [rt] Decodes a standard SIP; kTruncated if the mandatory part or the sonar list is cut short.
DecodeStatus decode_sip(const Packet& p, Sip& out);

/// ENCODERpac 0x90: left and right encoder counts, 4-byte ints.
struct EncoderPacket { std::int32_t left = 0, right = 0; };
DecodeStatus decode_encoder(const Packet& p, EncoderPacket& out);

/// CONFIGpac 0x20. The layout is only in ARIA's reader; the leading identity strings are certain,
/// the numeric fields after them are read in the order documented there and only while bytes
/// remain (fields_present counts them). The daemon uses none of it for correctness.
struct ConfigPacket {
  std::string robot_type, subtype, serial;
  std::uint8_t four_mots = 0;
  std::int16_t rotvel_top_dps = 0, transvel_top_mmps = 0, rotaccel_top_dps2 = 0,
               transaccel_top_mmps2 = 0, pwm_max = 0;
  std::string name;
  std::uint8_t sip_cycle_ms = 0, host_baud = 0, aux_baud = 0;
  std::uint16_t has_gripper = 0, front_sonar = 0;
  std::uint8_t rear_sonar = 0;
  std::uint16_t low_battery_dv = 0, rev_count = 0, watchdog_ms = 0;
  std::uint8_t normal_mpacs = 0;
  std::uint16_t stall_val = 0, stall_count = 0, joy_vel = 0, joy_rotvel = 0;
  std::uint16_t rotvel_max_dps = 0, transvel_max_mmps = 0, rot_accel = 0, rot_decel = 0;
  std::uint16_t rot_kp = 0, rot_kv = 0, rot_ki = 0;
  std::uint16_t trans_accel = 0, trans_decel = 0, trans_kp = 0, trans_kv = 0, trans_ki = 0;
  std::uint8_t front_bumps = 0, rear_bumps = 0, has_charger = 0, sonar_cycle = 0, autobaud = 0;
  // Later firmware and simulators append more (the order of ARIA's reader, docs/interop.md): a
  // 101-byte CONFIGpac ends at autobaud, AMRISim's 124-byte one goes on; each is read only while
  // bytes remain.
  std::uint8_t gyro_type = 0;
  std::int16_t drift_factor = 0;
  std::uint8_t aux2_baud = 0, aux3_baud = 0;
  std::uint16_t ticks_mm = 0, shutdown_voltage = 0;
  std::string firmware_version;
  std::uint16_t gyro_cw = 0, gyro_ccw = 0;
  std::uint8_t kinematics_delay = 0;
  std::uint16_t latvel_top = 0, lataccel_top = 0, latvel_max = 0, lat_accel = 0, lat_decel = 0;
  std::uint16_t charge_threshold = 0;
  std::uint8_t pdb_port = 0;
  std::uint16_t gyro_rate_limit = 0;
  std::int8_t high_temperature_shutdown = -128;  // -128: not sent
  std::uint16_t power_bits = 0;
  std::uint8_t battery_type = 0;
  std::uint16_t soc_low = 0, soc_shutdown = 0;
  std::string bootloader_version;
  std::uint32_t config_flags = 0;
  std::int16_t gyro_fw_version = 0;
  int fields_present = 0;  // fields decoded after the three leading strings (name included)
};
DecodeStatus decode_config(const Packet& p, ConfigPacket& out);

// ---------------------------------------------------------------- odometry helpers

/// Signed difference of two 15-bit position counters, taking the shorter way round the wrap.
/// Legal per-SIP steps are far below half the range (16384 units, 7.9 m at 0.485), so any real
/// step is kept whole.
inline int delta15(std::uint16_t prev_raw, std::uint16_t now_raw) {
  int d = (static_cast<int>(now_raw & 0x7FFF) - static_cast<int>(prev_raw & 0x7FFF)) & 0x7FFF;
  if (d >= 0x4000) d -= 0x8000;
  return d;
}
/// Signed difference of two 16-bit heading counters (either 0..4095 or signed: only deltas used).
inline int delta_th(std::int16_t prev_raw, std::int16_t now_raw, int counts_per_rev = 4096) {
  int d = (static_cast<int>(now_raw) - static_cast<int>(prev_raw)) % counts_per_rev;
  if (d > counts_per_rev / 2) d -= counts_per_rev;
  if (d <= -counts_per_rev / 2) d += counts_per_rev;
  return d;
}

}  // namespace splam::drivers::arcos
