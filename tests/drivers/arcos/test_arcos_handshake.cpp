// The client's handshake against a scripted robot on a pty (not the emulator): a lost reply is
// retried, an out-of-sequence reply restarts at SYNC0, an unknown subclass is refused.
#include <catch2/catch.hpp>

#include <poll.h>

#include <algorithm>
#include <cmath>
#include <numbers>
#include <string>
#include <vector>

#include "drivers/arcos/arcos_client.hpp"
#include "drivers/arcos/arcos_codec.hpp"
#include "drivers/serial/pty.hpp"

namespace arcos = splam::drivers::arcos;
using splam::drivers::PtyPair;

namespace {

constexpr arcos::TimeNs kMs = 1'000'000;

struct ScriptedRobot {
  PtyPair pty;
  arcos::PacketParser parser;
  std::string subclass = "p3dx";
  int sync0_seen = 0;
  bool open = false;
  arcos::TimeNs next_sip = 0;
  std::vector<std::uint8_t> received;  // command numbers
  std::vector<std::int16_t> th;         // THPOS of successive SIPs (empty: 0), the last repeated
  std::size_t sips_sent = 0;

  void reply(std::uint8_t type, const std::vector<std::uint8_t>& data = {}) {
    arcos::Frame f;
    arcos::encode_raw(type, data, f);
    pty.write_master(f.view(), 100);
  }
  void on_command(const arcos::Packet& p) {
    received.push_back(p.type);
    if (open) return;
    switch (p.type) {
      case 0:
        ++sync0_seen;
        if (sync0_seen == 1) return;          // lost: the client must retry
        if (sync0_seen == 2) { reply(1); return; }  // out of sequence: the client must restart
        reply(0);
        return;
      case 1:
        if (!p.view().empty() || received.size() > 4) {
          // OPEN (ARIA style, with argument) after the SYNCs
          bool synced = false;
          for (std::size_t i = 0; i + 1 < received.size(); ++i) synced |= received[i] == 2;
          if (synced) { open = true; return; }
        }
        reply(1);
        return;
      case 2: {
        std::vector<std::uint8_t> d;
        for (const std::string& s : {std::string("scripted"), std::string("Pioneer"), subclass}) {
          d.insert(d.end(), s.begin(), s.end());
          d.push_back(0);
        }
        reply(2, d);
        return;
      }
      default: return;
    }
  }
  void pump(arcos::TimeNs now) {
    std::uint8_t buf[256];
    for (;;) {
      const auto r = pty.read_master(buf, 0);
      if (r.status != splam::drivers::IoStatus::kOk || r.bytes == 0) break;
      std::span<const std::uint8_t> in(buf, r.bytes);
      arcos::Packet p;
      for (;;) {
        bool got = false;
        in = in.subspan(parser.feed(in, p, got));
        if (got) on_command(p);
        if (!got && in.empty()) break;
      }
    }
    if (open && now >= next_sip) {
      std::vector<std::uint8_t> sip(19, 0);
      sip[10] = 120;  // 12.0 V
      if (!th.empty()) {
        const auto v = static_cast<std::uint16_t>(th[std::min(sips_sent, th.size() - 1)]);
        sip[4] = static_cast<std::uint8_t>(v & 0xFF);
        sip[5] = static_cast<std::uint8_t>(v >> 8);
      }
      reply(0x32, sip);
      ++sips_sent;
      next_sip = now + 100 * kMs;
    }
  }
};

bool run(ScriptedRobot& robot, arcos::ArcosClient& c, arcos::TimeNs& now, int max_ticks) {
  for (int i = 0; i < max_ticks; ++i) {
    now += 10 * kMs;
    robot.pump(now);
    pollfd p{c.port_fd(), POLLIN, 0};
    if (c.port_fd() >= 0) ::poll(&p, 1, 2);
    c.step(now);
    pollfd m{robot.pty.master_fd(), POLLIN, 0};
    ::poll(&m, 1, 2);
    if (c.state() == arcos::ClientState::kActive) return true;
    if (c.state() == arcos::ClientState::kInactive) return false;
  }
  return false;
}

}  // namespace

