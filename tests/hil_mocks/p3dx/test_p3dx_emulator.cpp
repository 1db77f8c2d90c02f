// The emulated P3DX: its own framing against the golden frames (ARCOS.md §1.2, §1.10), then its
// protocol behaviour and physics driven byte by byte on simulated time (no pty, deterministic).
#include <catch2/catch.hpp>

#include <cmath>
#include <cstdint>
#include <vector>

#include "arcos_bytes.hpp"
#include "drivers/arcos/arcos_codec.hpp"
#include "hil_mocks/p3dx/p3dx_emulator.hpp"
#include "hil_mocks/p3dx/p3dx_wire.hpp"
#include "hil_world_fixtures.hpp"

using namespace splam::hil;
using namespace splam::hil::p3dx;
namespace arcos = splam::drivers::arcos;
using Bytes = std::vector<std::uint8_t>;

namespace {

constexpr TimeNs kMs = 1'000'000;

using splam::hil::test::arcos_bytes;

// Drives an emulator on simulated time and decodes its output with the driver's codec.
struct Harness {
  World world;
  P3dxEmulator emu;
  TimeNs now = 0;
  arcos::PacketParser parser;
  std::vector<arcos::Packet> packets;

  explicit Harness(P3dxParams p = {}, std::string_view world_json = test::kHall30m)
      : world(World::load_string(world_json, "hall")), emu(world, p) {
    emu.step(now);
  }
  void send(const Bytes& b) { emu.receive(b, now); }
  void run_ms(TimeNs ms, TimeNs tick_ms = 10) {
    for (TimeNs t = 0; t < ms; t += tick_ms) {
      now += tick_ms * kMs;
      emu.step(now);
      collect();
    }
  }
  void collect() {
    Bytes out;
    emu.take_output(out);
    std::span<const std::uint8_t> in(out);
    arcos::Packet p;
    for (;;) {
      bool got = false;
      in = in.subspan(parser.feed(in, p, got));
      if (got) packets.push_back(p);
      if (!got && in.empty()) break;
    }
  }
  int count(std::uint8_t type) const {
    int n = 0;
    for (const auto& p : packets) n += (p.type == type) ? 1 : 0;
    return n;
  }
  int sips() const { return count(0x32) + count(0x33); }
  arcos::Sip last_sip() const {
    for (auto it = packets.rbegin(); it != packets.rend(); ++it) {
      arcos::Sip s;
      if (arcos::decode_sip(*it, s) == arcos::DecodeStatus::kOk) return s;
    }
    FAIL("no SIP received");
    return {};
  }
  void open_session(bool with_arg = true) {
    send({0x57, 0x4D, 0x53, 0x32, 0x0D});  // ARIA's radio-modem junk
    send(arcos_bytes(arcos::Cmd::kSync0));
    send(arcos_bytes(arcos::Cmd::kSync1));
    send(arcos_bytes(arcos::Cmd::kSync2));
    send(with_arg ? arcos_bytes(arcos::Cmd::kOpen, 1) : arcos_bytes(arcos::Cmd::kOpen));
    collect();
  }
};

}  // namespace

TEST_CASE("p3dx wire: the emulator's own framing reproduces the golden server frames", "[hil][p3dx]") {
  const Bytes sync2 = {0xFA, 0xFB, 0x18, 0x02, 0x41, 0x4D, 0x52, 0x49, 0x53, 0x69, 0x6D, 0x00, 0x50, 0x69,
                       0x6F, 0x6E, 0x65, 0x65, 0x72, 0x00, 0x70, 0x33, 0x64, 0x78, 0x00, 0xEB, 0xBD};
  CHECK(PacketWriter(2).cstr("AMRISim").cstr("Pioneer").cstr("p3dx").finish() == sync2);
  CHECK(PacketWriter(0).finish() == Bytes{0xFA, 0xFB, 0x03, 0x00, 0x00, 0x00});
  CHECK(PacketWriter(1).finish() == Bytes{0xFA, 0xFB, 0x03, 0x01, 0x00, 0x01});
  // The accelerating SIP of §1.10, field by field.
  PacketWriter w(0x32);
  w.u16(0x3D).u16(0).s16(0).s16(120).s16(120).u8(130).u16(0).s16(0).u16(0x1F).u8(0).u8(16);
  for (int i = 0; i < 16; ++i) w.u8(static_cast<std::uint8_t>(i)).u16(5000);
  w.u8(0).u8(0).u8(0).u8(0xFF).u8(0xFF).u16(130).u8(0).s16(0).u16(0).s16(0).u8(0x81).u8(0);
  const Bytes sip = w.finish();
  REQUIRE(sip.size() == 3 + 0x56);
  CHECK(sip[2] == 0x56);
  CHECK(sip[sip.size() - 2] == 0xE9);
  CHECK(sip[sip.size() - 1] == 0x58);
}

