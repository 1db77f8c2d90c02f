// The emulated URG-04LX on its own (no pty): SimClock-free, time passed in, fully deterministic.
#include <catch2/catch.hpp>

#include <cmath>
#include <string>
#include <vector>

#include "drivers/scip/scip_codec.hpp"
#include "hil_mocks/urg04lx/urg_emulator.hpp"
#include "hil_mocks/world/world.hpp"

using namespace splam;
using hil::UrgEmulator;
using hil::UrgEmulatorConfig;
namespace scip = splam::drivers::scip;

namespace {

constexpr rt::TimeNs kMs = rt::kNsPerMs;

// A 4 m x 4 m room centred on the origin.
const hil::World& room() {
  static const hil::World w = hil::World::load_string(
      R"({"format": "splam-world/1", "name": "room", "start": {"x": 0, "y": 0, "theta": 0},
          "walls": [{"type": "polyline", "points": [[-2,-2],[2,-2],[2,2],[-2,2]], "closed": true}]})",
      "room");
  return w;
}

UrgEmulatorConfig quiet_config() {
  UrgEmulatorConfig c;
  c.noise_enabled = false;
  return c;
}

// Sends a command at t, returns everything the emulator answered.
std::string ask(UrgEmulator& e, const std::string& cmd, rt::TimeNs t) {
  e.receive(cmd + "\n", t);
  return e.take_output();
}

// The status chars of a single reply, read with the driver's codec (pinned by golden frames).
std::string status_of(const std::string& reply) {
  scip::Reply r;
  const auto err = scip::parse_reply(reply, &r);
  if (err != scip::ReplyError::kOk) return "parse error: " + std::string(scip::reply_error_text(err)) + " in " + reply;
  return std::string{r.status.c0} + (r.status.single ? "" : std::string{r.status.c1});
}

std::vector<scip::Reply> replies_of(const std::string& bytes, std::vector<std::string>* blocks) {
  // Splits at "\n\n" with the test's own loop and checks each block with the codec.
  std::vector<scip::Reply> out;
  std::size_t start = 0;
  for (std::size_t i = 1; i < bytes.size(); ++i) {
    if (bytes[i] == '\n' && bytes[i - 1] == '\n') {
      blocks->push_back(bytes.substr(start, i + 1 - start));
      start = i + 1;
    }
  }
  for (const auto& b : *blocks) {
    scip::Reply r;
    REQUIRE(scip::parse_reply(b, &r) == scip::ReplyError::kOk);
    out.push_back(r);
  }
  return out;
}

}  // namespace

TEST_CASE("emulator boots in SCIP 1.1 and switches with SCIP2.0", "[hil]") {
  UrgEmulator e(quiet_config(), &room(), nullptr, 0);
  CHECK_FALSE(e.in_scip2());
  CHECK(ask(e, "VV", kMs) == "VV\nE\n\n");
  CHECK(ask(e, "QT", 2 * kMs) == "QT\nE\n\n");
  CHECK(ask(e, "SCIP2.0", 3 * kMs) == "SCIP2.0\n0\n\n");
  CHECK(e.in_scip2());
  CHECK(ask(e, "SCIP2.0", 4 * kMs) == "SCIP2.0\n0Ee\n\n");
  e.power_cycle(10 * kMs);
  CHECK_FALSE(e.in_scip2());
  CHECK(ask(e, "SCIP2.0", 11 * kMs) == "SCIP2.0\n0\n\n");
}

TEST_CASE("emulator answers VV, PP and II with the real URG-04LX strings", "[hil]") {
  UrgEmulatorConfig c = quiet_config();
  c.timer_start_ms = 0x081615;  // so that II's TIME line is the real reply's 081615
  c.boot_in_scip11 = false;
  UrgEmulator e(c, &room(), nullptr, 0);
  CHECK(ask(e, "VV", 0) ==
        "VV\n00P\nVEND:Hokuyo Automatic Co.,Ltd.;[\nPROD:SOKUIKI Sensor URG-04LX;[\n"
        "FIRM:3.1.00(18/Jan./2007);`\nPROT:SCIP 2.0;N\nSERI:H0614967;V\n\n");
  CHECK(ask(e, "PP", 0) ==
        "PP\n00P\nMODL:URG-04LX(Hokuyo Automatic Co.,Ltd.);N\nDMIN:20;4\nDMAX:5600;_\nARES:1024;\\\n"
        "AMIN:44;7\nAMAX:725;o\nAFRT:384;6\nSCAN:600;e\n\n");
  CHECK(ask(e, "II", 0) ==
        "II\n00P\nMODL:URG-04LX(Hokuyo Automatic Co.,Ltd.);N\nLASR:OFF;7\n"
        "SCSP:Initial(600[rpm])<-Default setting by user;A\nMESM:IDLE;:\n"
        "SBPS:19200[bps]<-Default setting by user;A\nTIME:081615;N\nSTAT:Sensor works well.;8\n\n");
  // A tag comes back in the echo.
  CHECK(ask(e, "VV;ab1", 0).rfind("VV;ab1\n00P\n", 0) == 0);
}

