// SerialPort and PtyPair over real pseudo-terminals.
#include <unistd.h>

#include <array>
#include <catch2/catch.hpp>
#include <chrono>
#include <cstdint>
#include <filesystem>
#include <memory>
#include <string>
#include <thread>
#include <vector>

#include "drivers/serial/pty.hpp"
#include "drivers/serial/serial_port.hpp"
#include "rt/clock.hpp"

using splam::drivers::IoStatus;
using splam::drivers::PtyPair;
using splam::drivers::SerialPort;

namespace {

std::span<const std::uint8_t> bytes_of(const std::string& s) {
  return {reinterpret_cast<const std::uint8_t*>(s.data()), s.size()};
}

// Reads from the master until n bytes have arrived or ~2 s passed.
std::string read_master_n(PtyPair& pty, std::size_t n) {
  std::string got;
  std::array<std::uint8_t, 256> buf{};
  for (int i = 0; i < 200 && got.size() < n; ++i) {
    auto r = pty.read_master(buf, 10);
    if (r.status == IoStatus::kOk) got.append(reinterpret_cast<char*>(buf.data()), r.bytes);
  }
  return got;
}

std::string read_port_n(SerialPort& port, std::size_t n) {
  std::string got;
  std::array<std::uint8_t, 256> buf{};
  for (int i = 0; i < 200 && got.size() < n; ++i) {
    auto r = port.read_some(buf, 10);
    if (r.status == IoStatus::kOk) got.append(reinterpret_cast<char*>(buf.data()), r.bytes);
  }
  return got;
}

std::string temp_link(const char* tag) {
  return (std::filesystem::temp_directory_path() /
          ("splam-test-" + std::string(tag) + "-" + std::to_string(::getpid())))
      .string();
}

}  // namespace

TEST_CASE("serial: bytes both ways over a pty, binary-clean", "[drivers][serial]") {
  PtyPair pty;
  std::string err;
  REQUIRE(pty.open(&err));
  SerialPort port;
  REQUIRE(port.open(pty.slave_path(), 115200, &err));
  CHECK(port.is_open());
  CHECK(port.path() == pty.slave_path());
  CHECK(pty.slave_baud() == 115200);

  // Every byte value, including CR, LF, XON/XOFF and NUL, must pass untranslated both ways.
  std::vector<std::uint8_t> all(256);
  for (int i = 0; i < 256; ++i) all[i] = static_cast<std::uint8_t>(i);
  auto w = port.write_all(all, 1000);
  REQUIRE(w.status == IoStatus::kOk);
  REQUIRE(w.bytes == 256);
  std::string got = read_master_n(pty, 256);
  REQUIRE(got.size() == 256);
  for (int i = 0; i < 256; ++i) CHECK(static_cast<std::uint8_t>(got[i]) == i);

  auto wm = pty.write_master(all, 1000);
  REQUIRE(wm.status == IoStatus::kOk);
  std::string back = read_port_n(port, 256);
  REQUIRE(back.size() == 256);
  for (int i = 0; i < 256; ++i) CHECK(static_cast<std::uint8_t>(back[i]) == i);
}

TEST_CASE("serial: partial reads return what is there and keep the rest", "[drivers][serial]") {
  PtyPair pty;
  std::string err;
  REQUIRE(pty.open(&err));
  SerialPort port;
  REQUIRE(port.open(pty.slave_path(), 9600, &err));
  REQUIRE(pty.write_master(bytes_of("0123456789"), 1000).status == IoStatus::kOk);
  std::array<std::uint8_t, 4> small{};
  std::string got;
  while (got.size() < 10) {
    auto r = port.read_some(small, 500);
    REQUIRE(r.status == IoStatus::kOk);
    REQUIRE(r.bytes <= 4);
    got.append(reinterpret_cast<char*>(small.data()), r.bytes);
  }
  CHECK(got == "0123456789");
  // Nothing left: the next read times out.
  CHECK(port.read_some(small, 0).status == IoStatus::kTimeout);
}

TEST_CASE("serial: a read with nothing to read times out after about the timeout",
          "[drivers][serial]") {
  PtyPair pty;
  std::string err;
  REQUIRE(pty.open(&err));
  SerialPort port;
  REQUIRE(port.open(pty.slave_path(), 57600, &err));
  std::array<std::uint8_t, 16> buf{};
  const auto t0 = splam::rt::monotonic_now_ns();
  auto r = port.read_some(buf, 50);
  const auto dt_ms = (splam::rt::monotonic_now_ns() - t0) / splam::rt::kNsPerMs;
  CHECK(r.status == IoStatus::kTimeout);
  CHECK(r.bytes == 0);
  CHECK(dt_ms >= 49);
  CHECK(dt_ms < 2000);  // wide margin: loaded CI
  // The master side times out the same way.
  CHECK(pty.read_master(buf, 0).status == IoStatus::kTimeout);
}