TEST_CASE("p3dx wire: the emulator's receiver reads the golden client frames after junk", "[hil][p3dx]") {
  const Bytes stream = {0x57, 0x4D, 0x53, 0x32, 0x0D,                         // "WMS2\r"
                        0xFA, 0xFB, 0x06, 0x01, 0x3B, 0x01, 0x00, 0x02, 0x3B,  // OPEN 1
                        0xFA, 0xFB, 0x06, 0x0B, 0x3B, 0x2C, 0x01, 0x37, 0x3C,  // VEL 300
                        0xFA, 0xFB, 0x06, 0x04, 0x3B, 0x01, 0x00, 0x05, 0x3B,  // ENABLE 1
                        0xFA, 0xFB, 0x06, 0x0B, 0x1B, 0x64, 0x00, 0x6F, 0x1C,  // VEL -100, bad sum
                        0xFA, 0xFB, 0x06, 0x0B, 0x1B, 0x64, 0x00, 0x6F, 0x1B,  // VEL -100
                        0xFA, 0xFB, 0x03, 0x02, 0x00, 0x02};                   // CLOSE
  CommandReceiver rx;
  std::vector<Command> got;
  Command c;
  for (std::uint8_t b : stream) {
    if (rx.push(b, c)) got.push_back(c);
  }
  REQUIRE(got.size() == 5);
  CHECK(got[0].number == 1);
  CHECK(got[0].arg == Command::Arg::kInt);
  CHECK(got[0].value == 1);
  CHECK(got[1].number == 11);
  CHECK(got[1].value == 300);
  CHECK(got[2].number == 4);
  CHECK(got[2].value == 1);
  CHECK(got[3].number == 11);
  CHECK(got[3].value == -100);
  CHECK(got[4].number == 2);
  CHECK(got[4].arg == Command::Arg::kNone);
  CHECK(rx.bad_checksums() == 1);
  CHECK(rx.junk_bytes() >= 5);
}

TEST_CASE("p3dx emulator: handshake, identity, SIPs only between OPEN and CLOSE", "[hil][p3dx]") {
  for (bool with_arg : {false, true}) {
    Harness h;
    h.send(arcos_bytes(arcos::Cmd::kSync0));
    h.collect();
    REQUIRE(h.packets.size() == 1);
    CHECK(h.packets[0].type == 0);
    h.send(arcos_bytes(arcos::Cmd::kSync1));
    h.send(arcos_bytes(arcos::Cmd::kSync2));
    h.collect();
    REQUIRE(h.packets.size() == 3);
    CHECK(h.packets[1].type == 1);
    arcos::SyncReply id;
    REQUIRE(arcos::decode_sync_reply(h.packets[2], id) == arcos::DecodeStatus::kOk);
    CHECK(id.robot_class == "Pioneer");
    CHECK(id.subclass == "p3dx-sh");
    h.run_ms(500);
    CHECK(h.sips() == 0);  // nothing before OPEN
    h.send(with_arg ? arcos_bytes(arcos::Cmd::kOpen, 1) : arcos_bytes(arcos::Cmd::kOpen));
    h.run_ms(1000);
    CHECK(h.sips() >= 10);
    CHECK(h.sips() <= 11);
    const arcos::Sip s = h.last_sip();
    CHECK_FALSE(s.motors_enabled());  // disabled at connect, like the robot
    CHECK(s.battery_dv == 130);
    CHECK(s.sonar_count == 16);
    CHECK(s.has(arcos::SipTail::kStateOfCharge));
    h.send(with_arg ? arcos_bytes(arcos::Cmd::kClose, 1) : arcos_bytes(arcos::Cmd::kClose));
    const int before = h.sips();
    h.run_ms(500);
    CHECK(h.sips() == before);
  }
}

TEST_CASE("p3dx emulator: out-of-sequence SYNC restarts, SYNC0 while open is a PULSE", "[hil][p3dx]") {
  Harness h;
  h.send(arcos_bytes(arcos::Cmd::kSync1));  // no SYNC0 first
  h.collect();
  CHECK(h.packets.empty());
  h.open_session();
  h.run_ms(200);
  const int sips = h.sips();
  CHECK(sips >= 2);
  h.send(arcos_bytes(arcos::Cmd::kSync0));  // a new client that does not know the robot is open
  h.run_ms(200);
  CHECK(h.sips() > sips);           // still streaming: the client sees SIPs and must CLOSE
  CHECK(h.emu.telemetry().open);
}

