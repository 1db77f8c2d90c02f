#pragma once
// Finding Hokuyo URG sensors on USB: libusb lists devices by VID:PID 15d1:0000, sysfs maps each
// to its /dev/ttyACM* node (cdc_acm), and SCIP VV identifies the unit by its serial number (the
// USB serial string may be missing or "0"). The sysfs and /dev roots are parameters so tests use
// a fake tree in a temporary folder.
#include <cstdint>
#include <filesystem>
#include <memory>
#include <string>
#include <vector>

namespace splam::drivers::usb {

inline constexpr std::uint16_t kHokuyoVid = 0x15d1;
inline constexpr std::uint16_t kHokuyoPid = 0x0000;

struct UsbSerialDevice {
  std::string sysfs_name;   // e.g. "1-1.2" (the USB device folder)
  std::string tty_name;     // e.g. "ttyACM0"; empty if no tty is bound (driver not loaded)
  std::string node;         // dev_root / tty_name, e.g. "/dev/ttyACM0"
  std::uint16_t vid = 0, pid = 0;
  int busnum = -1, devnum = -1;
  std::string manufacturer, product, usb_serial;  // as the device reports them (may be empty)
  bool operator==(const UsbSerialDevice&) const = default;
};

struct DiscoveryRoots {
  std::filesystem::path sysfs_usb_devices = "/sys/bus/usb/devices";
  std::filesystem::path dev = "/dev";
};

/// Every USB device under roots.sysfs_usb_devices with this VID:PID, with its tty node, sorted by
/// sysfs name. Unreadable entries are skipped. No libusb: works wherever sysfs does.
std::vector<UsbSerialDevice> find_sysfs(std::uint16_t vid, std::uint16_t pid, const DiscoveryRoots& roots = {});

/// The same, listed by libusb and mapped to ttys through sysfs (bus and device numbers). When
/// libusb cannot be initialised (no usbfs in a container, say) falls back to find_sysfs.
/// *used_libusb tells which path answered.
std::vector<UsbSerialDevice> find_devices(std::uint16_t vid, std::uint16_t pid, const DiscoveryRoots& roots = {},
                                          bool* used_libusb = nullptr);

/// What VV says about the sensor on a node.
struct UrgIdentity {
  std::string node, vendor, product, firmware, protocol, serial;
};
/// Opens node, stops any stream (QT), switches to SCIP 2.0 and asks VV. False + message on failure.
bool identify_urg(const std::string& node, UrgIdentity* out, std::string* error, int timeout_ms = 1000);

/// Hot-plug: notices Hokuyo sensors arriving and leaving. Uses libusb hot-plug callbacks where the
/// platform supports them (events wake poll() early), otherwise polls sysfs every call.
class HotplugMonitor {
 public:
  struct Event {
    bool arrived = false;  // false: left
    UsbSerialDevice device;
  };

  /// use_libusb false forces polling (tests with a fake sysfs tree).
  HotplugMonitor(std::uint16_t vid, std::uint16_t pid, DiscoveryRoots roots = {}, bool use_libusb = true);
  ~HotplugMonitor();
  HotplugMonitor(const HotplugMonitor&) = delete;
  HotplugMonitor& operator=(const HotplugMonitor&) = delete;

  /// Waits up to timeout_ms for a change (libusb) or just rescans (polling); appends what arrived
  /// or left since the last call. The first call reports every device present as arrived.
  void poll(int timeout_ms, std::vector<Event>* events);
  bool using_libusb_hotplug() const;
  const std::vector<UsbSerialDevice>& present() const { return present_; }

 private:
  struct Impl;
  std::uint16_t vid_, pid_;
  DiscoveryRoots roots_;
  std::unique_ptr<Impl> impl_;
  std::vector<UsbSerialDevice> present_;
  bool first_ = true;
};

}  // namespace splam::drivers::usb