TEST_CASE("arcos handshake: lost reply retried, out-of-sequence reply restarts at SYNC0", "[drivers][arcos]") {
  ScriptedRobot robot;
  std::string err;
  REQUIRE(robot.pty.open(&err));
  arcos::ArcosClient c;
  arcos::ArcosParams p;
  p.port = robot.pty.slave_path();
  REQUIRE(c.configure(p, &err) == arcos::ArcosStatus::kOk);
  arcos::TimeNs now = 0;
  REQUIRE(c.activate(now, &err) == arcos::ArcosStatus::kOk);
  REQUIRE(run(robot, c, now, 500));
  CHECK(robot.sync0_seen >= 3);
  CHECK(c.stats().handshake_restarts >= 2);  // one timeout, one out-of-sequence reply
  CHECK(c.identity().name == "scripted");
  CHECK(c.factors().dist_conv_mm == 0.485);
  // The timeout cost one sync_reply_timeout_ms, not more.
  CHECK(now <= 2 * p.sync_reply_timeout_ms * kMs);
  for (int i = 0; i < 30; ++i) {
    now += 10 * kMs;
    robot.pump(now);
    ::poll(nullptr, 0, 1);
    c.step(now);
  }
  CHECK(c.robot().battery_v == Approx(12.0));
  CHECK(c.state() == arcos::ClientState::kActive);
}

TEST_CASE("arcos handshake: an unknown subclass is refused, a configured one overrides", "[drivers][arcos]") {
  for (bool configured : {false, true}) {
    ScriptedRobot robot;
    robot.subclass = "box";
    std::string err;
    REQUIRE(robot.pty.open(&err));
    arcos::ArcosClient c;
    arcos::ArcosParams p;
    p.port = robot.pty.slave_path();
    if (configured) p.subclass = "p3dx-sh";
    REQUIRE(c.configure(p, &err) == arcos::ArcosStatus::kOk);
    arcos::TimeNs now = 0;
    REQUIRE(c.activate(now, &err) == arcos::ArcosStatus::kOk);
    const bool active = run(robot, c, now, 500);
    CHECK(active == configured);
    if (!configured) {
      CHECK(c.state() == arcos::ClientState::kInactive);
      CHECK((c.take_events() & arcos::kEventUnknownSubclass) != 0);
    } else {
      CHECK(c.factors().dist_conv_mm == 1.0);
    }
  }
}

TEST_CASE("arcos handshake: configured conversion factors override the subclass's", "[drivers][arcos]") {
  ScriptedRobot robot;
  std::string err;
  REQUIRE(robot.pty.open(&err));
  arcos::ArcosClient c;
  arcos::ArcosParams p;
  p.port = robot.pty.slave_path();
  p.dist_conv_mm = 0.5;
  p.angle_conv_rad = 0.0015;
  REQUIRE(c.configure(p, &err) == arcos::ArcosStatus::kOk);
  arcos::TimeNs now = 0;
  REQUIRE(c.activate(now, &err) == arcos::ArcosStatus::kOk);
  REQUIRE(run(robot, c, now, 500));
  CHECK(c.factors().dist_conv_mm == 0.5);
  CHECK(c.factors().angle_conv_rad == 0.0015);
  CHECK(c.factors().vel_conv_mmps == 1.0);
  p.dist_conv_mm = -1.0;
  arcos::ArcosClient bad;
  CHECK(bad.configure(p, &err) == arcos::ArcosStatus::kBadParams);
  CHECK(err.find("dist_conv_mm") != std::string::npos);
}

// ---------------------------------------------------------------- interop (issue 19)

TEST_CASE("arcos interop: the P3DX family is accepted, any case, with accessory suffixes, on the base's factors", "[drivers][arcos][interop]") {
  // AMRISim's default P3DX model answers p3dx-sh-lms1xx; ARIA accepts it (a parameter file per
  // accessory set on the same base).
  const std::pair<const char*, double> cases[] = {
      {"p3dx", 0.485}, {"P3DX", 0.485}, {"p3dx-sh", 1.0}, {"P3DX-SH", 1.0},
      {"p3dx-sh-lms1xx", 1.0}, {"p3dx-sh-lms200", 1.0}, {"P3DX-SH-LMS1XX", 1.0}};
  for (const auto& [subclass, dist] : cases) {
    CAPTURE(subclass);
    ScriptedRobot robot;
    robot.subclass = subclass;
    std::string err;
    REQUIRE(robot.pty.open(&err));
    arcos::ArcosClient c;
    arcos::ArcosParams p;
    p.port = robot.pty.slave_path();
    REQUIRE(c.configure(p, &err) == arcos::ArcosStatus::kOk);
    arcos::TimeNs now = 0;
    REQUIRE(c.activate(now, &err) == arcos::ArcosStatus::kOk);
    CHECK(run(robot, c, now, 500));
    CHECK(c.identity().subclass == subclass);
    CHECK(c.factors().dist_conv_mm == dist);
    CHECK(c.factors().angle_conv_rad == 0.001534);
    // The same names are accepted as the configured subclass.
    arcos::ArcosParams q;
    q.subclass = subclass;
    arcos::ArcosClient d;
    CHECK(d.configure(q, &err) == arcos::ArcosStatus::kOk);
  }
}

