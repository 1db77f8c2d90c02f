// Hardware-in-the-loop over pseudo-terminals: the real ArcosClient (termios SerialPort) against the
// emulated P3DX on a pty, in lockstep on simulated time (the emulator runs faster than real time
// and every timing figure is exact): connect, square, 20 m past the counter wrap, watchdog,
// command timeout, bumper, unplug/replug, an already-open robot, clean shutdown.
#include <catch2/catch.hpp>

#include <poll.h>
#include <unistd.h>

#include <atomic>
#include <chrono>
#include <cmath>
#include <filesystem>
#include <functional>
#include <span>
#include <string>
#include <thread>

#include "drivers/arcos/arcos_client.hpp"
#include "hil_mocks/p3dx/p3dx_emulator.hpp"
#include "hil_mocks/p3dx/p3dx_pty_server.hpp"
#include "hil_world_fixtures.hpp"
#include "rt/alloc_counter.hpp"
#include "rt/clock.hpp"

using namespace splam;
using namespace splam::hil::p3dx;
namespace arcos = splam::drivers::arcos;

namespace {

constexpr TimeNs kMs = 1'000'000;

void wait_readable(int fd, int timeout_ms) {
  if (fd < 0) return;
  pollfd p{fd, POLLIN, 0};
  ::poll(&p, 1, timeout_ms);
}

std::string unique_link() {
  static std::atomic<int> n{0};
  return (std::filesystem::temp_directory_path() /
          ("splam-p3dx-" + std::to_string(::getpid()) + "-" + std::to_string(n++))).string();
}

struct Rig {
  hil::World world;
  P3dxEmulator emu;
  P3dxPtyServer server;
  arcos::ArcosClient client;
  std::string link = unique_link();
  TimeNs now = 0;
  std::uint32_t events = 0;  // accumulated client events
  bool client_steps = true;

  Rig(P3dxParams ep, arcos::ArcosParams cp, std::string_view world_json = hil::test::kHall30m)
      : world(hil::World::load_string(world_json, "test-world")), emu(world, ep), server(emu) {
    std::string err;
    REQUIRE(server.open(&err));
    REQUIRE(server.link_to(link, &err));
    cp.port = link;
    REQUIRE(client.configure(cp, &err) == arcos::ArcosStatus::kOk);
    server.pump(now);
    REQUIRE(client.activate(now, &err) == arcos::ArcosStatus::kOk);
    wait_readable(server.master_fd(), 100);
  }
  ~Rig() { std::filesystem::remove(link); }

  // One 10 ms lockstep tick; waits for the bytes each side wrote to reach the other.
  void tick(TimeNs dt_ms = 10) {
    now += dt_ms * kMs;
    if (server.is_open() && server.pump(now) > 0) wait_readable(client.port_fd(), 100);
    if (!client_steps) return;
    const std::uint64_t tx = client.stats().bytes_tx;
    client.step(now);
    events |= client.take_events();
    if (client.stats().bytes_tx != tx && server.is_open()) wait_readable(server.master_fd(), 100);
  }
  bool run_until(const std::function<bool()>& done, TimeNs max_ms) {
    const TimeNs end = now + max_ms * kMs;
    while (now < end) {
      tick();
      if (done()) return true;
    }
    return false;
  }
  void run_ms(TimeNs ms) {
    const TimeNs end = now + ms * kMs;
    while (now < end) tick();
  }
  bool connect() {
    return run_until([&] { return client.state() == arcos::ClientState::kActive && client.robot().motors_enabled; }, 3000);
  }
  /// Connected, then driving ahead at 0.3 m/s until the odometry passes x_m.
  bool connect_and_drive_to(double x_m) {
    return connect() && run_until([&] {
             client.set_velocity(0.3, 0.0, now);
             return client.robot().odom.x_m > x_m;
           }, 10000);
  }
};

arcos::ArcosParams client_params() {
  arcos::ArcosParams p;
  p.baud = 9600;
  p.max_vel_mps = 1.5;
  p.max_rotvel_dps = 60.0;
  return p;
}

double heading_diff(double a, double b) { return core::wrap_angle(a - b); }

}  // namespace

