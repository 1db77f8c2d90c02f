// Interop with the clients people already use (issue 19): the position commands ARIA's move(),
// setHeading() and setDeltaHeading() send (MOVE 8, HEAD 12, DHEAD 13), and a watchdog-stopped
// robot that a reconnecting client's SYNC0 must not set driving again. Byte level, simulated time.
#include <catch2/catch.hpp>

#include <algorithm>
#include <cmath>
#include <cstdint>
#include <numbers>
#include <vector>

#include "arcos_bytes.hpp"
#include "drivers/arcos/arcos_codec.hpp"
#include "hil_mocks/p3dx/p3dx_emulator.hpp"
#include "hil_world_fixtures.hpp"

using namespace splam;
using namespace splam::hil;
using namespace splam::hil::p3dx;
namespace arcos = splam::drivers::arcos;
using Bytes = std::vector<std::uint8_t>;

namespace {

constexpr TimeNs kMs = 1'000'000;
constexpr double kDeg = std::numbers::pi / 180.0;

using splam::hil::test::arcos_bytes;

struct Bench {
  World world = World::load_string(test::kHall30m, "hall");
  P3dxEmulator emu;
  TimeNs now = 0;
  TimeNs last_pulse = 0;
  double max_v = 0.0, max_w = 0.0;  // |actual| seen while running

  explicit Bench(P3dxParams p = {}) : emu(world, p) { emu.step(now); }
  void send(const Bytes& b) {
    emu.receive(b, now);
    last_pulse = now;
  }
  // Runs with a PULSE every 500 ms (as ARIA does), the watchdog never trips.
  void run_ms(TimeNs ms, bool pulse = true) {
    for (TimeNs t = 0; t < ms; t += 10) {
      now += 10 * kMs;
      if (pulse && now - last_pulse >= 500 * kMs) send(arcos_bytes(arcos::Cmd::kPulse));
      emu.step(now);
      Bytes out;
      emu.take_output(out);
      const auto tm = emu.telemetry();
      max_v = std::max(max_v, std::abs(tm.v_mmps));
      max_w = std::max(max_w, std::abs(tm.w_dps));
    }
  }
  void open_and_enable() {
    send(arcos_bytes(arcos::Cmd::kSync0));
    send(arcos_bytes(arcos::Cmd::kSync1));
    send(arcos_bytes(arcos::Cmd::kSync2));
    send(arcos_bytes(arcos::Cmd::kOpen, 1));
    send(arcos_bytes(arcos::Cmd::kEnable, 1));
    run_ms(100);
  }
  double odo_th_deg() const { return emu.telemetry().odom_pose_mm.th_rad / kDeg; }
  double true_th_deg() const { return core::wrap_angle(emu.true_pose().th_rad) / kDeg; }
};

}  // namespace

TEST_CASE("p3dx interop: MOVE 500 in ARIA's bytes drives 0.5 m with the configured speed and ramps", "[hil][p3dx][interop]") {
  // ARIA's move(500): FA FB 06 08 3B F4 01 FC 3C (the capture); our codec agrees.
  const Bytes move500 = {0xFA, 0xFB, 0x06, 0x08, 0x3B, 0xF4, 0x01, 0xFC, 0x3C};
  REQUIRE(arcos_bytes(arcos::Cmd::kMove, 500) == move500);
  Bench b;
  b.open_and_enable();
  const core::Pose2 start = b.emu.true_pose();
  b.send(move500);
  b.run_ms(6000);
  const auto t = b.emu.telemetry();
  CHECK(t.odom_pose_mm.x_m == Approx(500.0).margin(1.0));
  CHECK(t.odom_pose_mm.y_m == Approx(0.0).margin(1.0));
  CHECK((b.emu.true_pose().translation() - start.translation()).norm() == Approx(0.5).margin(0.002));
  CHECK(t.v_mmps == 0.0);
  // Trapezoid with the default 300 mm/s^2 over 0.5 m: a peak of sqrt(300 * 500) = 387 mm/s.
  CHECK(b.max_v > 300.0);
  CHECK(b.max_v <= 400.0);
  // Backwards, at a speed limited by SETV.
  b.send(arcos_bytes(arcos::Cmd::kSetV, 150));
  b.max_v = 0.0;
  b.send(arcos_bytes(arcos::Cmd::kMove, -300));
  b.run_ms(5000);
  CHECK(b.emu.telemetry().odom_pose_mm.x_m == Approx(200.0).margin(1.0));
  CHECK(b.max_v <= 150.0 + 1e-9);
  CHECK(b.max_v > 140.0);
}

TEST_CASE("p3dx interop: HEAD turns to an absolute heading, DHEAD by a relative angle", "[hil][p3dx][interop]") {
  Bench b;
  b.open_and_enable();
  const double th0 = b.true_th_deg();
  b.send(arcos_bytes(arcos::Cmd::kSetRv, 60));
  b.send(arcos_bytes(arcos::Cmd::kHead, 90));
  b.run_ms(4000);
  CHECK(b.odo_th_deg() == Approx(90.0).margin(0.3));
  CHECK(b.true_th_deg() - th0 == Approx(90.0).margin(0.3));
  CHECK(b.emu.telemetry().w_dps == 0.0);
  CHECK(b.max_w <= 60.0 + 1e-9);
  CHECK(b.max_w > 50.0);
  b.send(arcos_bytes(arcos::Cmd::kDHead, -45));  // 1B 2D 00: a negative int
  b.run_ms(3000);
  CHECK(b.odo_th_deg() == Approx(45.0).margin(0.3));
  // HEAD takes the shorter way: from 45 to -170 is +145 (not -215).
  b.send(arcos_bytes(arcos::Cmd::kHead, -170));
  b.run_ms(5000);
  CHECK(b.odo_th_deg() == Approx(190.0).margin(0.3));  // counter frame, unwrapped: +145
  CHECK(b.true_th_deg() - th0 == Approx(-170.0).margin(0.3));
  // The robot turned on the spot.
  CHECK(std::abs(b.emu.telemetry().odom_pose_mm.x_m) < 1.0);
}