TEST_CASE("arcos interop: other robots are refused, the robot's name in the error", "[drivers][arcos][interop]") {
  for (const char* subclass : {"p3at", "peoplebot", "p3at-sh", "P3DXSH", "p3dx-", "p3dx-sh--x", "amigo"}) {
    CAPTURE(subclass);
    ScriptedRobot robot;
    robot.subclass = subclass;
    std::string err;
    REQUIRE(robot.pty.open(&err));
    arcos::ArcosClient c;
    arcos::ArcosParams p;
    p.port = robot.pty.slave_path();
    REQUIRE(c.configure(p, &err) == arcos::ArcosStatus::kOk);
    arcos::TimeNs now = 0;
    REQUIRE(c.activate(now, &err) == arcos::ArcosStatus::kOk);
    CHECK_FALSE(run(robot, c, now, 500));
    CHECK(c.state() == arcos::ClientState::kInactive);
    CHECK((c.take_events() & arcos::kEventUnknownSubclass) != 0);
    CHECK(c.last_error().find(std::string("\"") + subclass + "\"") != std::string::npos);
    CHECK(c.last_error().find("not a P3DX") != std::string::npos);
    arcos::ArcosParams q;
    q.subclass = subclass;
    arcos::ArcosClient d;
    CHECK(d.configure(q, &err) == arcos::ArcosStatus::kBadParams);
    CHECK(err.find(subclass) != std::string::npos);
  }
}

TEST_CASE("arcos interop: THPOS as 0..4095 (p3dx-sim) or signed (AMRISim) gives the same heading", "[drivers][arcos][interop]") {
  // The same motion, counted in heading units: a turn to -48.9 deg (raw D3 0D = 3539 against
  // D3 FD = -557, the capture), on through -180 deg, back, and a full turn.
  std::vector<int> counts;
  for (int k = 0; k >= -557; k -= 50) counts.push_back(k);
  counts.push_back(-557);
  for (int k = -557; k >= -2600; k -= 90) counts.push_back(k);
  for (int k = -2600; k <= 4500; k += 110) counts.push_back(k);
  auto run_with = [&](bool signed_form) {
    ScriptedRobot robot;
    for (int k : counts) {
      const int u = ((k % 4096) + 4096) % 4096;            // 0..4095
      const int sg = u >= 2048 ? u - 4096 : u;              // -2048..2047
      robot.th.push_back(static_cast<std::int16_t>(signed_form ? sg : u));
    }
    std::string err;
    REQUIRE(robot.pty.open(&err));
    arcos::ArcosClient c;
    arcos::ArcosParams p;
    p.port = robot.pty.slave_path();
    REQUIRE(c.configure(p, &err) == arcos::ArcosStatus::kOk);
    arcos::TimeNs now = 0;
    REQUIRE(c.activate(now, &err) == arcos::ArcosStatus::kOk);
    REQUIRE(run(robot, c, now, 500));
    std::vector<double> th;
    std::uint64_t seen = 0;
    for (int i = 0; i < 20000 && robot.sips_sent < counts.size() + 2; ++i) {
      now += 10 * arcos::TimeNs{1'000'000};
      robot.pump(now);
      pollfd pf{c.port_fd(), POLLIN, 0};
      ::poll(&pf, 1, 2);
      c.step(now);
      if (c.robot().sip_count != seen) {
        seen = c.robot().sip_count;
        th.push_back(c.robot().odom.th_rad);
      }
    }
    return th;
  };
  {
    const std::vector<double> a = run_with(false), b = run_with(true);
    REQUIRE(a.size() >= counts.size());
    REQUIRE(b.size() == a.size());
    for (std::size_t i = 0; i < a.size(); ++i) {
      CAPTURE(i);
      CHECK(a[i] == Approx(b[i]).margin(1e-12));
      // and both follow the motion (th[0] is the handshake's SIP, the session's origin)
      const int k = counts[std::min(i, counts.size() - 1)];
      CHECK(std::remainder(a[i] - k * 0.001534, 2 * std::numbers::pi) == Approx(0.0).margin(1e-9));
    }
  }
}