TEST_CASE("p3dx hil: connect over a pty, identity, factors, motors enabled, sonar", "[hil][p3dx]") {
  Rig rig({}, client_params());
  REQUIRE(rig.connect());
  CHECK(rig.client.identity().robot_class == "Pioneer");
  CHECK(rig.client.identity().subclass == "p3dx-sh");
  CHECK(rig.client.factors().dist_conv_mm == 1.0);
  CHECK((rig.events & arcos::kEventConnected) != 0);
  rig.run_ms(300);
  REQUIRE(rig.client.config_packet().has_value());
  CHECK(rig.client.config_packet()->subtype == "p3dx-sh");
  const auto& r = rig.client.robot();
  CHECK(r.battery_v == Approx(13.0));
  CHECK(r.sonar_count == 16);
  // Sonar 4 looks 10 deg right of forward: the far wall of the hall, about 28 m, beyond 5 m range.
  CHECK(r.sonar_range_m[4] == Approx(5.0));
  // Sonar 0 looks left (+90 deg): the wall at y = 5 from y = 1.5 + 0.136.
  CHECK(r.sonar_range_m[0] == Approx(5.0 - 1.5 - 0.136).margin(0.002));
  CHECK(rig.client.stats().bad_checksums == 0);
  CHECK(rig.client.stats().sips >= 3);
}

TEST_CASE("p3dx hil: 2 m square, odometry exact to the counters, truth within the noise", "[hil][p3dx]") {
  P3dxParams ep;
  ep.left_wheel_error = 0.002;
  ep.right_wheel_error = -0.001;
  ep.wheelbase_error = 0.003;
  ep.noise_m_per_sqrt_m = 0.002;
  ep.noise_rad_per_sqrt_rad = 0.005;
  ep.seed = 7;
  Rig rig(ep, client_params());
  REQUIRE(rig.connect());
  for (int side = 0; side < 4; ++side) {
    const core::Pose2 s0 = rig.client.robot().odom;
    REQUIRE(rig.run_until([&] {
      const core::Pose2 p = rig.client.robot().odom;
      const double d = std::hypot(p.x_m - s0.x_m, p.y_m - s0.y_m);
      rig.client.set_velocity(d < 1.85 ? 0.4 : 0.1, 0.0, rig.now);
      return d >= 2.0;
    }, 20000));
    rig.client.set_velocity(0.0, 0.0, rig.now);
    rig.run_ms(1500);
    const double th0 = s0.th_rad;
    REQUIRE(rig.run_until([&] {
      const double turned = heading_diff(rig.client.robot().odom.th_rad, th0);
      rig.client.set_velocity(0.0, turned < 1.4 ? 0.5 : 0.1, rig.now);
      return turned >= std::numbers::pi / 2;
    }, 20000));
    rig.client.set_velocity(0.0, 0.0, rig.now);
    rig.run_ms(1500);
  }
  rig.run_ms(500);  // at rest: the last SIP holds the emulator's final odometry
  const auto t = rig.emu.telemetry();
  const core::Pose2 odo = rig.client.robot().odom;
  // The client's odometry is the emulator's to the counter resolution (1 mm, 2 pi / 4096).
  CHECK(std::abs(odo.x_m - t.odom_pose_mm.x_m * 1e-3) <= 0.0005 + 1e-9);
  CHECK(std::abs(odo.y_m - t.odom_pose_mm.y_m * 1e-3) <= 0.0005 + 1e-9);
  CHECK(std::abs(heading_diff(odo.th_rad, t.odom_pose_mm.th_rad)) <= 0.5 * 0.001534 + 1e-9);
  // Back near the start in odometry (the square is closed to the stopping tolerance).
  CHECK(std::hypot(odo.x_m, odo.y_m) < 0.25);
  // Truth vs odometry: differs (the errors are in effect) but within what the configured errors
  // allow over D = 8 m and 2 pi of turning: heading from the wheel mismatch over the distance and
  // the wheelbase error over the turns, plus 3 sigma of the random parts; position from the
  // heading error over half the distance.
  const core::Pose2 truth = core::between(hil::test::kHallStart, t.true_pose);
  const double pos_err = std::hypot(truth.x_m - odo.x_m, truth.y_m - odo.y_m);
  const double th_err = std::abs(heading_diff(truth.th_rad, odo.th_rad));
  const double D = 8.0, turn = 2.0 * std::numbers::pi, B = ep.wheelbase_m;
  const double th_bound =
      std::abs(ep.right_wheel_error - ep.left_wheel_error) * D / B +
      std::abs(0.5 * (ep.right_wheel_error + ep.left_wheel_error) - ep.wheelbase_error) * turn +
      3.0 * (ep.noise_rad_per_sqrt_rad * std::sqrt(turn) + std::sqrt(2.0) * ep.noise_m_per_sqrt_m * std::sqrt(D) / B);
  const double pos_bound = th_bound * D / 2.0 + 3.0 * ep.noise_m_per_sqrt_m * std::sqrt(D) +
                           0.5 * std::abs(ep.right_wheel_error + ep.left_wheel_error) * D;
  CHECK(pos_err > 1e-3);
  CHECK(th_err > 1e-3);
  CHECK(pos_err < pos_bound);
  CHECK(th_err < th_bound);
  // Without any error, truth and odometry agree closely (checked in the 20 m test).
  INFO("pos_err " << pos_err << " (bound " << pos_bound << "), th_err " << th_err << " (bound " << th_bound << ")");
}

