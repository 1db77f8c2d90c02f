// The real UrgClient against the emulated URG-04LX over a pseudo-terminal, both in real time.
#include <catch2/catch.hpp>

#include <unistd.h>

#include <algorithm>
#include <chrono>
#include <cmath>
#include <filesystem>
#include <memory>
#include <optional>
#include <string>
#include <thread>

#include "drivers/scip/urg_client.hpp"
#include "drivers/serial/serial_port.hpp"
#include "hil_mocks/urg04lx/urg_pty_server.hpp"
#include "hil_mocks/world/world.hpp"
#include "rt/alloc_counter.hpp"

using namespace splam;
namespace scip = splam::drivers::scip;

namespace {

const hil::World& room() {
  static const hil::World w = hil::World::load_string(
      R"({"format": "splam-world/1", "name": "room", "start": {"x": 0.3, "y": -0.2, "theta": 0.4},
          "walls": [{"type": "polyline", "points": [[-2,-2],[3,-2],[3,2.5],[-2,2.5]], "closed": true},
                    {"type": "circle", "center": [1.0, 1.0], "radius": 0.3}]})",
      "room");
  return w;
}

// Emulator on a pty behind a stable symlink, pumped on its own thread.
struct Rig {
  rt::MonotonicClock clock;
  hil::UrgEmulator emu;
  hil::UrgPtyServer server{emu};
  hil::UrgRealtimeRunner runner{server, clock};
  std::filesystem::path link;

  explicit Rig(hil::UrgEmulatorConfig cfg)
      : emu(cfg, &room(), [](rt::TimeNs) { return room().start(); }, rt::monotonic_now_ns()) {
    link = std::filesystem::temp_directory_path() /
           ("splam-urg-" + std::to_string(::getpid()) + "-" + std::to_string(counter()++));
    std::string err;
    REQUIRE(server.set_link(link.string(), &err));
    REQUIRE(server.open(&err));
    runner.start();
  }
  ~Rig() {
    runner.stop();
    std::error_code ec;
    std::filesystem::remove(link, ec);
  }
  static int& counter() {
    static int n = 0;
    return n;
  }
  scip::UrgConfig client_config() const {
    scip::UrgConfig c;
    c.device_path = link.string();
    return c;
  }
  std::optional<hil::UrgTruthScan> truth_for(std::uint32_t raw_ms) {
    return server.with_emulator([&](hil::UrgEmulator& e) -> std::optional<hil::UrgTruthScan> {
      for (const auto& s : e.truth())
        if (s.timestamp_ms == raw_ms) return s;
      return std::nullopt;
    });
  }
};

hil::UrgEmulatorConfig quiet() {
  hil::UrgEmulatorConfig c;
  c.noise_enabled = false;
  return c;
}

// Reads until a scan arrives or timeout_s passes.
bool next_scan(scip::UrgClient& client, core::LaserScan* scan, double timeout_s = 3.0,
               scip::ReadResult* last = nullptr) {
  const auto end = std::chrono::steady_clock::now() + std::chrono::duration<double>(timeout_s);
  while (std::chrono::steady_clock::now() < end) {
    const auto r = client.read(scan, 50);
    if (last) *last = r;
    if (r == scip::ReadResult::kScan) return true;
  }
  return false;
}

}  // namespace

TEST_CASE("client opens a sensor still in SCIP 1.1 and reads its identity and geometry", "[hil]") {
  Rig rig(quiet());
  scip::UrgClient client(rig.clock);
  REQUIRE(client.configure(rig.client_config()) == scip::ConfigError::kOk);
  REQUIRE(client.activate());
  CHECK(client.state() == scip::ClientState::kActive);
  CHECK(client.info().serial == "H0614967");
  CHECK(client.info().firmware == "3.1.00(18/Jan./2007)");
  CHECK(client.info().product == "SOKUIKI Sensor URG-04LX");
  CHECK(client.info().amin == 44);
  CHECK(client.info().amax == 725);
  CHECK(client.info().status == "Sensor works well.");
  const auto& g = client.geometry();
  CHECK(g.angle_min_rad == Approx((44 - 384) * 2 * M_PI / 1024));
  CHECK(g.angle_step_rad == Approx(2 * M_PI / 1024));
  CHECK(g.range_max_m == Approx(5.6));
  CHECK(g.beam_period_s == Approx(60.0 / (600 * 1024)));
  CHECK(client.clock_filter().synced());
  client.deactivate();
  CHECK(client.state() == scip::ClientState::kInactive);
}

