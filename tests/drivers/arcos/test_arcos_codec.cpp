// The ARCOS codec against the golden bytes of ../shared/protocols/ARCOS.md (§1.2, §1.10), and the
// streaming parser against splits, junk, truncation, bad checksums, long packets and noise.
#include <catch2/catch.hpp>

#include <cstdint>
#include <cstring>
#include <random>
#include <vector>

#include "drivers/arcos/arcos_codec.hpp"
#include "rt/alloc_counter.hpp"

using namespace splam::drivers::arcos;
using Bytes = std::vector<std::uint8_t>;

namespace {

Bytes frame_bytes(const Frame& f) { return Bytes(f.view().begin(), f.view().end()); }

// Golden frames, copied from the protocol page.
const Bytes kSync0 = {0xFA, 0xFB, 0x03, 0x00, 0x00, 0x00};
const Bytes kSync1 = {0xFA, 0xFB, 0x03, 0x01, 0x00, 0x01};
const Bytes kSync2 = {0xFA, 0xFB, 0x03, 0x02, 0x00, 0x02};
const Bytes kEnable1 = {0xFA, 0xFB, 0x06, 0x04, 0x3B, 0x01, 0x00, 0x05, 0x3B};
const Bytes kVelM100 = {0xFA, 0xFB, 0x06, 0x0B, 0x1B, 0x64, 0x00, 0x6F, 0x1B};
const Bytes kOpen1 = {0xFA, 0xFB, 0x06, 0x01, 0x3B, 0x01, 0x00, 0x02, 0x3B};
const Bytes kVel300 = {0xFA, 0xFB, 0x06, 0x0B, 0x3B, 0x2C, 0x01, 0x37, 0x3C};
const Bytes kSync2Reply = {0xFA, 0xFB, 0x18, 0x02, 0x41, 0x4D, 0x52, 0x49, 0x53, 0x69, 0x6D, 0x00,
                           0x50, 0x69, 0x6F, 0x6E, 0x65, 0x65, 0x72, 0x00, 0x70, 0x33, 0x64, 0x78,
                           0x00, 0xEB, 0xBD};

Bytes sip_golden(bool accelerating) {
  Bytes b = {0xFA, 0xFB, 0x56, 0x32};
  const Bytes head_rest = {0x00, 0x00, 0x00, 0x00, 0x00, 0x00, 0x00, 0x00, 0x00, 0x00,
                           0x82, 0x00, 0x00, 0x00, 0x00, 0x1F, 0x00, 0x00, 0x10};
  const Bytes head_acc = {0x3D, 0x00, 0x00, 0x00, 0x00, 0x00, 0x78, 0x00, 0x78, 0x00,
                          0x82, 0x00, 0x00, 0x00, 0x00, 0x1F, 0x00, 0x00, 0x10};
  const Bytes& h = accelerating ? head_acc : head_rest;
  b.insert(b.end(), h.begin(), h.end());
  for (std::uint8_t i = 0; i < 16; ++i) {
    b.push_back(i);
    b.push_back(0x88);
    b.push_back(0x13);
  }
  const Bytes tail = {0x00, 0x00, 0x00, 0xFF, 0xFF, 0x82, 0x00, 0x00,
                      0x00, 0x00, 0x00, 0x00, 0x00, 0x00, 0x81, 0x00};
  b.insert(b.end(), tail.begin(), tail.end());
  if (accelerating) {
    b.push_back(0xE9);
    b.push_back(0x58);
  } else {
    b.push_back(0xE8);
    b.push_back(0x2B);
  }
  return b;
}

// Feeds bytes in the given chunking and collects every packet (type + data).
struct Collected {
  std::vector<Bytes> packets;  // type byte followed by data
};
void feed_all(PacketParser& parser, const Bytes& in, std::size_t chunk, Collected& c) {
  Packet p;
  std::size_t pos = 0;
  while (pos < in.size()) {
    const std::size_t end = std::min(in.size(), pos + chunk);
    std::span<const std::uint8_t> piece(in.data() + pos, end - pos);
    for (;;) {
      bool got = false;
      const std::size_t used = parser.feed(piece, p, got);
      if (got) {
        Bytes pk{p.type};
        pk.insert(pk.end(), p.view().begin(), p.view().end());
        c.packets.push_back(pk);
      }
      piece = piece.subspan(used);
      if (!got && piece.empty()) break;
    }
    pos = end;
  }
}

Bytes body_of(const Bytes& frame) { return Bytes(frame.begin() + 3, frame.end() - 2); }

Bytes concat(std::initializer_list<Bytes> parts) {
  Bytes out;
  for (const auto& p : parts) out.insert(out.end(), p.begin(), p.end());
  return out;
}

}  // namespace