TEST_CASE("p3dx hil: 20 m straight as a p3dx past the 15.9 m counter wrap keeps a continuous pose", "[hil][p3dx]") {
  P3dxParams ep;
  REQUIRE(P3dxParams::for_subclass("p3dx", ep));
  ep.accel_mmps2 = 500.0;
  Rig rig(ep, client_params());
  REQUIRE(rig.connect());
  CHECK(rig.client.factors().dist_conv_mm == 0.485);
  double prev_x = rig.client.robot().odom.x_m;
  std::uint64_t prev_sips = rig.client.stats().sips;
  double max_step = 0.0;
  bool jump = false;
  bool wrapped = false;
  std::uint16_t prev_raw = 0;
  REQUIRE(rig.run_until([&] {
    // 1.5 m/s: 150 mm per SIP, beyond p2os's 100 mm "tainted" limit: none may be dropped.
    rig.client.set_velocity(rig.client.robot().odom.x_m < 19.5 ? 1.5 : 0.3, 0.0, rig.now);
    if (rig.client.stats().sips != prev_sips) {
      const double x = rig.client.robot().odom.x_m;
      const double step = x - prev_x;
      max_step = std::max(max_step, step);
      if (step < -1e-9 || step > 0.2) jump = true;
      prev_x = x;
      prev_sips = rig.client.stats().sips;
      const std::uint16_t raw = rig.emu.telemetry().xpos_raw;
      if (raw < prev_raw) wrapped = true;
      prev_raw = raw;
    }
    return rig.client.robot().odom.x_m >= 20.0;
  }, 40000));
  rig.client.set_velocity(0.0, 0.0, rig.now);
  rig.run_ms(2000);
  CHECK(wrapped);
  CHECK_FALSE(jump);
  CHECK(max_step > 0.14);  // the 1.5 m/s steps were kept whole
  const auto t = rig.emu.telemetry();
  const core::Pose2 odo = rig.client.robot().odom;
  CHECK(odo.x_m > 20.0);
  CHECK(std::abs(odo.x_m - t.odom_pose_mm.x_m * 1e-3) <= 0.5 * 0.485e-3 + 1e-9);
  CHECK(std::abs(odo.y_m) < 1e-6);
  // No error configured: truth agrees with odometry.
  CHECK(t.true_pose.x_m - hil::test::kHallStart.x_m == Approx(odo.x_m).margin(0.001));
}

TEST_CASE("p3dx hil: robot watchdog stops the robot 2 s after the client's last packet", "[hil][p3dx]") {
  Rig rig({}, client_params());
  REQUIRE(rig.connect());
  REQUIRE(rig.run_until([&] {
    rig.client.set_velocity(0.3, 0.0, rig.now);
    return rig.emu.telemetry().v_mmps >= 300.0;
  }, 5000));
  // The daemon "dies": nothing is sent any more. The emulator keeps running.
  rig.client_steps = false;
  const TimeNs last_packet = rig.emu.telemetry().last_packet_ns;
  REQUIRE(rig.run_until([&] { return rig.emu.telemetry().v_mmps == 0.0; }, 5000));
  const TimeNs stop_after = rig.now - last_packet;
  CHECK(rig.emu.telemetry().watchdog_tripped);
  CHECK(stop_after > 2000 * kMs);
  CHECK(stop_after <= 2500 * kMs);
}

