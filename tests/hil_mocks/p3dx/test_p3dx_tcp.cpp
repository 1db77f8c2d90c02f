// The emulator's optional TCP wire (as MobileSim's 8101): the handshake and SIPs over a socket,
// and a second client served after the first one left (MobileSim's "port unavailable" problem).
#include <catch2/catch.hpp>

#include <arpa/inet.h>
#include <netinet/in.h>
#include <poll.h>
#include <sys/socket.h>
#include <unistd.h>

#include <cmath>
#include <filesystem>
#include <vector>

#include "drivers/arcos/arcos_client.hpp"

#include "drivers/arcos/arcos_codec.hpp"
#include "hil_mocks/p3dx/p3dx_pty_server.hpp"
#include "hil_world_fixtures.hpp"

using namespace splam;
using namespace splam::hil::p3dx;
namespace arcos = splam::drivers::arcos;

namespace {

int connect_tcp(int port) {
  const int fd = ::socket(AF_INET, SOCK_STREAM, 0);
  sockaddr_in a{};
  a.sin_family = AF_INET;
  a.sin_addr.s_addr = htonl(INADDR_LOOPBACK);
  a.sin_port = htons(static_cast<std::uint16_t>(port));
  if (::connect(fd, reinterpret_cast<sockaddr*>(&a), sizeof a) != 0) {
    ::close(fd);
    return -1;
  }
  return fd;
}

void send_cmd(int fd, arcos::Cmd c, int arg = -99999) {
  arcos::Frame f;
  if (arg == -99999) arcos::encode(c, f); else arcos::encode_int(c, arg, f);
  REQUIRE(::send(fd, f.bytes.data(), f.size, 0) == static_cast<ssize_t>(f.size));
}

// Pumps the server on simulated time and collects the packet types received on fd.
std::vector<std::uint8_t> pump_and_read(P3dxPtyServer& server, int fd, TimeNs& now, int ticks) {
  std::vector<std::uint8_t> types;
  arcos::PacketParser parser;
  arcos::Packet p;
  for (int i = 0; i < ticks; ++i) {
    pollfd in{fd, POLLIN, 0};
    ::poll(&in, 1, 2);  // let the client's bytes arrive
    now += 10'000'000;
    server.pump(now);
    std::uint8_t buf[1024];
    pollfd pf{fd, POLLIN, 0};
    while (::poll(&pf, 1, 5) > 0) {
      const ssize_t n = ::recv(fd, buf, sizeof buf, 0);
      if (n <= 0) break;
      std::span<const std::uint8_t> s(buf, static_cast<std::size_t>(n));
      for (;;) {
        bool got = false;
        s = s.subspan(parser.feed(s, p, got));
        if (got) types.push_back(p.type);
        if (!got && s.empty()) break;
      }
    }
  }
  return types;
}

}  // namespace

TEST_CASE("p3dx tcp: handshake and SIPs over TCP, a second client is served after the first", "[hil][p3dx]") {
  hil::World world = hil::World::load_string(hil::test::kHall30m, "hall");
  P3dxEmulator emu(world, {});
  P3dxPtyServer server(emu);
  std::string err;
  REQUIRE(server.open(&err));
  REQUIRE(server.listen_tcp(0, &err));
  REQUIRE(server.tcp_port() > 0);
  TimeNs now = 0;
  for (int round = 0; round < 2; ++round) {
    const int fd = connect_tcp(server.tcp_port());
    REQUIRE(fd >= 0);
    pump_and_read(server, fd, now, 2);  // accepted
    send_cmd(fd, arcos::Cmd::kSync0);
    auto t = pump_and_read(server, fd, now, round == 0 ? 2 : 15);
    if (round == 1) {
      // The robot is still open from the first client: SYNC0 is a PULSE, SIPs come: CLOSE.
      REQUIRE_FALSE(t.empty());
      CHECK((t.back() == 0x32 || t.back() == 0x33));
      send_cmd(fd, arcos::Cmd::kClose);
      pump_and_read(server, fd, now, 15);  // SIPs stop
      send_cmd(fd, arcos::Cmd::kSync0);
      t = pump_and_read(server, fd, now, 2);
    }
    REQUIRE(t.size() == 1);
    CHECK(t[0] == 0);
    send_cmd(fd, arcos::Cmd::kSync1);
    send_cmd(fd, arcos::Cmd::kSync2);
    t = pump_and_read(server, fd, now, 2);
    REQUIRE(t.size() == 2);
    CHECK(t[0] == 1);
    CHECK(t[1] == 2);
    send_cmd(fd, arcos::Cmd::kOpen, 1);
    t = pump_and_read(server, fd, now, 50);
    CHECK(t.size() >= 4);
    for (std::uint8_t ty : t) CHECK((ty == 0x32 || ty == 0x33));
    ::close(fd);  // leaves without CLOSE
    pump_and_read(server, -1, now, 2);
    CHECK_FALSE(server.tcp_client_connected());
  }
}

