#include "drivers/usb/usb_discovery.hpp"

#include <libusb.h>

#include <algorithm>
#include <atomic>
#include <chrono>
#include <fstream>
#include <thread>

namespace splam::drivers::usb {

namespace fs = std::filesystem;

namespace {

std::string read_attr(const fs::path& p) {
  std::ifstream f(p);
  std::string s;
  if (!f || !std::getline(f, s)) return {};
  while (!s.empty() && (s.back() == '\r' || s.back() == ' ')) s.pop_back();
  return s;
}

bool read_hex16(const fs::path& p, std::uint16_t* v) {
  const std::string s = read_attr(p);
  if (s.empty() || s.size() > 4) return false;
  try {
    std::size_t used = 0;
    const unsigned long x = std::stoul(s, &used, 16);
    if (used != s.size()) return false;
    *v = static_cast<std::uint16_t>(x);
    return true;
  } catch (...) {
    return false;
  }
}

int read_int(const fs::path& p) {
  const std::string s = read_attr(p);
  try {
    return s.empty() ? -1 : std::stoi(s);
  } catch (...) {
    return -1;
  }
}

bool is_tty_acm(const std::string& name) { return name.rfind("ttyACM", 0) == 0 || name.rfind("ttyUSB", 0) == 0; }

// The tty of an interface folder: <if>/tty/ttyACM0 (current kernels) or <if>/ttyACM0 (older).
std::string tty_in_interface(const fs::path& iface) {
  std::error_code ec;
  std::vector<std::string> names;
  if (fs::is_directory(iface / "tty", ec)) {
    for (const auto& e : fs::directory_iterator(iface / "tty", ec))
      if (is_tty_acm(e.path().filename().string())) names.push_back(e.path().filename().string());
  }
  for (const auto& e : fs::directory_iterator(iface, ec))
    if (is_tty_acm(e.path().filename().string())) names.push_back(e.path().filename().string());
  std::sort(names.begin(), names.end());
  return names.empty() ? std::string() : names.front();
}

// Interfaces of device `name` are "<name>:<config>.<interface>", as children of the device folder
// and, in /sys/bus/usb/devices, as siblings of it.
std::string find_tty(const fs::path& root, const fs::path& dev_dir, const std::string& name) {
  std::error_code ec;
  const std::string prefix = name + ":";
  std::vector<fs::path> ifaces;
  for (const fs::path& where : {dev_dir, root}) {
    for (const auto& e : fs::directory_iterator(where, ec))
      if (e.path().filename().string().rfind(prefix, 0) == 0) ifaces.push_back(e.path());
  }
  std::sort(ifaces.begin(), ifaces.end());
  for (const auto& i : ifaces) {
    const std::string t = tty_in_interface(i);
    if (!t.empty()) return t;
  }
  return {};
}

}  // namespace

std::vector<UsbSerialDevice> find_sysfs(std::uint16_t vid, std::uint16_t pid, const DiscoveryRoots& roots) {
  std::vector<UsbSerialDevice> out;
  std::error_code ec;
  for (const auto& e : fs::directory_iterator(roots.sysfs_usb_devices, ec)) {
    const std::string name = e.path().filename().string();
    if (name.find(':') != std::string::npos) continue;  // an interface, not a device
    UsbSerialDevice d;
    if (!read_hex16(e.path() / "idVendor", &d.vid) || !read_hex16(e.path() / "idProduct", &d.pid)) continue;
    if (d.vid != vid || d.pid != pid) continue;
    d.sysfs_name = name;
    d.busnum = read_int(e.path() / "busnum");
    d.devnum = read_int(e.path() / "devnum");
    d.manufacturer = read_attr(e.path() / "manufacturer");
    d.product = read_attr(e.path() / "product");
    d.usb_serial = read_attr(e.path() / "serial");
    d.tty_name = find_tty(roots.sysfs_usb_devices, e.path(), name);
    if (!d.tty_name.empty()) d.node = (roots.dev / d.tty_name).string();
    out.push_back(std::move(d));
  }
  std::sort(out.begin(), out.end(),
            [](const UsbSerialDevice& a, const UsbSerialDevice& b) { return a.sysfs_name < b.sysfs_name; });
  return out;
}

std::vector<UsbSerialDevice> find_devices(std::uint16_t vid, std::uint16_t pid, const DiscoveryRoots& roots,
                                          bool* used_libusb) {
  if (used_libusb) *used_libusb = false;
  libusb_context* ctx = nullptr;
  if (libusb_init(&ctx) != 0) return find_sysfs(vid, pid, roots);
  libusb_device** list = nullptr;
  const ssize_t n = libusb_get_device_list(ctx, &list);
  if (n < 0) {
    libusb_exit(ctx);
    return find_sysfs(vid, pid, roots);
  }
  const auto sysfs = find_sysfs(vid, pid, roots);
  std::vector<UsbSerialDevice> out;
  for (ssize_t i = 0; i < n; ++i) {
    libusb_device_descriptor desc{};
    if (libusb_get_device_descriptor(list[i], &desc) != 0) continue;
    if (desc.idVendor != vid || desc.idProduct != pid) continue;
    const int bus = libusb_get_bus_number(list[i]), addr = libusb_get_device_address(list[i]);
    UsbSerialDevice d;
    d.vid = desc.idVendor;
    d.pid = desc.idProduct;
    d.busnum = bus;
    d.devnum = addr;
    // The tty comes from sysfs: the device with the same bus and device numbers.
    for (const auto& s : sysfs)
      if (s.busnum == bus && s.devnum == addr) d = s;
    out.push_back(std::move(d));
  }
  libusb_free_device_list(list, 1);
  libusb_exit(ctx);
  if (used_libusb) *used_libusb = true;
  std::sort(out.begin(), out.end(),
            [](const UsbSerialDevice& a, const UsbSerialDevice& b) { return a.sysfs_name < b.sysfs_name; });
  return out;
}

struct HotplugMonitor::Impl {
  libusb_context* ctx = nullptr;
  libusb_hotplug_callback_handle handle = 0;
  bool hotplug = false;
  std::atomic<bool> changed{true};