TEST_CASE("p3dx hil: a silent planner is stopped by the command timeout, keep-alives continue", "[hil][p3dx]") {
  Rig rig({}, client_params());
  REQUIRE(rig.connect());
  rig.run_ms(200);
  rig.client.set_velocity(0.3, 0.2, rig.now);  // one command, never refreshed
  const TimeNs cmd_at = rig.now;
  REQUIRE(rig.run_until([&] { return rig.client.sent_v_mps() == 0.0 && rig.now > cmd_at + 100 * kMs; }, 2000));
  const TimeNs stop_sent_after = rig.now - cmd_at;
  CHECK(stop_sent_after > 600 * kMs);
  CHECK(stop_sent_after <= 620 * kMs);
  CHECK((rig.events & arcos::kEventCmdTimeout) != 0);
  REQUIRE(rig.run_until([&] { return rig.emu.telemetry().v_mmps == 0.0 && rig.emu.telemetry().w_dps == 0.0; }, 3000));
  rig.run_ms(3000);  // PULSEs keep the robot's watchdog fed while the daemon lives
  CHECK_FALSE(rig.emu.telemetry().watchdog_tripped);
  CHECK(rig.client.state() == arcos::ClientState::kActive);
  CHECK(rig.client.stats().pulses_tx >= 8);
}

TEST_CASE("p3dx hil: a bumper hit stops the robot at once and is reported", "[hil][p3dx]") {
  Rig rig({}, client_params(), hil::test::kSmallRoom);
  REQUIRE(rig.connect());
  REQUIRE(rig.run_until([&] {
    rig.client.set_velocity(0.5, 0.0, rig.now);  // the planner insists
    return (rig.events & arcos::kEventBumper) != 0;
  }, 15000));
  rig.run_ms(300);
  CHECK(rig.client.robot().front_bumpers != 0);
  CHECK(rig.client.sent_v_mps() <= 0.0);
  CHECK(rig.emu.telemetry().v_mmps == 0.0);
  CHECK(rig.emu.telemetry().true_pose.x_m > 4.0 - hil::kRobotRadius_m - 0.03);
  // Backing away is allowed.
  rig.run_until([&] {
    rig.client.set_velocity(-0.2, 0.0, rig.now);
    return rig.client.robot().front_bumpers == 0 && rig.emu.telemetry().v_mmps < -100.0;
  }, 5000);
  CHECK(rig.client.robot().front_bumpers == 0);
  CHECK(rig.emu.telemetry().v_mmps < 0.0);
}

TEST_CASE("p3dx hil: unplug and replug at the same path reconnects with continuous odometry", "[hil][p3dx]") {
  Rig rig({}, client_params());
  REQUIRE(rig.connect_and_drive_to(0.5));
  rig.client.set_velocity(0.0, 0.0, rig.now);
  rig.run_ms(1500);
  const core::Pose2 before = rig.client.robot().odom;
  // Unplug: the pty goes away.
  rig.server.close();
  const TimeNs unplug_at = rig.now;
  REQUIRE(rig.run_until([&] { return rig.client.state() == arcos::ClientState::kLinkLost; }, 1000));
  CHECK(rig.now - unplug_at <= 500 * kMs);
  CHECK((rig.events & arcos::kEventLinkLost) != 0);
  rig.run_ms(1000);
  // Replug: a new pty, the symlink moved to it; the controller was power-cycled (counters at 0).
  rig.emu.reset_controller();
  std::string err;
  REQUIRE(rig.server.open(&err));
  REQUIRE(rig.server.link_to(rig.link, &err));
  const TimeNs replug_at = rig.now;
  REQUIRE(rig.connect());
  CHECK(rig.client.stats().reconnects == 1);
  CHECK(rig.now - replug_at <= 1000 * kMs);
  CHECK((rig.events & arcos::kEventReconnected) != 0);
  CHECK((rig.events & arcos::kEventOdomGap) != 0);
  rig.run_ms(300);
  const core::Pose2 after = rig.client.robot().odom;
  CHECK(after.x_m == Approx(before.x_m).margin(1e-6));
  CHECK(after.y_m == Approx(before.y_m).margin(1e-6));
  // And it drives on from there.
  REQUIRE(rig.run_until([&] {
    rig.client.set_velocity(0.3, 0.0, rig.now);
    return rig.client.robot().odom.x_m > before.x_m + 0.3;
  }, 10000));
}