TEST_CASE("serial: a read waiting in poll wakes when data arrives", "[drivers][serial]") {
  PtyPair pty;
  std::string err;
  REQUIRE(pty.open(&err));
  SerialPort port;
  REQUIRE(port.open(pty.slave_path(), 115200, &err));
  std::thread device([&] {
    std::this_thread::sleep_for(std::chrono::milliseconds(20));
    pty.write_master(bytes_of("x"), 1000);
  });
  std::array<std::uint8_t, 16> buf{};
  auto r = port.read_some(buf, 5000);
  device.join();
  REQUIRE(r.status == IoStatus::kOk);
  CHECK(r.bytes == 1);
  CHECK(buf[0] == 'x');
}

TEST_CASE("serial: writes larger than the pty buffer complete once the device reads",
          "[drivers][serial]") {
  PtyPair pty;
  std::string err;
  REQUIRE(pty.open(&err));
  SerialPort port;
  REQUIRE(port.open(pty.slave_path(), 115200, &err));
  // Far more than the kernel's pty buffering, so write() goes partial and hits EAGAIN.
  std::vector<std::uint8_t> big(1 << 20);
  for (std::size_t i = 0; i < big.size(); ++i) big[i] = static_cast<std::uint8_t>(i * 7 + 3);
  // Nobody reading: the write times out having written only part.
  auto stuck = port.write_all(big, 50);
  CHECK(stuck.status == IoStatus::kTimeout);
  CHECK(stuck.bytes > 0);
  CHECK(stuck.bytes < big.size());
  const std::size_t first = stuck.bytes;

  std::vector<std::uint8_t> got;
  std::thread device([&] {
    std::array<std::uint8_t, 4096> buf{};
    while (got.size() < big.size()) {
      auto r = pty.read_master(buf, 2000);
      if (r.status != IoStatus::kOk) break;
      got.insert(got.end(), buf.begin(), buf.begin() + static_cast<long>(r.bytes));
    }
  });
  auto rest = port.write_all(std::span(big).subspan(first), 20000);
  device.join();
  CHECK(rest.status == IoStatus::kOk);
  CHECK(rest.bytes == big.size() - first);
  REQUIRE(got.size() == big.size());
  CHECK(got == big);
}

TEST_CASE("serial: the device vanishing reads and writes as disconnected", "[drivers][serial]") {
  PtyPair pty;
  std::string err;
  REQUIRE(pty.open(&err));
  SerialPort port;
  REQUIRE(port.open(pty.slave_path(), 115200, &err));
  REQUIRE(pty.write_master(bytes_of("last"), 1000).status == IoStatus::kOk);
  std::string got = read_port_n(port, 4);
  CHECK(got == "last");
  pty.close();
  std::array<std::uint8_t, 16> buf{};
  auto r = port.read_some(buf, 1000);
  CHECK(r.status == IoStatus::kDisconnected);
  CHECK(r.bytes == 0);
  auto w = port.write_all(bytes_of("hello"), 1000);
  CHECK(w.status == IoStatus::kDisconnected);
}

TEST_CASE("serial: a client wait in poll wakes as disconnected when the device goes",
          "[drivers][serial]") {
  PtyPair pty;
  std::string err;
  REQUIRE(pty.open(&err));
  SerialPort port;
  REQUIRE(port.open(pty.slave_path(), 115200, &err));
  std::thread device([&] {
    std::this_thread::sleep_for(std::chrono::milliseconds(20));
    pty.close();
  });
  std::array<std::uint8_t, 16> buf{};
  auto r = port.read_some(buf, 5000);
  device.join();
  CHECK(r.status == IoStatus::kDisconnected);
}

TEST_CASE("serial: the master does not see a hang-up while no client is open",
          "[drivers][serial]") {
  PtyPair pty;
  std::string err;
  REQUIRE(pty.open(&err));
  {
    SerialPort port;
    REQUIRE(port.open(pty.slave_path(), 115200, &err));
    REQUIRE(port.write_all(bytes_of("a"), 1000).status == IoStatus::kOk);
    CHECK(read_master_n(pty, 1) == "a");
  }  // client closed
  std::array<std::uint8_t, 16> buf{};
  CHECK(pty.read_master(buf, 20).status == IoStatus::kTimeout);
  // A new client works on the same pty.
  SerialPort again;
  REQUIRE(again.open(pty.slave_path(), 115200, &err));
  REQUIRE(again.write_all(bytes_of("b"), 1000).status == IoStatus::kOk);
  CHECK(read_master_n(pty, 1) == "b");
}

TEST_CASE("serial: a second open of the same device is refused by flock", "[drivers][serial]") {
  PtyPair pty;
  std::string err;
  REQUIRE(pty.open(&err));
  const std::string link = temp_link("flock");
  REQUIRE(pty.link_to(link, &err));
  SerialPort first;
  REQUIRE(first.open(pty.slave_path(), 115200, &err));
  SerialPort second;
  // Through the symlink too: the lock is on the device, not on the name.
  CHECK_FALSE(second.open(link, 115200, &err));
  CHECK(err.find(link) != std::string::npos);
  CHECK(err.find("locked") != std::string::npos);
  CHECK_FALSE(second.is_open());
  first.close();
  CHECK(second.open(link, 115200, &err));
  std::filesystem::remove(link);
}