TEST_CASE("100 scans match the emulator's truth exactly with noise off", "[hil]") {
  Rig rig(quiet());
  scip::UrgClient client(rig.clock);
  REQUIRE(client.configure(rig.client_config()) == scip::ConfigError::kOk);
  REQUIRE(client.activate());
  auto scan = std::make_unique<core::LaserScan>();
  int compared = 0, errors = 0;
  std::uint64_t last_seq = 0;
  std::int64_t last_ms = -1;
  double max_err_ms = 0, sum_err_ms = 0;
  for (int i = 0; i < 100; ++i) {
    REQUIRE(next_scan(client, scan.get()));
    REQUIRE(scan->beam_count == 682u);
    CHECK(scan->sequence == last_seq + 1);
    last_seq = scan->sequence;
    if (last_ms >= 0) CHECK(client.last_unwrapped_timestamp_ms() - last_ms == 100);
    last_ms = client.last_unwrapped_timestamp_ms();
    const auto truth = rig.truth_for(client.last_raw_timestamp_ms());
    REQUIRE(truth.has_value());
    REQUIRE(truth->values.size() == scan->beam_count);
    for (std::size_t b = 0; b < scan->beam_count; ++b) {
      const std::uint32_t v = truth->values[b];
      if (v >= 20) {
        REQUIRE(scan->code[b] == core::kBeamValid);
        REQUIRE(std::lround(scan->range_m[b] * 1000.0f) == static_cast<long>(v));
      } else {
        ++errors;
        REQUIRE(scan->code[b] == (v == 0 ? static_cast<std::uint32_t>(core::kBeamNoReturn) : v));
        REQUIRE(scan->range_m[b] == 0.0f);
      }
    }
    // Host-time error of the stamp: beam 0 is step 44, measured 44 steps after step 0.
    const rt::TimeNs true_ns = truth->step0_time_ns + hil::UrgEmulator::kScanPeriodNs * 44 / 1024;
    const double err_ms = static_cast<double>(scan->stamp_ns - true_ns) / 1e6;
    max_err_ms = std::max(max_err_ms, std::abs(err_ms));
    sum_err_ms += std::abs(err_ms);
    ++compared;
  }
  CHECK(compared == 100);
  CHECK(errors > 0);  // the room's corners and the column edge give some codes
  WARN("host-time error of scan stamps over 100 scans: mean |err| " << sum_err_ms / compared << " ms, max "
                                                                     << max_err_ms << " ms");
  CHECK(max_err_ms < 5.0);  // wide: 2 loaded cores
  CHECK(client.parser_counters().checksum_errors == 0u);
}

TEST_CASE("client opens a sensor left streaming by a client that died", "[hil]") {
  Rig rig(quiet());
  {
    // A previous client: switches to SCIP 2.0, starts MD and goes away without QT.
    drivers::SerialPort port;
    std::string err;
    REQUIRE(port.open(rig.link.string(), 115200, &err));
    const std::string cmds = "SCIP2.0\nMD0044072501000\n";
    port.write_all({reinterpret_cast<const std::uint8_t*>(cmds.data()), cmds.size()}, 500);
    std::this_thread::sleep_for(std::chrono::milliseconds(450));
    port.close();
  }
  REQUIRE(rig.server.with_emulator([](hil::UrgEmulator& e) { return e.streaming(); }));
  std::this_thread::sleep_for(std::chrono::milliseconds(300));  // frames pile up unread
  scip::UrgClient client(rig.clock);
  auto cfg = rig.client_config();
  cfg.start_step = 100;
  cfg.end_step = 600;
  cfg.cluster = 2;
  REQUIRE(client.configure(cfg) == scip::ConfigError::kOk);
  REQUIRE(client.activate());
  auto scan = std::make_unique<core::LaserScan>();
  for (int i = 0; i < 5; ++i) {
    REQUIRE(next_scan(client, scan.get()));
    CHECK(scan->beam_count == 251u);  // ceil(501 / 2)
    const auto truth = rig.truth_for(client.last_raw_timestamp_ms());
    REQUIRE(truth.has_value());
    CHECK(truth->start_step == 100);
    CHECK(truth->cluster == 2);
  }
  CHECK(client.geometry().angle_step_rad == Approx(2 * 2 * M_PI / 1024));
}

TEST_CASE("scan timestamps stay monotonic across the 24-bit wrap", "[hil]") {
  auto cfg = quiet();
  cfg.timer_start_ms = (1u << 24) - 1500;  // wraps about 1.5 s after power-on
  Rig rig(cfg);
  scip::UrgClient client(rig.clock);
  REQUIRE(client.configure(rig.client_config()) == scip::ConfigError::kOk);
  REQUIRE(client.activate());
  auto scan = std::make_unique<core::LaserScan>();
  std::int64_t last_ms = -1;
  rt::TimeNs last_stamp = 0;
  bool saw_wrap = false;
  for (int i = 0; i < 30; ++i) {
    REQUIRE(next_scan(client, scan.get()));
    const auto ms = client.last_unwrapped_timestamp_ms();
    if (last_ms >= 0) {
      CHECK(ms - last_ms == 100);
      CHECK(scan->stamp_ns - last_stamp == Approx(100e6).margin(3e6));
    }
    if (client.last_raw_timestamp_ms() < 1000) saw_wrap = true;
    last_ms = ms;
    last_stamp = scan->stamp_ns;
  }
  CHECK(saw_wrap);
  CHECK(last_ms > static_cast<std::int64_t>(1u << 24));
}