TEST_CASE("p3dx hil: a cable pulled while driving: the robot's watchdog stops it, and the odometry counts the travel", "[hil][p3dx]") {
  Rig rig({}, client_params());
  REQUIRE(rig.connect_and_drive_to(0.5));
  const core::Pose2 emu_before = rig.emu.telemetry().odom_pose_mm;
  // Unplugged at speed: no more commands reach the robot; its own watchdog (2 s) stops it, and
  // its controller, still powered, keeps counting.
  rig.server.close();
  // The robot runs on by itself meanwhile; what it sends goes nowhere.
  std::vector<std::uint8_t> lost;
  const auto unplugged_ms = [&](int ms) {
    for (int i = 0; i < ms / 10; ++i) {
      rig.tick();
      rig.emu.step(rig.now);
      rig.emu.take_output(lost);
    }
  };
  unplugged_ms(500);
  CHECK(rig.client.state() == arcos::ClientState::kLinkLost);
  unplugged_ms(2500);
  CHECK(rig.emu.telemetry().watchdog_tripped);
  CHECK(rig.emu.telemetry().v_mmps == 0.0);
  const double travelled_m = (rig.emu.telemetry().odom_pose_mm.x_m - emu_before.x_m) * 1e-3;
  REQUIRE(travelled_m > 0.3);  // it drove on for a while before its watchdog stopped it
  std::string err;
  REQUIRE(rig.server.open(&err));
  REQUIRE(rig.server.link_to(rig.link, &err));
  rig.events = 0;
  REQUIRE(rig.connect());
  CHECK((rig.events & arcos::kEventReconnected) != 0);
  CHECK((rig.events & arcos::kEventOdomGap) == 0);  // nothing lost
  rig.run_ms(300);
  // The client's odometry moved with the robot's counters through the outage (a new session
  // mapped onto the last known pose would have lost the travel).
  const double client_m = rig.client.robot().odom.x_m;
  const double emu_m = rig.emu.telemetry().odom_pose_mm.x_m * 1e-3;
  CHECK(client_m == Approx(emu_m).margin(0.002));
}

TEST_CASE("p3dx hil: a SIP with a good checksum but a step the robot cannot drive is dropped and counted", "[hil][p3dx]") {
  Rig rig({}, client_params());
  REQUIRE(rig.connect_and_drive_to(0.5));
  const double x_before = rig.client.robot().odom.x_m;
  const std::uint64_t sips_before = rig.client.stats().sips;
  // The robot's next SIP with its position moved 2 m along x and its checksum made good again:
  // what two errors that cancel in the 16-bit sum would deliver.
  std::vector<std::uint8_t> out, forged;
  arcos::PacketParser parser;
  for (int i = 0; i < 30 && forged.empty(); ++i) {
    rig.now += 10 * kMs;
    rig.emu.step(rig.now);
    out.clear();
    rig.emu.take_output(out);
    std::span<const std::uint8_t> in(out);
    arcos::Packet p;
    while (!in.empty()) {
      bool got = false;
      const std::size_t used = parser.feed(in, p, got);
      in = in.subspan(used);
      if (got && (p.type == arcos::kTypeSipMoving || p.type == arcos::kTypeSipStopped)) {
        auto d = p.data;
        const int x = (d[0] | (d[1] << 8)) + 2000;  // 2000 counts: a metre or more
        d[0] = static_cast<std::uint8_t>(x & 0xFF);
        d[1] = static_cast<std::uint8_t>((x >> 8) & 0x7F);
        arcos::Frame f;
        REQUIRE(arcos::encode_raw(p.type, {d.data(), p.size}, f) == arcos::EncodeStatus::kOk);
        forged.insert(forged.end(), f.view().begin(), f.view().end());
        break;
      }
      if (!got && used == 0) break;
    }
  }
  REQUIRE_FALSE(forged.empty());
  REQUIRE(::write(rig.server.master_fd(), forged.data(), forged.size()) == static_cast<ssize_t>(forged.size()));
  wait_readable(rig.client.port_fd(), 100);
  rig.client.step(rig.now);
  CHECK(rig.client.stats().sips == sips_before + 1);
  CHECK(rig.client.stats().implausible_sips == 1);
  CHECK(rig.client.stats().bad_checksums == 0);  // it passed its checksum
  CHECK(std::abs(rig.client.robot().odom.x_m - x_before) < 0.1);
  // The good SIPs after it go on from the last good one, not from the forged position.
  rig.run_ms(500);
  CHECK(rig.client.stats().implausible_sips == 1);
  CHECK(rig.client.robot().odom.x_m - x_before < 0.4);
  CHECK(rig.client.robot().odom.x_m > x_before);
}

TEST_CASE("p3dx hil: silent link (no SIPs) is detected within 500 ms", "[hil][p3dx]") {
  Rig rig({}, client_params());
  REQUIRE(rig.connect());
  rig.run_ms(500);
  // The robot stops answering (cable cut without a hang-up): the emulator is no longer pumped.
  const TimeNs last_sip = rig.client.stats().last_sip_ns;
  const TimeNs end = rig.now + 2000 * kMs;
  while (rig.now < end && rig.client.state() == arcos::ClientState::kActive) {
    rig.now += 10 * kMs;
    rig.client.step(rig.now);
    rig.events |= rig.client.take_events();
  }
  REQUIRE(rig.client.state() == arcos::ClientState::kLinkLost);
  CHECK(rig.client.stats().link_lost_at_ns - last_sip <= 500 * kMs);
  CHECK(rig.client.stats().link_lost_at_ns - last_sip >= 300 * kMs);
  // It comes back by itself once the robot answers again.
  REQUIRE(rig.connect());
  CHECK(rig.client.stats().reconnects == 1);
}