TEST_CASE("emulator gives the specified status for every bad parameter", "[hil]") {
  UrgEmulatorConfig c = quiet_config();
  c.boot_in_scip11 = false;
  UrgEmulator e(c, &room(), nullptr, 0);
  rt::TimeNs t = 0;
  auto st = [&](const std::string& cmd) { return status_of(ask(e, cmd, t += kMs)); };
  CHECK(st("XY") == "0E");
  CHECK(st("V") == "0E");
  CHECK(st("VVX") == "0C");
  CHECK(st("VV;12345678901234567") == "0G");
  CHECK(st("VV;a-b") == "0H");
  CHECK(st("GD0044072501") == "10");  // laser off
  CHECK(st("BM") == "00");
  CHECK(st("BM") == "02");
  CHECK(st("GD00A4072501") == "01");
  CHECK(st("GD00440A2501") == "02");
  CHECK(st("GD004407250X") == "03");
  CHECK(st("GD0044076901") == "04");
  CHECK(st("GD0100005001") == "05");
  CHECK(st("GD004407250") == "0C");
  CHECK(st("MD004407250X000") == "03");
  CHECK(st("MD0044072501X00") == "06");
  CHECK(st("MD00440725010X0") == "07");
  CHECK(st("MS0044080001000") == "04");
  CHECK(st("QT") == "00");
  CHECK(st("TM1") == "04");
  CHECK(st("TM2") == "03");
  CHECK(st("TM3") == "01");
  CHECK(st("TM0") == "00");
  CHECK(st("TM0") == "02");
  CHECK(st("BM") == "0E");  // nothing but TM in time-adjust mode (docs/interop.md)
  CHECK(st("TM2") == "00");
  CHECK(st("SS11520X") == "01");
  CHECK(st("SS123456") == "02");
  CHECK(st("SS019200") == "03");
  CHECK(st("SS115200") == "00");
  CHECK(st("SS1152") == "0C");
  CHECK(st("CR0A") == "01");
  CHECK(st("CR50") == "02");
  CHECK(st("CR00") == "03");
  CHECK(st("CR05") == "00");
  CHECK(st("CR99") == "00");
  CHECK(st("HS1") == "03");  // FW 3.1.00 has no high-sensitivity mode
  CHECK(st("DB01") == "0E");  // nor DB
  CHECK(st("RS") == "00");
  CHECK(st("SS019200") == "03");  // RS restored the default bit rate

  UrgEmulatorConfig newer = c;
  newer.firmware = "3.4.03(17/Dec./2012)";
  UrgEmulator e2(newer, &room(), nullptr, 0);
  auto st2 = [&](const std::string& cmd) { return status_of(ask(e2, cmd, t += kMs)); };
  CHECK(st2("HS2") == "01");
  CHECK(st2("HS0") == "02");
  CHECK(st2("HS1") == "00");
  CHECK(st2("DB99") == "01");
  CHECK(st2("DB02") == "00");
  CHECK(st2("BM") == "01");  // the simulated malfunction
  CHECK(st2("DB10") == "00");
  CHECK(st2("BM") == "00");
}