  static int LIBUSB_CALL on_event(libusb_context*, libusb_device*, libusb_hotplug_event, void* user) {
    static_cast<Impl*>(user)->changed.store(true);
    return 0;  // stay registered
  }
};

HotplugMonitor::HotplugMonitor(std::uint16_t vid, std::uint16_t pid, DiscoveryRoots roots, bool use_libusb)
    : vid_(vid), pid_(pid), roots_(std::move(roots)), impl_(std::make_unique<Impl>()) {
  if (!use_libusb) return;
  if (libusb_init(&impl_->ctx) != 0) {
    impl_->ctx = nullptr;
    return;
  }
  if (libusb_has_capability(LIBUSB_CAP_HAS_HOTPLUG)) {
    const int rc = libusb_hotplug_register_callback(
        impl_->ctx,
        static_cast<libusb_hotplug_event>(LIBUSB_HOTPLUG_EVENT_DEVICE_ARRIVED | LIBUSB_HOTPLUG_EVENT_DEVICE_LEFT),
        LIBUSB_HOTPLUG_NO_FLAGS, vid, pid, LIBUSB_HOTPLUG_MATCH_ANY, &Impl::on_event, impl_.get(), &impl_->handle);
    impl_->hotplug = rc == LIBUSB_SUCCESS;
  }
}

HotplugMonitor::~HotplugMonitor() {
  if (impl_->ctx) {
    if (impl_->hotplug) libusb_hotplug_deregister_callback(impl_->ctx, impl_->handle);
    libusb_exit(impl_->ctx);
  }
}

bool HotplugMonitor::using_libusb_hotplug() const { return impl_->hotplug; }

void HotplugMonitor::poll(int timeout_ms, std::vector<Event>* events) {
  if (impl_->hotplug) {
    if (!impl_->changed.load()) {
      timeval tv{timeout_ms / 1000, (timeout_ms % 1000) * 1000};
      libusb_handle_events_timeout_completed(impl_->ctx, &tv, nullptr);
    }
    // cdc_acm binds the tty shortly after the USB event: rescan on this call and the next ones
    // until the picture is stable (changed is cleared only when nothing moved).
    if (!impl_->changed.load() && !first_) return;
  } else if (!first_ && timeout_ms > 0) {
    std::this_thread::sleep_for(std::chrono::milliseconds(timeout_ms));
  }
  std::vector<UsbSerialDevice> now = find_sysfs(vid_, pid_, roots_);
  bool moved = false;
  for (const auto& d : now) {
    if (std::find(present_.begin(), present_.end(), d) == present_.end()) {
      events->push_back({true, d});
      moved = true;
    }
  }
  for (const auto& d : present_) {
    if (std::find(now.begin(), now.end(), d) == now.end()) {
      events->push_back({false, d});
      moved = true;
    }
  }
  present_ = std::move(now);
  first_ = false;
  if (!moved) impl_->changed.store(false);
}

}  // namespace splam::drivers::usb
