#include <catch2/catch.hpp>

#include <unistd.h>

#include <cstdio>
#include <filesystem>
#include <fstream>
#include <string>

#include "drivers/usb/usb_discovery.hpp"
#include "hil_mocks/urg04lx/urg_pty_server.hpp"
#include "tests/support/shared_data.hpp"

using namespace splam::drivers::usb;
namespace fs = std::filesystem;

namespace {

// A temporary folder laid out like /sys/bus/usb/devices.
struct FakeSysfs {
  fs::path root;
  FakeSysfs() {
    root = fs::temp_directory_path() / ("splam-sysfs-" + std::to_string(::getpid()) + "-" + std::to_string(n()++));
    fs::create_directories(root / "usb" / "devices");
    fs::create_directories(root / "dev");
  }
  ~FakeSysfs() {
    std::error_code ec;
    fs::remove_all(root, ec);
  }
  static int& n() {
    static int k = 0;
    return k;
  }
  DiscoveryRoots roots() const { return {root / "usb" / "devices", root / "dev"}; }
  static void put(const fs::path& p, const std::string& s) {
    fs::create_directories(p.parent_path());
    std::ofstream(p) << s << "\n";
  }
  // A USB device; tty_layout 0: <dev>/<dev>:1.0/tty/ttyACMn, 1: <dev>/<dev>:1.0/ttyACMn (old),
  // 2: interface as a sibling in the devices folder, -1: no tty bound.
  fs::path add(const std::string& name, const std::string& vid, const std::string& pid, int bus, int dev,
               const std::string& tty, int tty_layout, const std::string& serial = "") {
    const fs::path d = root / "usb" / "devices" / name;
    put(d / "idVendor", vid);
    put(d / "idProduct", pid);
    put(d / "busnum", std::to_string(bus));
    put(d / "devnum", std::to_string(dev));
    put(d / "manufacturer", "Hokuyo Data Flex for USB");
    put(d / "product", "URG-Series USB Driver");
    if (!serial.empty()) put(d / "serial", serial);
    const std::string iface = name + ":1.0";
    if (tty_layout == 0) fs::create_directories(d / iface / "tty" / tty);
    if (tty_layout == 1) fs::create_directories(d / iface / tty);
    if (tty_layout == 2) fs::create_directories(root / "usb" / "devices" / iface / "tty" / tty);
    return d;
  }
};

}  // namespace

TEST_CASE("sysfs discovery finds Hokuyo sensors and their ttyACM nodes", "[drivers]") {
  FakeSysfs fake;
  fake.add("usb1", "1d6b", "0002", 1, 1, "", -1);      // root hub
  fake.add("1-1", "046d", "c52b", 1, 2, "ttyACM9", 0);  // a CDC device that is not a Hokuyo
  fake.add("1-2", "15d1", "0000", 1, 3, "ttyACM0", 0);
  fake.add("1-3.1", "15d1", "0000", 1, 5, "ttyACM1", 1, "0");
  fake.add("2-1", "15d1", "0000", 2, 2, "ttyACM2", 2);
  fake.add("2-2", "15d1", "0000", 2, 3, "", -1);  // cdc_acm not bound yet
  const auto found = find_sysfs(kHokuyoVid, kHokuyoPid, fake.roots());
  REQUIRE(found.size() == 4u);
  CHECK(found[0].sysfs_name == "1-2");
  CHECK(found[0].node == (fake.root / "dev" / "ttyACM0").string());
  CHECK(found[0].busnum == 1);
  CHECK(found[0].devnum == 3);
  CHECK(found[0].product == "URG-Series USB Driver");
  CHECK(found[0].usb_serial.empty());
  CHECK(found[1].tty_name == "ttyACM1");
  CHECK(found[1].usb_serial == "0");
  CHECK(found[2].tty_name == "ttyACM2");
  CHECK(found[3].tty_name.empty());
  CHECK(found[3].node.empty());
  CHECK(find_sysfs(0x046d, 0xc52b, fake.roots()).at(0).tty_name == "ttyACM9");
  CHECK(find_sysfs(kHokuyoVid, kHokuyoPid, {fake.root / "nope", fake.root / "dev"}).empty());
}