TEST_CASE("arcos codec: golden client frames encode byte for byte", "[drivers][arcos]") {
  Frame f;
  REQUIRE(encode(Cmd::kSync0, f) == EncodeStatus::kOk);
  CHECK(frame_bytes(f) == kSync0);
  encode(Cmd::kPulse, f);
  CHECK(frame_bytes(f) == kSync0);
  encode(Cmd::kSync1, f);
  CHECK(frame_bytes(f) == kSync1);
  encode(Cmd::kSync2, f);
  CHECK(frame_bytes(f) == kSync2);
  encode(Cmd::kClose, f);
  CHECK(frame_bytes(f) == kSync2);
  REQUIRE(encode_int(Cmd::kEnable, 1, f) == EncodeStatus::kOk);
  CHECK(frame_bytes(f) == kEnable1);
  encode_int(Cmd::kVel, -100, f);
  CHECK(frame_bytes(f) == kVelM100);
  encode_int(Cmd::kOpen, 1, f);
  CHECK(frame_bytes(f) == kOpen1);
  encode_int(Cmd::kVel, 300, f);
  CHECK(frame_bytes(f) == kVel300);
}

TEST_CASE("arcos codec: string argument and odd-length checksum", "[drivers][arcos]") {
  // Worked by hand from §1.2: 0x032B + 0x0261 = 0x058C, odd last byte 0x62 XORed: 0x05EE.
  Frame f;
  REQUIRE(encode_str(Cmd::kPolling, "ab", f) == EncodeStatus::kOk);
  const Bytes want = {0xFA, 0xFB, 0x07, 0x03, 0x2B, 0x02, 0x61, 0x62, 0x05, 0xEE};
  CHECK(frame_bytes(f) == want);
  CHECK(encode_str(Cmd::kPolling, std::string(200, 'x'), f) == EncodeStatus::kTooLong);
  CHECK(encode_int(Cmd::kVel, 40000, f) == EncodeStatus::kValueOutOfRange);
  CHECK(encode_int(Cmd::kVel, -40000, f) == EncodeStatus::kValueOutOfRange);
}

TEST_CASE("arcos codec: every command the daemon needs encodes with a valid checksum", "[drivers][arcos]") {
  const Cmd int_cmds[] = {Cmd::kEnable, Cmd::kSetA, Cmd::kSetV, Cmd::kSetRv, Cmd::kVel,
                          Cmd::kRVel, Cmd::kSetRa, Cmd::kSonar, Cmd::kConfig, Cmd::kEncoder,
                          Cmd::kBumpStall, Cmd::kHostBaud, Cmd::kVel2, Cmd::kOpen, Cmd::kClose};
  for (Cmd c : int_cmds) {
    for (int v : {0, 1, -1, 255, 256, -300, 32767, -32767}) {
      Frame f;
      REQUIRE(encode_int(c, v, f) == EncodeStatus::kOk);
      PacketParser parser;
      Packet p;
      bool got = false;
      parser.feed(f.view(), p, got);
      REQUIRE(got);
      CHECK(p.type == static_cast<std::uint8_t>(c));
      REQUIRE(p.size == 3);
      const int mag = p.data[1] | (p.data[2] << 8);
      CHECK((p.data[0] == 0x1B ? -mag : mag) == v);
      CHECK(p.data[0] == (v < 0 ? 0x1B : 0x3B));
    }
  }
  for (Cmd c : {Cmd::kSetO, Cmd::kEStop, Cmd::kStop, Cmd::kPulse}) {
    Frame f;
    encode(c, f);
    CHECK(f.size == 6);
    CHECK(f.bytes[3] == static_cast<std::uint8_t>(c));
  }
  CHECK(static_cast<int>(Cmd::kEStop) == 55);
  CHECK(static_cast<int>(Cmd::kVel2) == 32);
  CHECK(static_cast<int>(Cmd::kHostBaud) == 50);
}