TEST_CASE("hardware trouble: stop, report, reset and stream again", "[hil]") {
  Rig rig(quiet());
  scip::UrgClient client(rig.clock);
  auto cfg = rig.client_config();
  cfg.backoff_initial_ms = 100;
  REQUIRE(client.configure(cfg) == scip::ConfigError::kOk);
  REQUIRE(client.activate());
  auto scan = std::make_unique<core::LaserScan>();
  REQUIRE(next_scan(client, scan.get()));
  rig.server.with_emulator([](hil::UrgEmulator& e) { e.inject_hardware_trouble(55, true); });
  scip::ReadResult r = scip::ReadResult::kScan;
  bool recovering = false;
  for (int i = 0; i < 60 && !recovering; ++i) {
    r = client.read(scan.get(), 50);
    recovering = r == scip::ReadResult::kRecovering;
  }
  REQUIRE(recovering);
  CHECK(client.last_error() == scip::UrgError::kHardwareTrouble);
  CHECK(client.counters().last_hardware_status == 55);
  REQUIRE(next_scan(client, scan.get(), 5.0));
  CHECK(client.state() == scip::ClientState::kActive);
  CHECK(client.counters().recoveries >= 1u);

  // A fault RS cannot clear: the client keeps retrying with back-off until it goes away.
  rig.server.with_emulator([](hil::UrgEmulator& e) { e.inject_hardware_trouble(60, false); });
  const auto attempts_before = client.counters().open_attempts;
  const auto t0 = std::chrono::steady_clock::now();
  while (std::chrono::steady_clock::now() - t0 < std::chrono::milliseconds(1500)) client.read(scan.get(), 50);
  CHECK(client.state() == scip::ClientState::kRecovering);
  const auto attempts = client.counters().open_attempts - attempts_before;
  CHECK(attempts >= 2u);
  CHECK(attempts <= 6u);  // 100, 200, 400, 800 ms back-off: not a busy loop
  rig.server.with_emulator([](hil::UrgEmulator& e) { e.clear_hardware_trouble(); });
  REQUIRE(next_scan(client, scan.get(), 6.0));
}

TEST_CASE("a stalled stream is noticed and restarted", "[hil]") {
  Rig rig(quiet());
  scip::UrgClient client(rig.clock);
  auto cfg = rig.client_config();
  cfg.backoff_initial_ms = 100;
  REQUIRE(client.configure(cfg) == scip::ConfigError::kOk);
  REQUIRE(client.activate());
  auto scan = std::make_unique<core::LaserScan>();
  REQUIRE(next_scan(client, scan.get()));
  rig.server.with_emulator([](hil::UrgEmulator& e) { e.set_stalled(true); });
  scip::ReadResult last{};
  CHECK_FALSE(next_scan(client, scan.get(), 1.5, &last));
  CHECK(client.counters().recoveries >= 1u);
  // The stall starts the recovery; the stalled sensor then gives no reply to the open sequence.
  CHECK((client.last_error() == scip::UrgError::kStalled || client.last_error() == scip::UrgError::kTimeout));
  rig.server.with_emulator([](hil::UrgEmulator& e) { e.set_stalled(false); });
  REQUIRE(next_scan(client, scan.get(), 8.0));
}

TEST_CASE("unplug is reported within 300 ms and the client reconnects on replug", "[hil]") {
  Rig rig(quiet());
  scip::UrgClient client(rig.clock);
  REQUIRE(client.configure(rig.client_config()) == scip::ConfigError::kOk);
  REQUIRE(client.activate());
  auto scan = std::make_unique<core::LaserScan>();
  REQUIRE(next_scan(client, scan.get()));
  rig.server.request_unplug();
  while (rig.server.is_open()) std::this_thread::sleep_for(std::chrono::milliseconds(1));
  const auto t0 = std::chrono::steady_clock::now();
  scip::ReadResult r{};
  while (std::chrono::steady_clock::now() - t0 < std::chrono::seconds(2)) {
    r = client.read(scan.get(), 50);
    if (r == scip::ReadResult::kDisconnected) break;
  }
  const double dt_ms = std::chrono::duration<double, std::milli>(std::chrono::steady_clock::now() - t0).count();
  REQUIRE(r == scip::ReadResult::kDisconnected);
  CHECK(dt_ms < 300.0);
  CHECK(client.state() == scip::ClientState::kDisconnected);
  // Still unplugged for a while: keeps saying so.
  for (int i = 0; i < 5; ++i) CHECK(client.read(scan.get(), 50) == scip::ReadResult::kDisconnected);
  rig.server.request_replug();  // power cycle: the sensor is back in SCIP 1.1
  REQUIRE(next_scan(client, scan.get(), 8.0));
  CHECK(client.counters().reconnects == 1u);
  CHECK(client.counters().disconnects == 1u);
  CHECK(client.info().serial == "H0614967");
}

