// Interop (issue 19): a client crashes mid-session (its bytes stop, at a frame boundary or in the
// middle of a frame) while the robot drives; splamd's own ArcosClient opens the port 0.2 s later
// (the robot still driving) or 2.5 s later (the robot's watchdog has stopped it). Whatever the
// robot's revival rule, the new session must leave the robot stopped: no acceleration from the
// reconnecting client's SYNC0, at rest once connected, and at rest afterwards.
#include <catch2/catch.hpp>

#include <poll.h>

#include <algorithm>
#include <cmath>
#include <string>
#include <vector>

#include "drivers/arcos/arcos_client.hpp"
#include "arcos_bytes.hpp"
#include "drivers/arcos/arcos_codec.hpp"
#include "drivers/serial/serial_port.hpp"
#include "hil_mocks/p3dx/p3dx_emulator.hpp"
#include "hil_mocks/p3dx/p3dx_pty_server.hpp"
#include "hil_world_fixtures.hpp"

using namespace splam;
using namespace splam::hil::p3dx;
namespace arcos = splam::drivers::arcos;
using Bytes = std::vector<std::uint8_t>;

namespace {

constexpr TimeNs kMs = 1'000'000;

void wait_readable(int fd, int timeout_ms) {
  if (fd < 0) return;
  pollfd p{fd, POLLIN, 0};
  ::poll(&p, 1, timeout_ms);
}

using splam::hil::test::arcos_bytes;

struct Outcome {
  bool connected = false;
  double v_at_reconnect = 0.0;     // mm/s when the new client opened the port
  double max_v_after = 0.0;        // the most |v| seen from then on
  double max_v_connected = 0.0;    // ... once the new session is active
  double v_end = 0.0, target_end = 0.0;
};

Outcome crash_then_reconnect(TimeNs delay_ms, bool cut_mid_frame, bool revive_last_speed) {
  hil::World world = hil::World::load_string(hil::test::kHall30m, "hall");
  P3dxParams ep;
  ep.watchdog_revives_last_speed = revive_last_speed;
  P3dxEmulator emu(world, ep);
  P3dxPtyServer server(emu);
  std::string err;
  REQUIRE(server.open(&err));
  TimeNs now = 0;
  server.pump(now);
  auto tick = [&] {
    now += 10 * kMs;
    server.pump(now);
  };
  Outcome o;
  {
    // The crashed client: ARIA's bytes, then VEL 300, then nothing (a partial VEL when cut).
    drivers::SerialPort crashed;
    REQUIRE(crashed.open(server.slave_path(), 9600, &err));
    auto put = [&](const Bytes& b) {
      REQUIRE(crashed.write_all(b, 100).status == drivers::IoStatus::kOk);
      wait_readable(server.master_fd(), 100);
      tick();
    };
    put({0x57, 0x4D, 0x53, 0x32, 0x0D});
    put(arcos_bytes(arcos::Cmd::kSync0));
    put(arcos_bytes(arcos::Cmd::kSync1));
    put(arcos_bytes(arcos::Cmd::kSync2));
    put(arcos_bytes(arcos::Cmd::kOpen, 1));
    put(arcos_bytes(arcos::Cmd::kEnable, 1));
    put(arcos_bytes(arcos::Cmd::kVel, 300));
    for (int i = 0; i < 150; ++i) {  // 1.5 s of driving, kept alive
      if (i % 25 == 0) put(arcos_bytes(arcos::Cmd::kPulse));
      else tick();
    }
    REQUIRE(emu.telemetry().v_mmps == Approx(300.0));
    if (cut_mid_frame) {
      Bytes vel = arcos_bytes(arcos::Cmd::kVel, 300);
      vel.resize(5);  // FA FB 06 0B 3B, and then the process died
      put(vel);
    }
  }  // the crashed client's port is closed
  for (TimeNs t = 0; t < delay_ms; t += 10) tick();
  o.v_at_reconnect = std::abs(emu.telemetry().v_mmps);
  if (delay_ms > 2000) REQUIRE(emu.telemetry().watchdog_tripped);

  arcos::ArcosClient client;
  arcos::ArcosParams cp;
  cp.port = server.slave_path();
  REQUIRE(client.configure(cp, &err) == arcos::ArcosStatus::kOk);
  REQUIRE(client.activate(now, &err) == arcos::ArcosStatus::kOk);
  for (int i = 0; i < 600; ++i) {  // 6 s; the client never asks for motion (PULSEs only)
    now += 10 * kMs;
    if (server.pump(now) > 0) wait_readable(client.port_fd(), 100);
    const std::uint64_t tx = client.stats().bytes_tx;
    client.step(now);
    if (client.stats().bytes_tx != tx) wait_readable(server.master_fd(), 100);
    const double v = std::abs(emu.telemetry().v_mmps);
    o.max_v_after = std::max(o.max_v_after, v);
    if (client.state() == arcos::ClientState::kActive && client.robot().motors_enabled) {
      o.connected = true;
      o.max_v_connected = std::max(o.max_v_connected, v);
    }
  }
  o.v_end = emu.telemetry().v_mmps;
  o.target_end = emu.telemetry().target_v_mmps;
  return o;
}

}  // namespace

TEST_CASE("p3dx interop: our client reconnecting after a crashed client leaves the robot stopped", "[hil][p3dx][interop]") {
  for (TimeNs delay : {TimeNs{200}, TimeNs{2500}}) {
    for (bool cut : {false, true}) {
      for (bool revive : {false, true}) {
        CAPTURE(delay, cut, revive);
        const Outcome o = crash_then_reconnect(delay, cut, revive);
        CHECK(o.connected);
        CHECK(o.max_v_connected == 0.0);  // at rest from the first SIP of the new session on
        CHECK(o.v_end == 0.0);
        CHECK(o.target_end == 0.0);
        if (delay == 200) CHECK(o.v_at_reconnect == Approx(300.0));  // still driving: no watchdog yet
        if (!revive) {
          // The emulator's rule (docs/interop.md): a new client's SYNC0 never speeds the robot up.
          CHECK(o.max_v_after <= o.v_at_reconnect + 1e-9);
        } else {
          // The manual's rule (revive to the last speed): our client's SYNC0 revives a stopped
          // robot, and its CLOSE on the first SIP (within one SIP period) stops it again.
          CHECK(o.max_v_after <= std::max(o.v_at_reconnect, 60.0));
        }
      }
    }
  }
}