TEST_CASE("arcos codec: VEL2 packs left high, right low, signed, 20 mm/s units", "[drivers][arcos]") {
  // left -100 mm/s = -5 = 0xFB, right 200 mm/s = 10 = 0x0A -> 0xFB0A = -1270 as int16.
  const int v = vel2_value(-100.0, 200.0);
  CHECK(v == static_cast<std::int16_t>(0xFB0A));
  Frame f;
  REQUIRE(encode_int(Cmd::kVel2, v, f) == EncodeStatus::kOk);
  CHECK(f.bytes[4] == 0x1B);  // negative as a whole: sign in the arg type
  CHECK(vel2_value(300.0, 300.0) == ((15 << 8) | 15));
  CHECK(vel2_value(10000.0, -10000.0) == static_cast<std::int16_t>(0x7F81));  // clamped to +-127
}

TEST_CASE("arcos codec: golden SYNC2 reply decodes to name, class, subclass", "[drivers][arcos]") {
  PacketParser parser;
  Packet p;
  bool got = false;
  parser.feed(kSync2Reply, p, got);
  REQUIRE(got);
  CHECK(p.n == 0x18);
  SyncReply r;
  REQUIRE(decode_sync_reply(p, r) == DecodeStatus::kOk);
  CHECK(r.seq == 2);
  CHECK(r.name == "AMRISim");
  CHECK(r.robot_class == "Pioneer");
  CHECK(r.subclass == "p3dx");
  // Encoding it back gives the same bytes.
  Frame f;
  encode_raw(p.type, p.view(), f);
  CHECK(frame_bytes(f) == kSync2Reply);
}

TEST_CASE("arcos codec: golden SIPs decode every field incl. the optional tail", "[drivers][arcos]") {
  for (bool acc : {false, true}) {
    const Bytes b = sip_golden(acc);
    REQUIRE(b.size() == 3 + 0x56);
    PacketParser parser;
    Packet p;
    bool got = false;
    CHECK(parser.feed(b, p, got) == b.size());
    REQUIRE(got);
    Sip s;
    REQUIRE(decode_sip(p, s) == DecodeStatus::kOk);
    CHECK_FALSE(s.moving);
    CHECK(s.xpos_raw == (acc ? 0x3D : 0));
    CHECK(s.ypos_raw == 0);
    CHECK(s.thpos_raw == 0);
    CHECK(s.lvel_raw == (acc ? 120 : 0));
    CHECK(s.rvel_raw == (acc ? 120 : 0));
    CHECK(s.battery_dv == 130);
    CHECK(s.stall_bumpers == 0);
    CHECK(s.flags == 0x001F);
    CHECK(s.motors_enabled());
    CHECK_FALSE(s.estop_pressed());
    CHECK(s.compass == 0);
    REQUIRE(s.sonar_count == 16);
    for (std::uint8_t i = 0; i < 16; ++i) {
      CHECK(s.sonars[i].number == i);
      CHECK(s.sonars[i].range_raw == 5000);
    }
    CHECK(s.tail_count == static_cast<std::uint8_t>(SipTail::kStateOfCharge) + 1);
    CHECK(s.has(SipTail::kStateOfCharge));
    CHECK_FALSE(s.has(SipTail::kMicroTime));
    CHECK(s.grip_state == 0);
    CHECK(s.digin == 0xFF);
    CHECK(s.digout == 0xFF);
    CHECK(s.battery_x10 == 130);
    CHECK(s.rotvel_raw == 0);
    CHECK(s.fault_flags == 0);
    CHECK(s.latvel_raw == 0);
    CHECK(s.temperature_c == -127);
    CHECK(s.state_of_charge == 0);
    CHECK(s.ignored_bytes == 0);
  }
}