TEST_CASE("p3dx emulator: subclass p3dx answers with its name and CONFIGpac", "[hil][p3dx]") {
  P3dxParams p;
  REQUIRE(P3dxParams::for_subclass("p3dx", p));
  CHECK(p.dist_conv == Approx(0.485));
  CHECK_FALSE(P3dxParams::for_subclass("box", p));
  Harness h(p);
  h.open_session();
  h.send(arcos_bytes(arcos::Cmd::kConfig, 1));
  h.run_ms(150);
  arcos::SyncReply id;
  REQUIRE(arcos::decode_sync_reply(h.packets[2], id) == arcos::DecodeStatus::kOk);
  CHECK(id.subclass == "p3dx");
  REQUIRE(h.count(0x20) == 1);
  arcos::ConfigPacket cfg;
  for (const auto& pk : h.packets) {
    if (pk.type == 0x20) REQUIRE(arcos::decode_config(pk, cfg) == arcos::DecodeStatus::kOk);
  }
  CHECK(cfg.robot_type == "Pioneer");
  CHECK(cfg.subtype == "p3dx");
  CHECK(cfg.sip_cycle_ms == 100);
  CHECK(cfg.watchdog_ms == 2000);
}

TEST_CASE("p3dx emulator: no motion before ENABLE 1, then acceleration within the limit", "[hil][p3dx]") {
  Harness h;
  h.open_session();
  h.send(arcos_bytes(arcos::Cmd::kVel, 300));
  for (int i = 0; i < 10; ++i) {  // keep the watchdog fed
    h.run_ms(100);
    h.send(arcos_bytes(arcos::Cmd::kPulse));
  }
  CHECK(h.emu.true_pose().x_m == Approx(test::kHallStart.x_m));
  h.send(arcos_bytes(arcos::Cmd::kEnable, 1));
  h.send(arcos_bytes(arcos::Cmd::kVel, 300));
  h.run_ms(500);
  // Default 300 mm/s^2: 150 mm/s after 0.5 s.
  CHECK(h.emu.telemetry().v_mmps == Approx(150.0).margin(5.0));
  h.run_ms(1000);
  CHECK(h.emu.telemetry().v_mmps == Approx(300.0));
  const arcos::Sip s = h.last_sip();
  CHECK(s.motors_enabled());
  CHECK(s.lvel_raw == 300);
  CHECK(s.rvel_raw == 300);
  const double x_after = h.emu.true_pose().x_m;
  CHECK(x_after > test::kHallStart.x_m + 0.25);
  // SETA changes the limit: a new target ramps at the new rate.
  h.send(arcos_bytes(arcos::Cmd::kSetA, -1000));
  h.send(arcos_bytes(arcos::Cmd::kVel, 0));
  h.run_ms(100);
  CHECK(h.emu.telemetry().v_mmps == Approx(200.0).margin(5.0));
}

TEST_CASE("p3dx emulator: the 2 s watchdog stops the robot and the next packet revives it", "[hil][p3dx]") {
  P3dxParams p;
  p.watchdog_revives_last_speed = true;  // the manual's rule; the default is in test_p3dx_interop.cpp
  Harness h(p);
  h.open_session();
  h.send(arcos_bytes(arcos::Cmd::kEnable, 1));
  h.send(arcos_bytes(arcos::Cmd::kVel, 200));
  const TimeNs last_packet = h.now;
  h.run_ms(1900);
  CHECK(h.emu.telemetry().v_mmps == Approx(200.0));
  TimeNs stopped_at = -1;
  for (int i = 0; i < 100 && stopped_at < 0; ++i) {
    h.run_ms(10);
    if (h.emu.telemetry().v_mmps == 0.0) stopped_at = h.now;
  }
  REQUIRE(stopped_at > 0);
  CHECK(h.emu.telemetry().watchdog_tripped);
  CHECK(stopped_at - last_packet > 2000 * kMs);
  CHECK(stopped_at - last_packet <= 2500 * kMs);
  h.send(arcos_bytes(arcos::Cmd::kPulse));
  h.run_ms(1000);
  CHECK_FALSE(h.emu.telemetry().watchdog_tripped);
  CHECK(h.emu.telemetry().v_mmps == Approx(200.0));  // back to the last commanded speed
}