TEST_CASE("p3dx hil: a robot left open by a dead client is closed and reconnected", "[hil][p3dx]") {
  hil::World world = hil::World::load_string(hil::test::kHall30m, "hall");
  P3dxEmulator emu(world, {});
  P3dxPtyServer server(emu);
  std::string err;
  REQUIRE(server.open(&err));
  TimeNs now = 0;
  for (int round = 0; round < 2; ++round) {
    arcos::ArcosClient c;
    arcos::ArcosParams p = client_params();
    p.port = server.slave_path();
    REQUIRE(c.configure(p, &err) == arcos::ArcosStatus::kOk);
    REQUIRE(c.activate(now, &err) == arcos::ArcosStatus::kOk);
    bool ok = false;
    for (int i = 0; i < 400 && !ok; ++i) {
      now += 10 * kMs;
      if (server.pump(now) > 0) wait_readable(c.port_fd(), 100);
      c.step(now);
      wait_readable(server.master_fd(), 5);
      ok = c.state() == arcos::ClientState::kActive;
    }
    REQUIRE(ok);
    CHECK(emu.telemetry().open);
    if (round == 1) CHECK(c.stats().handshake_restarts >= 1);  // saw SIPs, sent CLOSE, restarted
    // Round 0 ends without deactivate(): the robot stays open and streaming.
  }
}

TEST_CASE("p3dx hil: clean shutdown stops, disables the motors and closes", "[hil][p3dx]") {
  Rig rig({}, client_params());
  REQUIRE(rig.connect());
  REQUIRE(rig.run_until([&] {
    rig.client.set_velocity(0.3, 0.0, rig.now);
    return rig.emu.telemetry().v_mmps > 100.0;
  }, 5000));
  CHECK(rig.client.deactivate(rig.now) == arcos::ArcosStatus::kOk);
  CHECK(rig.client.state() == arcos::ClientState::kInactive);
  wait_readable(rig.server.master_fd(), 100);
  rig.client_steps = false;
  rig.run_ms(100);
  const auto t = rig.emu.telemetry();
  CHECK_FALSE(t.open);
  CHECK_FALSE(t.motors_enabled);
  CHECK(t.v_mmps == 0.0);
  const std::uint64_t sips = t.sips_sent;
  rig.run_ms(500);
  CHECK(rig.emu.telemetry().sips_sent == sips);  // CLOSE stopped the stream
}

TEST_CASE("p3dx hil: velocity commands are clamped, VEL2 mode drives the wheels", "[hil][p3dx]") {
  arcos::ArcosParams cp = client_params();
  cp.max_vel_mps = 0.4;
  cp.max_rotvel_dps = 30.0;
  cp.use_vel2 = true;
  Rig rig({}, cp);
  REQUIRE(rig.connect());
  rig.client.set_velocity(5.0, 3.0, rig.now);
  rig.tick();
  CHECK(rig.client.sent_v_mps() == Approx(0.4));
  CHECK(rig.client.sent_w_radps() == Approx(30.0 * std::numbers::pi / 180.0));
  rig.client.set_velocity(-5.0, -3.0, rig.now);
  rig.tick();
  CHECK(rig.client.sent_v_mps() == Approx(-0.4));
  REQUIRE(rig.run_until([&] {
    rig.client.set_velocity(0.4, 0.0, rig.now);
    return rig.emu.telemetry().v_mmps >= 400.0;
  }, 5000));
  rig.run_ms(500);
  CHECK(rig.client.robot().v_mps == Approx(0.4).margin(0.001));
  CHECK(rig.client.robot().left_mps == Approx(0.4).margin(0.001));
}

