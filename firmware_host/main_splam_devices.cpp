// splam-devices: lists the Hokuyo URG sensors attached (USB 15d1:0000): device node, model, serial
// number and firmware, the last three from SCIP VV (the USB serial string can be missing).
//   splam-devices [--probe NODE]... [--serial-only] [--sysfs DIR] [--dev DIR] [--no-libusb] [--watch SECONDS]
// --probe asks a given node directly (a pty of urg-sim, a /dev/hokuyo-* link). --serial-only prints
// just the VV serial of each probed node (the udev rule's PROGRAM).
// Exit codes (firmware_host/common/exit_codes.hpp): 0 ok, also with no device (it says so);
// 64 usage; 69 a probed node whose serial cannot be read (--serial-only); 70 internal.
#include <chrono>
#include <cstdio>
#include <cstdlib>
#include <exception>
#include <string>
#include <vector>

#include "drivers/usb/usb_discovery.hpp"
#include "firmware_host/common/exit_codes.hpp"

namespace {

using namespace splam::drivers::usb;
using splam::host::kExitDevice;
using splam::host::kExitInternal;
using splam::host::kExitOk;
using splam::host::kExitUsage;

void print_identity(const std::string& node, const UsbSerialDevice* usb) {
  UrgIdentity id;
  std::string err;
  if (identify_urg(node, &id, &err)) {
    std::printf("%s\tmodel=%s\tserial=%s\tfirmware=%s\n", node.c_str(), id.product.c_str(), id.serial.c_str(),
                id.firmware.c_str());
  } else {
    std::printf("%s\tmodel=%s\tserial=%s\tfirmware=?\t(no SCIP answer: %s)\n", node.c_str(),
                usb && !usb->product.empty() ? usb->product.c_str() : "?",
                usb && !usb->usb_serial.empty() ? usb->usb_serial.c_str() : "?", err.c_str());
  }
}

int usage(const char* why) {
  std::fprintf(stderr,
               "splam-devices: %s\nusage: splam-devices [--probe NODE]... [--serial-only] [--sysfs DIR] [--dev DIR] [--no-libusb] "
               "[--watch SECONDS]\n",
               why);
  return kExitUsage;
}

int run(int argc, char** argv) {
  DiscoveryRoots roots;
  std::vector<std::string> probes;
  bool use_libusb = true;
  bool serial_only = false;
  double watch_s = 0;
  for (int i = 1; i < argc; ++i) {
    const std::string a = argv[i];
    const bool has_value = i + 1 < argc;
    if (a == "--probe" && has_value) probes.push_back(argv[++i]);
    else if (a == "--sysfs" && has_value) roots.sysfs_usb_devices = argv[++i];
    else if (a == "--dev" && has_value) roots.dev = argv[++i];
    else if (a == "--no-libusb") use_libusb = false;
    else if (a == "--serial-only") serial_only = true;
    else if (a == "--watch" && has_value) watch_s = std::atof(argv[++i]);
    else if (a == "--help" || a == "-h") { usage("help"); return kExitOk; }
    else return usage(("unknown or incomplete argument " + a).c_str());
  }
  if (!probes.empty()) {
    int rc = kExitOk;
    for (const auto& p : probes) {
      if (!serial_only) {
        print_identity(p, nullptr);
        continue;
      }
      UrgIdentity id;
      std::string err;
      if (identify_urg(p, &id, &err) && !id.serial.empty()) {
        std::printf("%s\n", id.serial.c_str());
      } else {
        std::fprintf(stderr, "splam-devices: %s\n", err.empty() ? "no serial in VV" : err.c_str());
        rc = kExitDevice;
      }
    }
    return rc;
  }
  bool libusb_used = false;
  const auto devices = use_libusb ? find_devices(kHokuyoVid, kHokuyoPid, roots, &libusb_used)
                                  : find_sysfs(kHokuyoVid, kHokuyoPid, roots);
  if (devices.empty()) {
    std::printf("no Hokuyo URG attached (USB %04x:%04x, looked with %s)\n", kHokuyoVid, kHokuyoPid,
                libusb_used ? "libusb and sysfs" : "sysfs");
  }
  for (const auto& d : devices) {
    if (d.node.empty()) {
      std::printf("usb %s (bus %d dev %d)\tno tty bound (is cdc_acm loaded?)\n", d.sysfs_name.c_str(), d.busnum,
                  d.devnum);
      continue;
    }
    print_identity(d.node, &d);
  }
  if (watch_s > 0) {
    HotplugMonitor mon(kHokuyoVid, kHokuyoPid, roots, use_libusb);
    std::vector<HotplugMonitor::Event> ev;
    mon.poll(0, &ev);  // the devices already listed
    ev.clear();
    std::printf("watching for %.0f s (%s)\n", watch_s, mon.using_libusb_hotplug() ? "libusb hot-plug" : "polling");
    std::fflush(stdout);
    const auto end = std::chrono::steady_clock::now() + std::chrono::duration<double>(watch_s);
    while (std::chrono::steady_clock::now() < end) {
      mon.poll(500, &ev);
      for (const auto& e : ev) {
        std::printf("%s %s %s\n", e.arrived ? "arrived" : "left", e.device.sysfs_name.c_str(),
                    e.device.node.empty() ? "(no tty yet)" : e.device.node.c_str());
        if (e.arrived && !e.device.node.empty()) print_identity(e.device.node, &e.device);
      }
      std::fflush(stdout);
      ev.clear();
    }
  }
  return kExitOk;
}

}  // namespace

int main(int argc, char** argv) { return splam::host::guarded_main("splam-devices", run, argc, argv); }