TEST_CASE("TM1 reports the 24-bit timer", "[hil]") {
  UrgEmulatorConfig c = quiet_config();
  c.boot_in_scip11 = false;
  c.timer_start_ms = 5000;
  UrgEmulator e(c, &room(), nullptr, 0);
  ask(e, "TM0", kMs);
  const std::string out = ask(e, "TM1", 1234 * kMs + 400'000);
  scip::Reply r;
  REQUIRE(scip::parse_reply(out, &r) == scip::ReplyError::kOk);
  REQUIRE(r.has_timestamp);
  CHECK(r.timestamp_ms == 5000u + 1234u);
}

TEST_CASE("MD streams one frame per 100 ms with remaining counts, interval and exact ranges", "[hil]") {
  UrgEmulatorConfig c = quiet_config();
  c.boot_in_scip11 = false;
  UrgEmulator e(c, &room(), nullptr, 0);
  REQUIRE(status_of(ask(e, "MD0044072501003", 50 * kMs)) == "00");
  CHECK(e.laser_on());
  std::string out;
  for (rt::TimeNs t = 50 * kMs; t <= 1000 * kMs; t += 5 * kMs) {
    e.step(t);
    out += e.take_output();
  }
  std::vector<std::string> blocks;
  auto rs = replies_of(out, &blocks);
  REQUIRE(rs.size() == 3u);
  for (std::size_t i = 0; i < rs.size(); ++i) {
    CHECK(rs[i].kind == scip::StatusKind::kScanFrame);
    CHECK(rs[i].echo.scan.count == static_cast<int>(2 - i));
    CHECK(rs[i].timestamp_ms == 100u * (i + 1));  // scans start on the 100 ms grid after the request
  }
  CHECK_FALSE(e.streaming());
  CHECK_FALSE(e.laser_on());

  // Exact ranges in the 4 m room from the centre: 2 m ahead and to the sides, 2.828 m diagonally.
  std::vector<std::uint32_t> v(682);
  REQUIRE(scip::decode_scan_values(rs[0], v) == 682u);
  auto at_step = [&](int step) { return v[static_cast<std::size_t>(step - 44)]; };
  CHECK(at_step(384) == 2000u);
  CHECK(at_step(384 + 256) == 2000u);
  CHECK(at_step(384 - 256) == 2000u);
  CHECK(at_step(384 + 128) == 2828u);
  const auto& truth = e.truth().front();
  CHECK(truth.values == v);
  CHECK(truth.true_range_m[384 - 44] == Approx(2.0));

  // Interval 1: every other rotation.
  REQUIRE(status_of(ask(e, "MD0044072501102", 2000 * kMs)) == "00");
  out.clear();
  for (rt::TimeNs t = 2000 * kMs; t <= 3000 * kMs; t += 5 * kMs) {
    e.step(t);
    out += e.take_output();
  }
  blocks.clear();
  rs = replies_of(out, &blocks);
  REQUIRE(rs.size() == 2u);
  CHECK(rs[1].timestamp_ms - rs[0].timestamp_ms == 200u);
}

TEST_CASE("GS with clusters gives minima in 2-char values and outside AMIN..AMAX error 19", "[hil]") {
  UrgEmulatorConfig c = quiet_config();
  c.boot_in_scip11 = false;
  UrgEmulator e(c, &room(), nullptr, 0);
  ask(e, "BM", 0);
  e.receive("GS0000076803\n", kMs);
  e.step(300 * kMs);
  std::vector<std::string> blocks;
  auto rs = replies_of(e.take_output(), &blocks);
  REQUIRE(rs.size() == 1u);
  std::vector<std::uint32_t> v(rs[0].echo.scan.value_count());
  REQUIRE(v.size() == 257u);  // ceil(769 / 3)
  REQUIRE(scip::decode_scan_values(rs[0], v) == 257u);
  CHECK(v[0] == 19u);       // steps 0..2
  CHECK(v[256] == 19u);     // step 768
  CHECK(v[128] == 2000u);   // steps 384..386: the minimum is the one straight ahead
  for (auto x : v) CHECK(x <= 4095u);
}

TEST_CASE("range noise has a standard deviation of 1 percent of the range", "[hil]") {
  UrgEmulatorConfig c;
  c.boot_in_scip11 = false;
  c.seed = 42;
  UrgEmulator e(c, &room(), nullptr, 0);
  ask(e, "MD0384038401000", 0);
  for (rt::TimeNs t = 0; t <= 60'000 * kMs; t += 50 * kMs) {
    e.step(t);
    e.take_output();
  }
  double sum = 0, sum2 = 0;
  int n = 0;
  for (const auto& s : e.truth()) {
    const double x = s.values[0];
    sum += x;
    sum2 += x * x;
    ++n;
  }
  REQUIRE(n >= 500);
  const double mean = sum / n, sd = std::sqrt(sum2 / n - mean * mean);
  CHECK(mean == Approx(2000.0).margin(4.0));
  CHECK(sd == Approx(20.0).epsilon(0.15));

  // The same seed gives the same noise, another seed other noise.
  auto first_values = [&](std::uint64_t seed) {
    UrgEmulatorConfig cs = c;
    cs.seed = seed;
    UrgEmulator es(cs, &room(), nullptr, 0);
    ask(es, "MD0384038401000", 0);
    es.step(1000 * kMs);
    std::vector<std::uint32_t> all;
    for (const auto& s : es.truth()) all.push_back(s.values[0]);
    return all;
  };
  CHECK(first_values(7) == first_values(7));
  CHECK(first_values(7) != first_values(8));
}

TEST_CASE("steps are swept in time: a moving robot sees motion skew", "[hil]") {
  // Driving forward at 1 m/s: the wall ahead gets closer during the 100 ms rotation.
  const double v_mps = 1.0;
  auto pose_at = [&](rt::TimeNs t) { return core::Pose2{v_mps * static_cast<double>(t) * 1e-9 - 1.0, 0.0, 0.0}; };
  UrgEmulatorConfig c = quiet_config();
  c.boot_in_scip11 = false;
  UrgEmulator e(c, &room(), pose_at, 0);
  ask(e, "MD0044072501001", 0);
  e.step(500 * kMs);
  REQUIRE(e.truth().size() == 1u);
  const auto& s = e.truth().front();
  for (int step : {128, 384, 640}) {
    const double t_s = (s.step0_time_ns + UrgEmulator::kScanPeriodNs * step / 1024) * 1e-9;
    const double x = v_mps * t_s - 1.0;
    const double expected_m = step == 384 ? 2.0 - x : 2.0;  // sideways walls stay 2 m away
    CHECK(s.values[static_cast<std::size_t>(step - 44)] == static_cast<std::uint32_t>(std::lround(expected_m * 1000)));
  }
  // Steps 128 and 640 are 50 ms apart: 5 cm of travel between the first and the last beam.
  CHECK(s.values[384 - 44] != 0u);
}

namespace {
/// One scan (steps 44-725, one-character-pair ranges) from the origin facing +x in a 100 m box
/// holding one wall segment from `from` to `to` (JSON pairs).
std::vector<std::uint32_t> scan_with_segment(const std::string& from, const std::string& to) {
  const hil::World w = hil::World::load_string(
      R"({"format": "splam-world/1", "name": "segment", "start": {"x": 0, "y": 0, "theta": 0},
          "walls": [{"type": "polyline", "points": [[-50,-50],[50,-50],[50,50],[-50,50]], "closed": true},
                    {"type": "segment", "from": )" + from + R"(, "to": )" + to + "}]}",
      "segment");
  UrgEmulatorConfig c = quiet_config();
  c.boot_in_scip11 = false;
  UrgEmulator e(c, &w, nullptr, 0);
  ask(e, "MD0044072501001", 0);
  e.step(500 * kMs);
  REQUIRE(e.truth().size() == 1u);
  return e.truth().front().values;
}
}  // namespace