TEST_CASE("p3dx hil: bad parameters are refused with the key named", "[hil][p3dx]") {
  arcos::ArcosClient c;
  arcos::ArcosParams p;
  std::string err;
  p.pulse_period_ms = 900;
  CHECK(c.configure(p, &err) == arcos::ArcosStatus::kBadParams);
  CHECK(err.find("pulse_period_ms") != std::string::npos);
  p = {};
  p.subclass = "box";
  CHECK(c.configure(p, &err) == arcos::ArcosStatus::kBadParams);
  CHECK(err.find("subclass") != std::string::npos);
  p = {};
  p.baud = 12345;
  CHECK(c.configure(p, &err) == arcos::ArcosStatus::kBadParams);
  CHECK(c.state() == arcos::ClientState::kUnconfigured);
  p = {};
  p.port = "/nonexistent/ttyUSB9";
  REQUIRE(c.configure(p, &err) == arcos::ArcosStatus::kOk);
  CHECK(c.activate(0, &err) == arcos::ArcosStatus::kPortError);
  CHECK(err.find("/nonexistent/ttyUSB9") != std::string::npos);
  CHECK(c.state() == arcos::ClientState::kConnecting);  // keeps trying
}

TEST_CASE("p3dx hil: the client's active cycle does not allocate", "[hil][p3dx]") {
  Rig rig({}, client_params());
  REQUIRE(rig.connect());
  rig.run_ms(500);  // past the CONFIGpac (decoded into strings once)
  std::uint64_t allocs = 0;
  for (int i = 0; i < 300; ++i) {
    rig.now += 10 * kMs;
    if (rig.server.pump(rig.now) > 0) wait_readable(rig.client.port_fd(), 100);
    splam::rt::AllocationScope scope;
    rig.client.set_velocity(0.2, 0.1, rig.now);
    rig.client.step(rig.now);
    allocs += scope.count();
    wait_readable(rig.server.master_fd(), 2);
  }
  CHECK(rig.client.stats().sips >= 30);
  CHECK(rig.client.state() == arcos::ClientState::kActive);
  CHECK(allocs == 0);
}

TEST_CASE("p3dx hil: real-time runner on a thread, truth read concurrently", "[hil][p3dx]") {
  hil::World world = hil::World::load_string(hil::test::kHall30m, "hall");
  P3dxEmulator emu(world, {});
  P3dxPtyServer server(emu);
  std::string err;
  REQUIRE(server.open(&err));
  splam::rt::MonotonicClock clock;
  P3dxRealtimeRunner runner(server, clock);
  runner.start();
  arcos::ArcosClient c;
  arcos::ArcosParams p = client_params();
  p.port = server.slave_path();
  p.link_loss_ms = 500;  // wall-clock: the widest allowed margin
  REQUIRE(c.configure(p, &err) == arcos::ArcosStatus::kOk);
  REQUIRE(c.activate(clock.now_ns(), &err) == arcos::ArcosStatus::kOk);
  const TimeNs t0 = clock.now_ns();
  while (c.state() != arcos::ClientState::kActive && clock.now_ns() - t0 < 10'000 * kMs) {
    c.step(clock.now_ns());
    std::this_thread::sleep_for(std::chrono::milliseconds(5));
  }
  REQUIRE(c.state() == arcos::ClientState::kActive);
  const TimeNs t1 = clock.now_ns();
  double max_x = 0.0;
  while (clock.now_ns() - t1 < 1500 * kMs) {
    c.set_velocity(0.3, 0.0, clock.now_ns());
    c.step(clock.now_ns());
    max_x = std::max(max_x, emu.true_pose().x_m);
    std::this_thread::sleep_for(std::chrono::milliseconds(10));
  }
  CHECK(c.deactivate(clock.now_ns()) == arcos::ArcosStatus::kOk);
  runner.stop();
  CHECK(max_x > hil::test::kHallStart.x_m + 0.05);
  CHECK(c.robot().odom.x_m > 0.05);
}

TEST_CASE("p3dx hil: autobaud finds a robot at 38400, HOSTBAUD switches a 9600 one", "[hil][p3dx]") {
  {
    // A robot that listens at 38400 only: without autobaud no connection, with it one.
    P3dxParams ep;
    ep.host_baud = 38400;
    arcos::ArcosParams cp = client_params();
    cp.sync_reply_timeout_ms = 100;
    Rig plain(ep, cp);
    CHECK_FALSE(plain.connect());
    cp.autobaud = true;
    Rig rig(ep, cp);
    REQUIRE(rig.connect());
    CHECK(rig.client.baud() == 38400);
  }
  {
    P3dxParams ep;  // 9600 at power-up
    arcos::ArcosParams cp = client_params();
    cp.autobaud = true;
    cp.switch_to_baud = 38400;
    Rig rig(ep, cp);
    REQUIRE(rig.connect());
    rig.run_ms(1000);
    CHECK(rig.emu.host_baud() == 38400);
    CHECK(rig.client.baud() == 38400);
    CHECK(rig.client.state() == arcos::ClientState::kActive);
    CHECK(rig.client.stats().link_losses == 0);
    const std::uint64_t sips = rig.client.stats().sips;
    rig.run_ms(500);
    CHECK(rig.client.stats().sips >= sips + 4);  // SIPs keep coming at the new rate
  }
}