TEST_CASE("arcos codec: SIP tails of every length, stall and bumper bits", "[drivers][arcos]") {
  // Build a SIP with 2 sonars and all 14 tail fields, then cut the tail field by field.
  Bytes d = {0xFF, 0xFF, 0x10, 0x00, 0xFE, 0xFF, 0x9C, 0xFF, 0x64, 0x00, 0x7B,
             0x03, 0x02, 0x00, 0x00, 0x21, 0x00, 0x2D, 0x02, 0x00, 0xE8, 0x03, 0x07, 0x10, 0x27};
  const Bytes tail = {1, 2, 3, 4, 5, 0x2C, 0x01, 6, 0x9C, 0xFF, 0x34, 0x12, 0x0A, 0x00,
                      0xEC, 55, 0x78, 0x56, 0x34, 0x12, 0xEF, 0xBE, 0xAD, 0xDE};
  const Bytes full = concat({d, tail});
  const std::size_t cuts[] = {0, 1, 2, 3, 4, 5, 7, 8, 10, 12, 14, 15, 16, 20, 24};
  for (std::size_t k = 0; k < std::size(cuts); ++k) {
    Bytes data(full.begin(), full.begin() + static_cast<long>(d.size() + cuts[k]));
    Frame f;
    encode_raw(kTypeSipMoving, data, f);
    PacketParser parser;
    Packet p;
    bool got = false;
    parser.feed(f.view(), p, got);
    REQUIRE(got);
    Sip s;
    REQUIRE(decode_sip(p, s) == DecodeStatus::kOk);
    CHECK(s.moving);
    CHECK(s.xpos_raw == 0x7FFF);  // 15 valid bits
    CHECK(s.ypos_raw == 0x10);
    CHECK(s.thpos_raw == -2);
    CHECK(s.lvel_raw == -100);
    CHECK(s.rvel_raw == 100);
    CHECK(s.stall_bumpers == 0x0203);
    CHECK(s.left_stalled());
    CHECK_FALSE(s.right_stalled());
    CHECK(s.rear_bumpers() == 0x01);
    CHECK(s.front_bumpers() == 0x01);
    CHECK(s.flags == 0x21);
    CHECK(s.estop_pressed());
    CHECK(s.compass == 45);
    REQUIRE(s.sonar_count == 2);
    CHECK(s.sonars[1].number == 7);
    CHECK(s.sonars[1].range_raw == 10000);
    CHECK(s.tail_count == k);
    if (s.has(SipTail::kBatteryX10)) CHECK(s.battery_x10 == 300);
    if (s.has(SipTail::kRotVel)) CHECK(s.rotvel_raw == -100);
    if (s.has(SipTail::kTemperature)) CHECK(s.temperature_c == -20);
    if (s.has(SipTail::kMicroTime)) CHECK(s.micro_time == 0x12345678u);
    if (s.has(SipTail::kFlags3)) CHECK(s.flags3 == 0xDEADBEEFu);
  }
  // A partial field at the end is ignored, not misread.
  Bytes data = concat({d, Bytes(tail.begin(), tail.begin() + 6)});
  Frame f;
  encode_raw(kTypeSipStopped, data, f);
  PacketParser parser;
  Packet p;
  bool got = false;
  parser.feed(f.view(), p, got);
  Sip s;
  REQUIRE(decode_sip(p, s) == DecodeStatus::kOk);
  CHECK(s.tail_count == 5);
  CHECK(s.ignored_bytes == 1);
  // Sonar list cut short: truncated.
  Bytes cut(d.begin(), d.begin() + 22);
  encode_raw(kTypeSipStopped, cut, f);
  parser.feed(f.view(), p, got);
  REQUIRE(got);
  CHECK(decode_sip(p, s) == DecodeStatus::kTruncated);
  // Not a SIP.
  encode(Cmd::kSync0, f);
  parser.feed(f.view(), p, got);
  CHECK(decode_sip(p, s) == DecodeStatus::kWrongType);
}

TEST_CASE("arcos codec: ENCODERpac with 4-byte signed counts", "[drivers][arcos]") {
  const Bytes data = {0x10, 0x27, 0x00, 0x00, 0xF0, 0xD8, 0xFF, 0xFF};  // 10000, -10000
  Frame f;
  encode_raw(kTypeEncoder, data, f);
  PacketParser parser;
  Packet p;
  bool got = false;
  parser.feed(f.view(), p, got);
  REQUIRE(got);
  EncoderPacket e;
  REQUIRE(decode_encoder(p, e) == DecodeStatus::kOk);
  CHECK(e.left == 10000);
  CHECK(e.right == -10000);
  encode_raw(kTypeEncoder, Bytes{1, 2, 3}, f);
  parser.feed(f.view(), p, got);
  CHECK(decode_encoder(p, e) == DecodeStatus::kTruncated);
}