namespace {

/// The ARCOS client drives the emulated P3DX through a fixed script over `wire` ("pty" or "tcp")
/// in lockstep; returns the client's odometry at the end.
core::Pose2 drive_script(const std::string& wire) {
  hil::World world = hil::World::load_string(hil::test::kHall30m, "hall");
  P3dxParams ep;
  ep.left_wheel_error = 0.004;
  ep.noise_m_per_sqrt_m = 0.003;
  ep.seed = 11;
  P3dxEmulator emu(world, ep);
  P3dxPtyServer server(emu);
  std::string err;
  REQUIRE(server.open(&err));
  REQUIRE(server.listen_tcp(0, &err));
  const std::string link = (std::filesystem::temp_directory_path() / ("splam-tcp-" + std::to_string(::getpid()))).string();
  REQUIRE(server.link_to(link, &err));
  arcos::ArcosClient client;
  arcos::ArcosParams cp;
  cp.port = wire == "tcp" ? "tcp:127.0.0.1:" + std::to_string(server.tcp_port()) : link;
  REQUIRE(client.configure(cp, &err) == arcos::ArcosStatus::kOk);
  TimeNs now = 0;
  REQUIRE(client.activate(now, &err) == arcos::ArcosStatus::kOk);
  auto tick = [&] {
    now += 10'000'000;
    if (server.pump(now) > 0) {
      pollfd p{client.port_fd(), POLLIN, 0};
      ::poll(&p, 1, 100);
    }
    const auto tx = client.stats().bytes_tx;
    client.step(now);
    if (client.stats().bytes_tx != tx) {
      pollfd p{wire == "tcp" ? -1 : server.master_fd(), POLLIN, 0};
      ::poll(&p, 1, wire == "tcp" ? 5 : 100);  // the socket's bytes: the next pump's poll finds them
    }
  };
  for (int i = 0; i < 400 && !(client.state() == arcos::ClientState::kActive && client.robot().motors_enabled); ++i) tick();
  REQUIRE(client.state() == arcos::ClientState::kActive);
  // 3 s ahead at 0.3 m/s, 2 s turning at 0.5 rad/s, then stop.
  for (int i = 0; i < 500; ++i) {
    const double t_s = i * 0.01;
    client.set_velocity(t_s < 3.0 ? 0.3 : 0.0, t_s >= 3.0 && t_s < 5.0 ? 0.5 : 0.0, now);
    tick();
  }
  for (int i = 0; i < 300; ++i) {
    client.set_velocity(0.0, 0.0, now);
    tick();
  }
  const auto t = emu.telemetry();
  // The client's odometry is the emulator's to the counter resolution, whichever the wire.
  CHECK(std::abs(client.robot().odom.x_m - t.odom_pose_mm.x_m * 1e-3) <= 0.0005 + 1e-9);
  CHECK(std::abs(client.robot().odom.y_m - t.odom_pose_mm.y_m * 1e-3) <= 0.0005 + 1e-9);
  client.deactivate(now);
  std::filesystem::remove(link);
  return client.robot().odom;
}

}  // namespace

TEST_CASE("p3dx tcp: the ARCOS client over tcp:HOST:PORT gives the odometry it gives over a pty", "[hil][p3dx]") {
  const core::Pose2 pty = drive_script("pty");
  const core::Pose2 tcp = drive_script("tcp");
  CHECK(std::hypot(pty.x_m, pty.y_m) > 0.8);  // it drove
  CHECK(std::abs(tcp.x_m - pty.x_m) < 0.005);
  CHECK(std::abs(tcp.y_m - pty.y_m) < 0.005);
  CHECK(std::abs(core::wrap_angle(tcp.th_rad - pty.th_rad)) < 0.01);
}