TEST_CASE("serial: open errors name the path and the reason", "[drivers][serial]") {
  SerialPort port;
  std::string err;
  CHECK_FALSE(port.open("/nonexistent/ttyUSB9", 115200, &err));
  CHECK(err.find("/nonexistent/ttyUSB9") != std::string::npos);
  CHECK(err.find("no such device") != std::string::npos);

  // A regular file is not a tty.
  const std::string file = temp_link("notatty");
  { FILE* f = std::fopen(file.c_str(), "w"); REQUIRE(f); std::fclose(f); }
  CHECK_FALSE(port.open(file, 115200, &err));
  CHECK(err.find(file) != std::string::npos);
  CHECK(err.find("not a tty") != std::string::npos);
  std::filesystem::remove(file);

  PtyPair pty;
  REQUIRE(pty.open(&err));
  CHECK_FALSE(port.open(pty.slave_path(), 12345, &err));
  CHECK(err.find("12345") != std::string::npos);
  CHECK_FALSE(port.is_open());
}

TEST_CASE("serial: set_baud changes the line speed the device sees", "[drivers][serial]") {
  PtyPair pty;
  std::string err;
  REQUIRE(pty.open(&err));
  SerialPort port;
  REQUIRE(port.open(pty.slave_path(), 9600, &err));
  CHECK(pty.slave_baud() == 9600);
  REQUIRE(port.set_baud(115200));
  CHECK(port.baud() == 115200);
  CHECK(pty.slave_baud() == 115200);
  REQUIRE(port.set_baud(500000));
  CHECK(pty.slave_baud() == 500000);
  CHECK_FALSE(port.set_baud(777));
  CHECK(port.baud() == 500000);
}

TEST_CASE("serial: flush_input discards stale bytes", "[drivers][serial]") {
  PtyPair pty;
  std::string err;
  REQUIRE(pty.open(&err));
  SerialPort port;
  REQUIRE(port.open(pty.slave_path(), 115200, &err));
  REQUIRE(pty.write_master(bytes_of("stale"), 1000).status == IoStatus::kOk);
  std::this_thread::sleep_for(std::chrono::milliseconds(20));  // let the pty deliver
  port.flush_input();
  std::array<std::uint8_t, 16> buf{};
  CHECK(port.read_some(buf, 20).status == IoStatus::kTimeout);
  REQUIRE(pty.write_master(bytes_of("new"), 1000).status == IoStatus::kOk);
  CHECK(read_port_n(port, 3) == "new");
}

TEST_CASE("serial: reopen after the device came back on a new pty behind the same link",
          "[drivers][serial]") {
  const std::string link = temp_link("reopen");
  std::string err;
  auto pty = std::make_unique<PtyPair>();
  REQUIRE(pty->open(&err));
  REQUIRE(pty->link_to(link, &err));
  SerialPort port;
  REQUIRE(port.open(link, 115200, &err));
  REQUIRE(port.write_all(bytes_of("one"), 1000).status == IoStatus::kOk);
  CHECK(read_master_n(*pty, 3) == "one");

  pty->close();  // unplugged
  std::array<std::uint8_t, 16> buf{};
  CHECK(port.read_some(buf, 1000).status == IoStatus::kDisconnected);

  // While the link dangles, reopen fails cleanly.
  CHECK_FALSE(port.reopen(&err));
  CHECK(err.find(link) != std::string::npos);

  auto pty2 = std::make_unique<PtyPair>();  // plugged back: a different /dev/pts/N
  REQUIRE(pty2->open(&err));
  REQUIRE(pty2->link_to(link, &err));
  REQUIRE(port.reopen(&err));
  CHECK(port.path() == link);
  REQUIRE(port.write_all(bytes_of("two"), 1000).status == IoStatus::kOk);
  CHECK(read_master_n(*pty2, 3) == "two");
  REQUIRE(pty2->write_master(bytes_of("ack"), 1000).status == IoStatus::kOk);
  CHECK(read_port_n(port, 3) == "ack");
  std::filesystem::remove(link);
}

TEST_CASE("serial: link_to creates the link's folder and replaces an old link", "[drivers][serial]") {
  const std::filesystem::path dir = temp_link("linkdir");
  std::filesystem::remove_all(dir);
  const std::string link = (dir / "sub" / "p3dx").string();
  std::string err;
  PtyPair a, b;
  REQUIRE(a.open(&err));
  REQUIRE(b.open(&err));
  REQUIRE(a.link_to(link, &err));
  CHECK(std::filesystem::read_symlink(link) == a.slave_path());
  REQUIRE(b.link_to(link, &err));
  CHECK(std::filesystem::read_symlink(link) == b.slave_path());
  std::filesystem::remove_all(dir);
  PtyPair closed;
  CHECK_FALSE(closed.link_to(link, &err));
  CHECK(err.find("before open") != std::string::npos);
}