TEST_CASE("no return gives 0 and grazing beams give error codes 6 or 7", "[hil]") {
  // One long wall 0.3 m to the left, nothing else: beams ahead see nothing, low angles graze it.
  const std::vector<std::uint32_t> v = scan_with_segment("[-1, 0.3]", "[40, 0.3]");
  CHECK(v[384 - 44] == 0u);  // straight ahead: the far wall is 50 m away
  int grazing = 0;
  for (int step = 385; step < 384 + 20; ++step) {
    const auto x = v[static_cast<std::size_t>(step - 44)];
    if (x == 6 || x == 7) ++grazing;
  }
  CHECK(grazing > 0);
  CHECK(v[384 + 256 - 44] == 300u);  // straight left: 0.3 m
}

TEST_CASE("a wall's end seen nearly end on: its one beam is measured, not erased as a lone step", "[hil]") {
  // A thin wall 8 cm to the left of the beam straight ahead, from 0.80 m on. Step 384 + 16
  // (5.625 deg) meets it 1.2 cm from its end at 84 deg of incidence: a grazing beam, but the
  // wall's end face, which a real wall (10 cm or more thick) shows as several beams. Its
  // neighbours graze the wall (step 15) or pass its end (step 17), so the sensor's rule against
  // a valid step between two errors (code 7) would erase the only return of that wall.
  const std::vector<std::uint32_t> v = scan_with_segment("[0.80, 0.08]", "[40, 0.08]");
  const auto at = [&](int step) { return v[static_cast<std::size_t>(step - 44)]; };
  CHECK(at(384 + 15) == 6u);                    // grazing the wall 6.6 cm from its end
  CHECK(at(384 + 17) == 0u);                    // past the end: nothing within range
  CHECK(at(384 + 16) == Approx(816).margin(2));  // the end face: sqrt(0.812^2 + 0.08^2) m
}

