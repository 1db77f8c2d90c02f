// Interop (issue 19): CONFIGpacs of different lengths. p3dx-sim's used to end at the autobaud byte
// (101 bytes for subclass p3dx), AMRISim's is 124 bytes; the client decodes both, the later fields
// (ARIA's reader's order, docs/interop.md) only as far as bytes remain.
#include <catch2/catch.hpp>

#include <cstdint>
#include <string>
#include <vector>

#include "drivers/arcos/arcos_codec.hpp"

namespace arcos = splam::drivers::arcos;

namespace {

struct Body {
  std::vector<std::uint8_t> d;
  Body& u8(int v) { d.push_back(static_cast<std::uint8_t>(v)); return *this; }
  Body& u16(int v) { u8(v & 0xFF); return u8((v >> 8) & 0xFF); }
  Body& str(const std::string& s) { d.insert(d.end(), s.begin(), s.end()); return u8(0); }
};

// Everything up to autobaud: the layout both lengths share.
Body common(const std::string& sub, const std::string& serial, const std::string& name) {
  Body b;
  b.str("Pioneer").str(sub).str(serial).u8(0).u16(500).u16(2200).u16(300).u16(1000).u16(1023).str(name);
  b.u8(100).u8(0).u8(0).u16(0).u16(1).u8(1).u16(110).u16(16570).u16(2000).u8(0);
  b.u16(0).u16(0).u16(300).u16(100).u16(300).u16(1500).u16(100).u16(100).u16(40).u16(20).u16(0);
  b.u16(300).u16(300).u16(30).u16(10).u16(0);
  b.u8(5).u8(5).u8(0).u8(40).u8(2);
  return b;
}

arcos::Packet packet_of(const Body& b, std::size_t* frame_bytes) {
  arcos::Frame f;
  REQUIRE(arcos::encode_raw(arcos::kTypeConfig, b.d, f) == arcos::EncodeStatus::kOk);
  *frame_bytes = f.size;
  arcos::PacketParser parser;
  arcos::Packet p;
  bool got = false;
  parser.feed(f.view(), p, got);
  REQUIRE(got);
  return p;
}

}  // namespace

TEST_CASE("arcos interop: a 101-byte and a 124-byte CONFIGpac both decode", "[drivers][arcos][interop]") {
  // 101 bytes: p3dx-sim's old packet for subclass p3dx.
  std::size_t n101 = 0;
  const arcos::Packet short_p = packet_of(common("p3dx", "SIM0001", "splam-p3dx"), &n101);
  REQUIRE(n101 == 101);
  arcos::ConfigPacket a;
  REQUIRE(arcos::decode_config(short_p, a) == arcos::DecodeStatus::kOk);
  CHECK(a.subtype == "p3dx");
  CHECK(a.watchdog_ms == 2000);
  CHECK(a.transvel_max_mmps == 1500);
  CHECK(a.autobaud == 2);
  const int fields_to_autobaud = a.fields_present;
  CHECK(a.firmware_version.empty());
  CHECK(a.high_temperature_shutdown == -128);  // not sent

  // 124 bytes: AMRISim's length (strings "Pioneer", "p3dx", "SIM", §1.10), ending after the charge
  // threshold (built from the layout: the capture's bytes are not in the repository).
  Body b = common("p3dx", "SIM", "AMRISim");
  b.u8(0).u16(static_cast<std::uint16_t>(-3)).u8(1).u8(2).u16(128).u16(115).str("1.1");
  b.u16(0).u16(0).u8(5).u16(0).u16(0).u16(0).u16(0).u16(0).u16(77);
  std::size_t n124 = 0;
  const arcos::Packet long_p = packet_of(b, &n124);
  REQUIRE(n124 == 124);
  arcos::ConfigPacket c;
  REQUIRE(arcos::decode_config(long_p, c) == arcos::DecodeStatus::kOk);
  CHECK(c.serial == "SIM");
  CHECK(c.name == "AMRISim");
  CHECK(c.autobaud == 2);
  CHECK(c.drift_factor == -3);
  CHECK(c.aux2_baud == 1);
  CHECK(c.aux3_baud == 2);
  CHECK(c.ticks_mm == 128);
  CHECK(c.shutdown_voltage == 115);
  CHECK(c.firmware_version == "1.1");
  CHECK(c.kinematics_delay == 5);
  CHECK(c.charge_threshold == 77);
  CHECK(c.fields_present == fields_to_autobaud + 16);
  CHECK(c.pdb_port == 0);                      // not sent
  CHECK(c.high_temperature_shutdown == -128);  // not sent
}