TEST_CASE("arcos codec: a CONFIGpac with N = 137 parses and decodes", "[drivers][arcos]") {
  // The real P3DX-SH dump had N = 0x89: signed length handling broke ARIA on it.
  Bytes data;
  for (const char* s : {"Pioneer", "p3dx-sh", "GJC_3156"}) {
    data.insert(data.end(), s, s + std::strlen(s) + 1);
  }
  data.push_back(1);                                   // 4mots
  for (int v : {360, 2200, 300, 1000, 1023}) {        // tops
    data.push_back(static_cast<std::uint8_t>(v & 0xFF));
    data.push_back(static_cast<std::uint8_t>(v >> 8));
  }
  data.insert(data.end(), {'R', 'o', 'b', 0});
  data.push_back(100);  // SIP cycle
  data.push_back(0);    // host baud
  data.push_back(0);    // aux baud
  while (data.size() < 137 - 3) data.push_back(static_cast<std::uint8_t>(0xA0 + data.size() % 7));
  Frame f;
  REQUIRE(encode_raw(kTypeConfig, data, f) == EncodeStatus::kOk);
  REQUIRE(f.bytes[2] == 137);
  PacketParser parser;
  Collected c;
  feed_all(parser, concat({frame_bytes(f), kSync0}), 5, c);
  REQUIRE(c.packets.size() == 2);
  Packet p;
  bool got = false;
  parser.feed(f.view(), p, got);
  REQUIRE(got);
  CHECK(p.n == 137);
  ConfigPacket cfg;
  REQUIRE(decode_config(p, cfg) == DecodeStatus::kOk);
  CHECK(cfg.robot_type == "Pioneer");
  CHECK(cfg.subtype == "p3dx-sh");
  CHECK(cfg.serial == "GJC_3156");
  CHECK(cfg.transvel_top_mmps == 2200);
  CHECK(cfg.name == "Rob");
  CHECK(cfg.sip_cycle_ms == 100);
  CHECK(cfg.fields_present > 10);
}

TEST_CASE("arcos codec: every split at every byte boundary yields the same packets", "[drivers][arcos]") {
  const Bytes stream = concat({kSync0, kSync1, kSync2Reply, sip_golden(false), kEnable1, kVelM100,
                               sip_golden(true), kOpen1, kVel300, kSync2});
  const std::vector<Bytes> want = {body_of(kSync0),   body_of(kSync1),         body_of(kSync2Reply),
                                   body_of(sip_golden(false)), body_of(kEnable1), body_of(kVelM100),
                                   body_of(sip_golden(true)),  body_of(kOpen1),   body_of(kVel300),
                                   body_of(kSync2)};
  // One cut at every position, and a second cut at every later position of a shorter stream.
  for (std::size_t cut = 0; cut <= stream.size(); ++cut) {
    PacketParser parser;
    Collected c;
    feed_all(parser, Bytes(stream.begin(), stream.begin() + static_cast<long>(cut)), stream.size(), c);
    feed_all(parser, Bytes(stream.begin() + static_cast<long>(cut), stream.end()), stream.size(), c);
    REQUIRE(c.packets == want);
    CHECK(parser.stats().bad_checksums == 0);
    CHECK(parser.stats().junk_bytes == 0);
  }
  const Bytes small = concat({kSync2Reply, kEnable1});
  for (std::size_t a = 0; a <= small.size(); ++a) {
    for (std::size_t b = a; b <= small.size(); ++b) {
      PacketParser parser;
      Collected c;
      feed_all(parser, Bytes(small.begin(), small.begin() + static_cast<long>(a)), 999, c);
      feed_all(parser, Bytes(small.begin() + static_cast<long>(a), small.begin() + static_cast<long>(b)), 999, c);
      feed_all(parser, Bytes(small.begin() + static_cast<long>(b), small.end()), 999, c);
      REQUIRE(c.packets.size() == 2);
    }
  }
  for (std::size_t chunk : {1, 2, 3, 7, 64}) {
    PacketParser parser;
    Collected c;
    feed_all(parser, stream, chunk, c);
    CHECK(c.packets == want);
  }
}

