// The emulator's optional TCP wire (as MobileSim's 8101): the handshake and SIPs over a socket,
// and a second client served after the first one left (MobileSim's "port unavailable" problem).
#include <catch2/catch.hpp>

#include <arpa/inet.h>
#include <netinet/in.h>
#include <poll.h>
#include <sys/socket.h>
#include <unistd.h>

#include <vector>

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