TEST_CASE("scans are delivered without heap allocation", "[hil]") {
  Rig rig(quiet());
  scip::UrgClient client(rig.clock);
  REQUIRE(client.configure(rig.client_config()) == scip::ConfigError::kOk);
  REQUIRE(client.activate());
  auto scan = std::make_unique<core::LaserScan>();
  REQUIRE(next_scan(client, scan.get()));
  splam::rt::AllocationScope scope;
  int got = 0;
  for (int i = 0; i < 100 && got < 10; ++i)
    if (client.read(scan.get(), 50) == scip::ReadResult::kScan) ++got;
  CHECK(got == 10);
  CHECK(scope.count() == 0u);
}

TEST_CASE("host stamps follow a drifting sensor clock", "[hil]") {
  auto cfg = quiet();
  cfg.clock_drift_ppm = 2000.0;  // exaggerated so the drift is visible in a few seconds
  Rig rig(cfg);
  scip::UrgClient client(rig.clock);
  auto ccfg = rig.client_config();
  ccfg.drift_window_scans = 5;
  ccfg.drift_gain = 0.5;
  REQUIRE(client.configure(ccfg) == scip::ConfigError::kOk);
  REQUIRE(client.activate());
  auto scan = std::make_unique<core::LaserScan>();
  double last_err_ms = 0;
  for (int i = 0; i < 60; ++i) {
    REQUIRE(next_scan(client, scan.get()));
    const auto truth = rig.truth_for(client.last_raw_timestamp_ms());
    REQUIRE(truth.has_value());
    const rt::TimeNs true_ns = truth->step0_time_ns + hil::UrgEmulator::kScanPeriodNs * 44 / 1024;
    last_err_ms = static_cast<double>(scan->stamp_ns - true_ns) / 1e6;
  }
  // 6 s at 2000 ppm is 12 ms of drift; uncorrected the stamp would be ~12 ms late.
  WARN("stamp error after 6 s at 2000 ppm: " << last_err_ms << " ms, correction "
                                             << client.clock_filter().drift_correction_ns() / 1e6 << " ms");
  // Wall-clock test: the filter tracks the lowest arrival delay, which a loaded machine (CI,
  // sanitizers) inflates; 2 ms unloaded, 6.2 ms seen under Debug+ASan on 2 busy cores. The bound
  // still requires the filter to have removed a quarter of the drift.
  CHECK(std::abs(last_err_ms) < 9.0);
  CHECK(client.clock_filter().drift_correction_ns() < -3 * rt::kNsPerMs);
}

// Interop (issue 19): a client (urg_library's time sync, say) sent TM0 and went away without TM2.
// The sensor then refuses everything but TM; urg-sim answers 0E (docs/interop.md), an older
// urg-sim and possibly some firmware 0A. Our client must notice, send TM2 and carry on, either way.
TEST_CASE("interop: client recovers a sensor left in time-adjust mode (TM0 without TM2), 0E or 0A", "[hil][interop]") {
  for (const char* refusal : {"0E", "0A"}) {
    CAPTURE(refusal);
    hil::UrgEmulatorConfig cfg = quiet();
    cfg.time_adjust_refusal = refusal;
    Rig rig(cfg);
    {
      drivers::SerialPort port;
      std::string err;
      REQUIRE(port.open(rig.link.string(), 115200, &err));
      const std::string cmds = "SCIP2.0\nTM0\n";
      port.write_all({reinterpret_cast<const std::uint8_t*>(cmds.data()), cmds.size()}, 500);
      std::this_thread::sleep_for(std::chrono::milliseconds(200));
      port.close();
    }
    scip::UrgClient client(rig.clock);
    REQUIRE(client.configure(rig.client_config()) == scip::ConfigError::kOk);
    REQUIRE(client.activate());
    CHECK(client.info().serial == "H0614967");
    CHECK(client.clock_filter().synced());  // its own TM0/TM1/TM2 worked after the recovery
    auto scan = std::make_unique<core::LaserScan>();
    for (int i = 0; i < 3; ++i) REQUIRE(next_scan(client, scan.get()));
    client.deactivate();
  }
}