TEST_CASE("p3dx hil: real time, the robot goes silent and comes back: reconnects (no handshake livelock)", "[hil][p3dx]") {
  // Regression: after a silent link the client's SYNC0 retries and the robot's stale SIPs were
  // answered out of phase forever. Real time on purpose (the in-flight bytes matter).
  hil::World world = hil::World::load_string(hil::test::kHall30m, "hall");
  P3dxEmulator emu(world, {});
  P3dxPtyServer server(emu);
  std::string err;
  REQUIRE(server.open(&err));
  splam::rt::MonotonicClock clock;
  P3dxRealtimeRunner runner(server, clock);
  arcos::ArcosClient c;
  arcos::ArcosParams p = client_params();
  p.port = server.slave_path();
  REQUIRE(c.configure(p, &err) == arcos::ArcosStatus::kOk);
  runner.start();
  REQUIRE(c.activate(clock.now_ns(), &err) == arcos::ArcosStatus::kOk);
  auto wait_for = [&](arcos::ClientState s, TimeNs timeout_ms) {
    const TimeNs t0 = clock.now_ns();
    while (c.state() != s && clock.now_ns() - t0 < timeout_ms * kMs) {
      c.step(clock.now_ns());
      std::this_thread::sleep_for(std::chrono::milliseconds(10));
    }
    return c.state() == s;
  };
  REQUIRE(wait_for(arcos::ClientState::kActive, 10'000));
  for (int round = 0; round < 2; ++round) {
    runner.stop();  // silent, the port stays
    REQUIRE(wait_for(arcos::ClientState::kLinkLost, 5000));
    wait_for(arcos::ClientState::kActive, 400);  // the client retries into the silence
    runner.start();
    REQUIRE(wait_for(arcos::ClientState::kActive, 5000));
  }
  CHECK(c.stats().reconnects == 2);
  CHECK(c.stats().handshake_restarts < 40);
  runner.stop();
}

TEST_CASE("p3dx hil: the client sets the robot's ramps, so a stop is as short as the controller plans", "[hil][p3dx]") {
  arcos::ArcosParams cp = client_params();
  cp.decel_mmps2 = 800.0;
  cp.accel_mmps2 = 300.0;
  Rig rig({}, cp);
  REQUIRE(rig.connect());
  CHECK(rig.emu.params().decel_mmps2 == Approx(800.0));
  CHECK(rig.emu.params().accel_mmps2 == Approx(300.0));
  REQUIRE(rig.run_until([&] {
    rig.client.set_velocity(0.5, 0.0, rig.now);
    return rig.emu.telemetry().v_mmps >= 499.0;
  }, 5000));
  const TimeNs t_stop = rig.now;
  REQUIRE(rig.run_until([&] {
    rig.client.set_velocity(0.0, 0.0, rig.now);
    return std::abs(rig.emu.telemetry().v_mmps) < 1.0;
  }, 5000));
  // 0.5 m/s at 0.8 m/s^2: 0.625 s, plus a tick and the line (the firmware's 0.3 m/s^2: 1.67 s).
  CHECK(static_cast<double>(rig.now - t_stop) * 1e-9 < 0.8);
}

TEST_CASE("p3dx hil: a session's ENABLE is confirmed by its SIPs, sent again in its first second, never later",
          "[hil][p3dx]") {
  Rig rig({}, client_params());
  REQUIRE(rig.run_until([&] { return rig.client.state() == arcos::ClientState::kActive; }, 3000));
  SECTION("motors off at the session's start (its ENABLE lost on a noisy line): enabled again") {
    rig.emu.press_motors_button();
    REQUIRE(rig.run_until([&] { return !rig.client.robot().motors_enabled; }, 300));
    CHECK(rig.run_until([&] { return rig.client.robot().motors_enabled; }, 800));
    CHECK(rig.client.stats().enable_retries >= 1);
  }
  SECTION("motors off later (the robot's own button): left off") {
    rig.run_ms(1200);
    REQUIRE(rig.client.robot().motors_enabled);
    rig.emu.press_motors_button();
    rig.run_ms(1500);
    CHECK_FALSE(rig.client.robot().motors_enabled);
    CHECK(rig.client.stats().enable_retries == 0);
  }
}
