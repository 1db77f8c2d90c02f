#pragma once
// The emulated P3DX's own ARCOS framing, written apart from drivers/arcos on purpose: one misreading
// of the protocol must not hide by being on both sides. Both are pinned by the golden frames of
// ../shared/protocols/ARCOS.md §1.2/§1.10 (tests/hil/p3dx/test_p3dx_wire.cpp).
#include <cstddef>
#include <cstdint>
#include <string_view>
#include <vector>

namespace splam::hil::p3dx {

/// Builds one server packet: start(type), append fields little-endian, then finish() adds the header,
/// N and the checksum. Emulator-side code, so a vector is fine.
class PacketWriter {
 public:
  explicit PacketWriter(std::uint8_t type) { body_.push_back(type); }
  PacketWriter& u8(std::uint8_t v) { body_.push_back(v); return *this; }
  PacketWriter& u16(std::uint16_t v) {
    body_.push_back(static_cast<std::uint8_t>(v));
    body_.push_back(static_cast<std::uint8_t>(v >> 8));
    return *this;
  }
  PacketWriter& s16(std::int16_t v) { return u16(static_cast<std::uint16_t>(v)); }
  PacketWriter& u32(std::uint32_t v) { return u16(static_cast<std::uint16_t>(v)).u16(static_cast<std::uint16_t>(v >> 16)); }
  PacketWriter& cstr(std::string_view s) {
    body_.insert(body_.end(), s.begin(), s.end());
    body_.push_back(0);
    return *this;
  }
  /// The whole frame, FA FB N ... CK_hi CK_lo.
  std::vector<std::uint8_t> finish() const;

 private:
  std::vector<std::uint8_t> body_;  // type + data
};

/// The ARCOS checksum over type..data (pairs big-endian, an odd last byte XORed into the low byte).
std::uint16_t wire_checksum(const std::uint8_t* body, std::size_t len);

/// A client command as the emulator receives it.
struct Command {
  std::uint8_t number = 0;
  enum class Arg : std::uint8_t { kNone, kInt, kString, kOther } arg = Arg::kNone;
  int value = 0;                   // kInt: signed value
  std::vector<std::uint8_t> data;  // everything after the command byte
};

/// Byte-at-a-time receiver: hunts for FA FB, reads N, collects the rest, checks the sum.
class CommandReceiver {
 public:
  /// Takes one byte; returns true when `out` holds a whole, checked command.
  bool push(std::uint8_t b, Command& out);
  std::uint64_t bad_checksums() const { return bad_checksums_; }
  std::uint64_t junk_bytes() const { return junk_; }

 private:
  enum class St : std::uint8_t { kHunt0, kHunt1, kLength, kBody } st_ = St::kHunt0;
  std::size_t need_ = 0;
  std::vector<std::uint8_t> body_;  // type..checksum
  std::uint64_t bad_checksums_ = 0, junk_ = 0;
};

}  // namespace splam::hil::p3dx