TEST_CASE("p3dx emulator: driving into a wall bumps, stalls and stops odometry", "[hil][p3dx]") {
  Harness h({}, test::kSmallRoom);  // a 4 m room, start at 1 m from the left wall facing +x
  h.open_session();
  h.send(arcos_bytes(arcos::Cmd::kEnable, 1));
  h.send(arcos_bytes(arcos::Cmd::kVel, 400));
  for (int i = 0; i < 150; ++i) {
    h.run_ms(100);
    h.send(arcos_bytes(arcos::Cmd::kPulse));
  }
  const auto t = h.emu.telemetry();
  CHECK(t.bumped);
  CHECK(t.stalled);
  CHECK(t.true_pose.x_m < 4.0 - kRobotRadius_m);
  CHECK(t.true_pose.x_m > 4.0 - kRobotRadius_m - 0.02);
  const arcos::Sip s = h.last_sip();
  CHECK(s.front_bumpers() != 0);
  CHECK(s.rear_bumpers() == 0);
  CHECK(s.left_stalled());
  CHECK(s.right_stalled());
  CHECK(s.lvel_raw == 0);
  // Backing away clears it.
  h.send(arcos_bytes(arcos::Cmd::kVel, -200));
  for (int i = 0; i < 10; ++i) {
    h.run_ms(100);
    h.send(arcos_bytes(arcos::Cmd::kPulse));
  }
  CHECK_FALSE(h.emu.telemetry().bumped);
  CHECK_FALSE(h.emu.telemetry().stalled);
}

TEST_CASE("p3dx emulator: odometry error is systematic and random as configured", "[hil][p3dx]") {
  P3dxParams p;
  p.left_wheel_error = 0.01;   // left wheel 1 % larger: veers right
  p.right_wheel_error = 0.0;
  Harness h(p);
  h.open_session();
  h.send(arcos_bytes(arcos::Cmd::kEnable, 1));
  h.send(arcos_bytes(arcos::Cmd::kVel, 500));
  for (int i = 0; i < 100; ++i) {
    h.run_ms(100);
    h.send(arcos_bytes(arcos::Cmd::kPulse));
  }
  const auto t = h.emu.telemetry();
  // Odometry: straight along x. Truth: turned clockwise by (d_r - d_l) / B = -0.01 d / B.
  CHECK(t.odom_pose_mm.y_m == Approx(0.0).margin(1e-6));
  const double d_m = t.odom_pose_mm.x_m * 1e-3;
  CHECK(d_m > 4.0);
  const double want_dth = -0.01 * d_m / p.wheelbase_m;
  CHECK(t.true_pose.th_rad == Approx(want_dth).epsilon(0.05));
  // Random error: two seeds give different truths, the same odometry.
  P3dxParams q;
  q.noise_m_per_sqrt_m = 0.01;
  q.noise_rad_per_sqrt_rad = 0.01;
  double y1 = 0, y2 = 0, odo1 = 0, odo2 = 0;
  for (std::uint32_t seed : {1u, 2u}) {
    q.seed = seed;
    Harness g(q);
    g.open_session();
    g.send(arcos_bytes(arcos::Cmd::kEnable, 1));
    g.send(arcos_bytes(arcos::Cmd::kVel, 500));
    for (int i = 0; i < 60; ++i) {
      g.run_ms(100);
      g.send(arcos_bytes(arcos::Cmd::kPulse));
    }
    const auto tg = g.emu.telemetry();
    (seed == 1 ? y1 : y2) = tg.true_pose.y_m - test::kHallStart.y_m;
    (seed == 1 ? odo1 : odo2) = tg.odom_pose_mm.x_m;
  }
  CHECK(odo1 == Approx(odo2));
  CHECK(y1 != y2);
  CHECK(std::abs(y1) < 0.2);
}

TEST_CASE("p3dx emulator: position counters wrap at 15 bits", "[hil][p3dx]") {
  P3dxParams p;
  REQUIRE(P3dxParams::for_subclass("p3dx", p));
  Harness h(p);
  h.open_session();
  h.send(arcos_bytes(arcos::Cmd::kSetV, 2000));
  h.send(arcos_bytes(arcos::Cmd::kSetA, 2000));
  h.send(arcos_bytes(arcos::Cmd::kEnable, 1));
  h.send(arcos_bytes(arcos::Cmd::kVel, 1500));
  bool wrapped = false;
  std::uint16_t prev = 0;
  for (int i = 0; i < 130 && !wrapped; ++i) {  // 16.5 m at 1.5 m/s needs ~11 s
    h.run_ms(100);
    h.send(arcos_bytes(arcos::Cmd::kPulse));
    const arcos::Sip s = h.last_sip();
    if (s.xpos_raw < prev) wrapped = true;
    prev = s.xpos_raw;
  }
  CHECK(wrapped);
  const auto t = h.emu.telemetry();
  CHECK(t.odom_pose_mm.x_m > 0.485 * 32768 - 1000.0);
}