TEST_CASE("arcos codec: junk, truncated packets and bad checksums between good ones", "[drivers][arcos]") {
  Bytes bad_ck = kVel300;
  bad_ck[5] ^= 0x01;
  const Bytes trunc = {0xFA, 0xFB, 0x56, 0x32, 0x00, 0x01};  // a SIP cut after 2 data bytes
  const Bytes junk = {0x57, 0x4D, 0x53, 0x32, 0x0D, 0xFA, 0x00, 0xFB, 0xFA, 0xFA};
  const Bytes bad_n = {0xFA, 0xFB, 0x02, 0xFA, 0xFB, 0xFE};  // N = 2 and N = 254: impossible
  const Bytes stream = concat({junk, kSync0, trunc, kEnable1, bad_ck, kVelM100, bad_n,
                               sip_golden(true), junk, trunc});
  for (std::size_t chunk : {1, 3, 1000}) {
    PacketParser parser;
    Collected c;
    feed_all(parser, stream, chunk, c);
    REQUIRE(c.packets.size() == 4);
    CHECK(c.packets[0] == body_of(kSync0));
    CHECK(c.packets[1] == body_of(kEnable1));  // found inside the truncated SIP's claimed span
    CHECK(c.packets[2] == body_of(kVelM100));
    CHECK(c.packets[3] == body_of(sip_golden(true)));
    CHECK(parser.stats().bad_checksums >= 2);  // the bad VEL and the truncated SIP
    CHECK(parser.stats().bad_lengths >= 2);
    CHECK(parser.stats().junk_bytes >= junk.size());
    CHECK(parser.pending() > 0);  // the trailing truncated packet waits for more
    parser.reset();
    CHECK(parser.pending() == 0);
  }
}

TEST_CASE("arcos codec: 10^6 random bytes: no crash, no false packet", "[drivers][arcos]") {
  std::mt19937 rng(20261212);
  Bytes noise(1'000'000);
  for (auto& b : noise) b = static_cast<std::uint8_t>(rng());
  // Make headers frequent so that the length and checksum paths are exercised, not just skipping.
  for (std::size_t i = 0; i + 3 < noise.size(); i += 997) {
    noise[i] = 0xFA;
    noise[i + 1] = 0xFB;
  }
  PacketParser parser;
  Collected c;
  feed_all(parser, noise, 4096, c);
  CHECK(c.packets.empty());
  CHECK(parser.stats().bad_checksums + parser.stats().bad_lengths >= 900);
  // Good packets embedded in the noise are all still found afterwards.
  Bytes mixed;
  std::size_t good = 0;
  for (std::size_t i = 0; i < 200; ++i) {
    mixed.insert(mixed.end(), noise.begin() + static_cast<long>(i * 1000),
                 noise.begin() + static_cast<long>(i * 1000 + 300));
    const Bytes s = sip_golden(i % 2 == 0);
    mixed.insert(mixed.end(), s.begin(), s.end());
    ++good;
  }
  PacketParser p2;
  Collected c2;
  feed_all(p2, mixed, 1500, c2);
  CHECK(c2.packets.size() == good);
}

TEST_CASE("arcos codec: the parse and SIP decode path does not allocate", "[drivers][arcos]") {
  const Bytes stream = concat({kSync0, sip_golden(true), kVelM100, sip_golden(false)});
  PacketParser parser;
  Packet p;
  Sip s;
  int sips = 0;
  splam::rt::AllocationScope scope;
  std::span<const std::uint8_t> in(stream);
  for (;;) {
    bool got = false;
    const std::size_t used = parser.feed(in, p, got);
    in = in.subspan(used);
    if (got && decode_sip(p, s) == DecodeStatus::kOk) ++sips;
    if (!got && in.empty()) break;
  }
  CHECK(scope.count() == 0);
  CHECK(sips == 2);
}

TEST_CASE("arcos codec: 15-bit position deltas unwrap and keep large legal steps", "[drivers][arcos]") {
  CHECK(delta15(32760, 5) == 13);
  CHECK(delta15(5, 32760) == -13);
  CHECK(delta15(100, 3100) == 3000);       // 1.5 m in one SIP at 0.485: kept
  CHECK(delta15(31000, 1232) == 3000);     // the same across the wrap
  CHECK(delta15(0x7FFF, 0x8000 | 0x0001) == 2);  // the 16th bit is ignored
  CHECK(delta_th(4090, 5) == 11);
  CHECK(delta_th(-2040, 2040) == -16);
  CHECK(delta_th(100, -100) == -200);
}