TEST_CASE("hot-plug by polling reports arrivals and departures", "[drivers]") {
  FakeSysfs fake;
  HotplugMonitor mon(kHokuyoVid, kHokuyoPid, fake.roots(), false);
  CHECK_FALSE(mon.using_libusb_hotplug());
  std::vector<HotplugMonitor::Event> ev;
  mon.poll(0, &ev);
  CHECK(ev.empty());
  const auto dev = fake.add("1-4", "15d1", "0000", 1, 7, "ttyACM3", 0);
  mon.poll(0, &ev);
  REQUIRE(ev.size() == 1u);
  CHECK(ev[0].arrived);
  CHECK(ev[0].device.tty_name == "ttyACM3");
  ev.clear();
  mon.poll(0, &ev);
  CHECK(ev.empty());
  fs::remove_all(dev);
  mon.poll(0, &ev);
  REQUIRE(ev.size() == 1u);
  CHECK_FALSE(ev[0].arrived);
  CHECK(ev[0].device.sysfs_name == "1-4");
  CHECK(mon.present().empty());
}

TEST_CASE("libusb discovery runs and agrees with sysfs on this machine", "[drivers]") {
  bool used = false;
  const auto a = find_devices(kHokuyoVid, kHokuyoPid, {}, &used);
  const auto b = find_sysfs(kHokuyoVid, kHokuyoPid, {});
  CHECK(a.size() == b.size());  // normally 0 and 0 on a build machine
}

TEST_CASE("VV identification of the emulated sensor, and splam-devices", "[drivers]") {
  splam::rt::MonotonicClock clock;
  splam::hil::UrgEmulatorConfig cfg;
  cfg.serial = "H1234567";
  splam::hil::UrgEmulator emu(cfg, nullptr, nullptr, clock.now_ns());
  splam::hil::UrgPtyServer server(emu);
  std::string err;
  REQUIRE(server.open(&err));
  splam::hil::UrgRealtimeRunner runner(server, clock);
  runner.start();
  UrgIdentity id;
  REQUIRE(identify_urg(server.slave_path(), &id, &err));
  CHECK(id.serial == "H1234567");
  CHECK(id.product == "SOKUIKI Sensor URG-04LX");
  CHECK(id.firmware == "3.1.00(18/Jan./2007)");
  CHECK(id.protocol == "SCIP 2.0");
  CHECK_FALSE(identify_urg("/nonexistent/ttyACM0", &id, &err));
  CHECK(err.find("/nonexistent/ttyACM0") != std::string::npos);

  const fs::path exe = splam::test::binary_dir() / "bin" / "splam-devices";
  if (!fs::exists(exe)) return;  // built with the executables only
  auto run = [](const std::string& cmd, int* rc) {
    std::string out;
    FILE* p = ::popen(cmd.c_str(), "r");
    char buf[512];
    while (p && std::fgets(buf, sizeof buf, p)) out += buf;
    *rc = p ? ::pclose(p) : -1;
    return out;
  };
  int rc = -1;
  const std::string probed = run(exe.string() + " --probe " + server.slave_path(), &rc);
  CHECK(rc == 0);
  CHECK(probed.find("serial=H1234567") != std::string::npos);
  CHECK(probed.find("firmware=3.1.00") != std::string::npos);
  const std::string serial = run(exe.string() + " --serial-only --probe " + server.slave_path(), &rc);
  CHECK(rc == 0);
  CHECK(serial == "H1234567\n");
  FakeSysfs fake;
  const std::string none = run(exe.string() + " --no-libusb --sysfs " + (fake.root / "usb" / "devices").string(), &rc);
  CHECK(rc == 0);
  CHECK(none.find("no Hokuyo URG attached") != std::string::npos);
  runner.stop();
}