TEST_CASE("the timestamp counter can start near the 24-bit wrap", "[hil]") {
  UrgEmulatorConfig c = quiet_config();
  c.boot_in_scip11 = false;
  c.timer_start_ms = (1u << 24) - 250;
  UrgEmulator e(c, &room(), nullptr, 0);
  ask(e, "MD0044072501000", 0);
  std::vector<std::uint32_t> stamps;
  for (rt::TimeNs t = 0; t <= 700 * kMs; t += 10 * kMs) {
    e.step(t);
    e.take_output();
  }
  for (const auto& s : e.truth()) stamps.push_back(s.timestamp_ms);
  REQUIRE(stamps.size() >= 5u);
  CHECK(stamps[0] == (1u << 24) - 250);
  CHECK(stamps[1] == (1u << 24) - 150);
  CHECK(stamps[2] == (1u << 24) - 50);
  CHECK(stamps[3] == 50u);  // wrapped
  ask(e, "RS", 710 * kMs);
  CHECK(e.timer_ms(1710 * kMs) == 1000u);  // RS restarts the timer at 0
}

TEST_CASE("faults: hardware trouble ends the stream, stall silences, RS clears a transient fault", "[hil]") {
  UrgEmulatorConfig c = quiet_config();
  c.boot_in_scip11 = false;
  UrgEmulator e(c, &room(), nullptr, 0);
  ask(e, "MD0044072501000", 0);
  e.step(250 * kMs);
  e.take_output();
  e.inject_hardware_trouble(52, true);
  e.step(260 * kMs);
  std::string out = e.take_output();
  CHECK(status_of(out) == "52");
  CHECK_FALSE(e.streaming());
  e.step(800 * kMs);
  CHECK(e.take_output().empty());
  CHECK(status_of(ask(e, "BM", 810 * kMs)) == "01");
  CHECK(status_of(ask(e, "MD0044072501000", 820 * kMs)) == "52");
  CHECK(ask(e, "II", 830 * kMs).find("STAT:Hardware trouble.") != std::string::npos);
  CHECK(status_of(ask(e, "RS", 840 * kMs)) == "00");
  CHECK(status_of(ask(e, "MD0044072501000", 850 * kMs)) == "00");

  e.inject_hardware_trouble(60, false);  // sticky: RS does not help
  e.step(860 * kMs);
  e.take_output();
  ask(e, "RS", 870 * kMs);
  CHECK(status_of(ask(e, "BM", 880 * kMs)) == "01");
  e.clear_hardware_trouble();
  CHECK(status_of(ask(e, "BM", 890 * kMs)) == "00");

  e.set_stalled(true);
  CHECK(ask(e, "VV", 900 * kMs).empty());
  ask(e, "MD0044072501000", 910 * kMs);
  e.step(2000 * kMs);
  CHECK(e.take_output().empty());
  e.set_stalled(false);
  CHECK(status_of(ask(e, "QT", 2010 * kMs)) == "00");
}

TEST_CASE("commands split across writes and CRLF endings are understood", "[hil]") {
  UrgEmulatorConfig c = quiet_config();
  UrgEmulator e(c, &room(), nullptr, 0);
  e.receive("SCI", 0);
  e.receive("P2.0\r\nV", kMs);
  e.receive("V\r", 2 * kMs);
  std::vector<std::string> blocks;
  auto rs = replies_of(e.take_output(), &blocks);
  REQUIRE(rs.size() == 2u);
  CHECK(rs[0].echo.command == scip::Command::kScip20);
  CHECK(rs[1].value("SERI") == "H0614967");
}

// Interop (issue 19): after TM0 without TM2 every other command is refused. urg_library expects
// 0E there (and otherwise fails at every baud rate); the real URG-04LX's code is not documented,
// so urg-sim answers 0E by default and 0A on request (docs/interop.md).
TEST_CASE("interop: in time-adjust mode every command but TM is refused with 0E (0A configurable)", "[hil][interop]") {
  for (const char* refusal : {"", "0A"}) {
    CAPTURE(refusal);
    UrgEmulatorConfig c = quiet_config();
    c.boot_in_scip11 = false;
    if (*refusal) c.time_adjust_refusal = refusal;
    const std::string want = *refusal ? refusal : "0E";
    UrgEmulator e(c, &room(), nullptr, 0);
    rt::TimeNs t = 0;
    auto st = [&](const std::string& cmd) { return status_of(ask(e, cmd, t += kMs)); };
    CHECK(st("TM0") == "00");
    for (const char* cmd : {"MD0044072501000", "MS0044072501000", "GD0044072501", "GS0044072501", "BM",
                            "VV", "PP", "II", "QT", "RS", "SS115200", "CR05", "HS1", "XY"}) {
      CAPTURE(cmd);
      CHECK(st(cmd) == want);
    }
    CHECK(st("SCIP2.0") == "0E");  // already in SCIP 2.0
    CHECK(st("TM1") == "00");
    CHECK(st("TM2") == "00");
    CHECK(st("VV") == "00");
    CHECK(st("BM") == "00");
  }
}