TEST_CASE("p3dx interop: a later velocity command cancels a position move", "[hil][p3dx][interop]") {
  Bench b;
  b.open_and_enable();
  b.send(arcos_bytes(arcos::Cmd::kMove, 3000));
  b.run_ms(1000);
  CHECK(b.emu.telemetry().v_mmps > 200.0);
  b.send(arcos_bytes(arcos::Cmd::kVel, 0));  // VEL cancels MOVE
  b.run_ms(3000);
  const double x = b.emu.telemetry().odom_pose_mm.x_m;
  CHECK(b.emu.telemetry().v_mmps == 0.0);
  CHECK(x < 1000.0);
  b.run_ms(2000);
  CHECK(b.emu.telemetry().odom_pose_mm.x_m == Approx(x));  // stays cancelled
  // RVEL cancels HEAD; the translation is independent of the rotation.
  b.send(arcos_bytes(arcos::Cmd::kHead, 170));
  b.run_ms(500);
  b.send(arcos_bytes(arcos::Cmd::kRVel, 0));
  b.run_ms(3000);
  const double th = b.odo_th_deg();
  CHECK(th < 100.0);
  CHECK(b.emu.telemetry().w_dps == 0.0);
  // STOP cancels both.
  b.send(arcos_bytes(arcos::Cmd::kMove, 2000));
  b.send(arcos_bytes(arcos::Cmd::kDHead, 90));
  b.run_ms(800);
  b.send(arcos_bytes(arcos::Cmd::kStop));
  b.run_ms(3000);
  CHECK(b.emu.telemetry().v_mmps == 0.0);
  CHECK(b.emu.telemetry().w_dps == 0.0);
  CHECK(b.emu.telemetry().odom_pose_mm.x_m < x + 1000.0);
}

TEST_CASE("p3dx interop: a watchdog-stopped robot stays stopped when a reconnecting client sends SYNC0", "[hil][p3dx][interop]") {
  Bench b;
  b.open_and_enable();
  b.send(arcos_bytes(arcos::Cmd::kVel, 300));
  b.run_ms(1500);
  REQUIRE(b.emu.telemetry().v_mmps == Approx(300.0));
  b.run_ms(2500, /*pulse=*/false);  // the client died: the watchdog stops the robot
  REQUIRE(b.emu.telemetry().watchdog_tripped);
  REQUIRE(b.emu.telemetry().v_mmps == 0.0);
  // A new client: SYNC0 (the same bytes as PULSE, the robot cannot tell them apart).
  b.max_v = 0.0;
  b.send(arcos_bytes(arcos::Cmd::kSync0));
  b.run_ms(1000, false);
  CHECK_FALSE(b.emu.telemetry().watchdog_tripped);
  CHECK(b.max_v == 0.0);
  CHECK(b.emu.telemetry().target_v_mmps == 0.0);
  // The SIPs it streams say "stopped", so ARIA-like clients CLOSE and connect afresh; a new
  // velocity command drives again.
  b.send(arcos_bytes(arcos::Cmd::kVel, 200));
  b.run_ms(1500);
  CHECK(b.emu.telemetry().v_mmps == Approx(200.0));
}

TEST_CASE("p3dx interop: a new session starts with zero target velocity", "[hil][p3dx][interop]") {
  Bench b;
  b.open_and_enable();
  b.send(arcos_bytes(arcos::Cmd::kVel, 300));
  b.send(arcos_bytes(arcos::Cmd::kMove, 2000));
  b.run_ms(500);
  // A client that reconnects through CLOSE, SYNC0..OPEN, ENABLE 1 finds the robot at rest.
  b.send(arcos_bytes(arcos::Cmd::kClose));
  b.open_and_enable();
  b.max_v = 0.0;
  b.run_ms(2000);
  CHECK(b.max_v == 0.0);
  CHECK(b.emu.telemetry().target_v_mmps == 0.0);
}

TEST_CASE("p3dx interop: the CONFIGpac carries the later fields and decodes to the end", "[hil][p3dx][interop]") {
  Bench b;
  b.open_and_enable();
  b.emu.receive(arcos_bytes(arcos::Cmd::kConfig, 1), b.now);
  Bytes out;
  b.emu.take_output(out);
  arcos::PacketParser parser;
  std::span<const std::uint8_t> in(out);
  arcos::Packet p;
  bool found = false;
  for (;;) {
    bool got = false;
    in = in.subspan(parser.feed(in, p, got));
    if (got && p.type == arcos::kTypeConfig) {
      found = true;
      break;
    }
    if (!got && in.empty()) break;
  }
  REQUIRE(found);
  arcos::ConfigPacket c;
  REQUIRE(arcos::decode_config(p, c) == arcos::DecodeStatus::kOk);
  CHECK(c.watchdog_ms == 2000);
  CHECK(c.firmware_version == "splam-p3dx-sim");
  CHECK(c.high_temperature_shutdown == -128);
  CHECK(c.fields_present == 64);  // 38 up to autobaud (name included) + 26 after it: all ARIA reads
  CHECK(p.n + 3u > 124u);
}
