#include <zlib.h>

#include <catch2/catch.hpp>
#include <cmath>
#include <filesystem>
#include <fstream>
#include <functional>
#include <numbers>
#include <string>

#include "firmware_host/io/carmen_log.hpp"
#include "tests/support/shared_data.hpp"

namespace fs = std::filesystem;
using namespace splam::host::io;
using splam::core::kBeamNoReturn;
using splam::core::kBeamOutOfRange;
using splam::core::kBeamValid;

namespace {

fs::path temp_file(const std::string& name) {
  const fs::path dir = fs::temp_directory_path() / ("splam_test_carmen_" + std::to_string(::getpid()));
  fs::create_directories(dir);
  return dir / name;
}

void write_plain(const fs::path& p, const std::string& text) {
  std::ofstream f(p, std::ios::binary);
  f << text;
}

void write_gz(const fs::path& p, const std::string& text) {
  gzFile f = gzopen(p.c_str(), "wb");
  REQUIRE(f != nullptr);
  gzwrite(f, text.data(), static_cast<unsigned>(text.size()));
  gzclose(f);
}

std::string flaser(int n, double r, const std::string& poses, const std::string& stamp) {
  std::string s = "FLASER " + std::to_string(n);
  for (int i = 0; i < n; ++i) s += " " + std::to_string(r).substr(0, 4);
  return s + " " + poses + " " + stamp + " host " + stamp + "\n";
}

/// A log of `lines` ODOM lines, those for which bad(line number, from 1) holds with a bad stamp.
std::string odom_log(int lines, const std::function<bool(int)>& bad) {
  std::string s;
  for (int n = 1; n <= lines; ++n) {
    const std::string t = std::to_string(n) + ".5";
    s += bad(n) ? "ODOM 1 2 0.5 0 0 0 notatime h " + t + "\n" : "ODOM 1 2 0.5 0 0 0 " + t + " h " + t + "\n";
  }
  return s;
}

/// Reads the whole log; the number of records it gave.
int read_all(CarmenReader& reader) {
  CarmenRecord r;
  int n = 0;
  while (reader.next(r)) ++n;
  return n;
}

const std::string kLog =
    "# a comment line\n"
    "PARAM robot_use_laser on nohost 0\n"
    "ODOM 1.5 -2.0 0.25 0.3 0.1 0 1232658478.161285 host 1232658478.161285\n" +
    flaser(181, 2.5, "1 2 0.5 3 4 -0.5", "1232658478.261285") +
    "NEFF 12.0 0 pippo 0\n" + flaser(180, 1.0, "0 0 0 0 0 0", "1232658478.361285");

}  // namespace

TEST_CASE("carmen reader parses ODOM, FLASER and PARAM lines from a plain file", "[host][io]") {
  const fs::path p = temp_file("plain.clf");
  write_plain(p, kLog);
  CarmenReader reader;
  REQUIRE(reader.open(p));
  CarmenRecord r;
  REQUIRE(reader.next(r));
  CHECK(r.kind == CarmenKind::kParam);
  CHECK(r.param_name == "robot_use_laser");
  CHECK(r.param_value == "on");
  REQUIRE(reader.next(r));
  CHECK(r.kind == CarmenKind::kOdom);
  CHECK(r.odom.x_m == Approx(1.5));
  CHECK(r.odom.y_m == Approx(-2.0));
  CHECK(r.tv_mps == Approx(0.3));
  CHECK(r.ipc_timestamp.view() == "1232658478.161285");
  CHECK(r.ipc_timestamp.ns == 1232658478161285000LL);
  CHECK(r.line_number == 3);

  REQUIRE(reader.next(r));
  CHECK(r.kind == CarmenKind::kFlaser);
  CHECK(r.line_number == 4);
  CHECK(r.scan.beam_count == 181);
  // 181 beams span -90..+90 deg exactly.
  CHECK(r.scan.geometry.angle(0) == Approx(-std::numbers::pi / 2));
  CHECK(r.scan.geometry.angle(180) == Approx(std::numbers::pi / 2));
  CHECK(r.scan.range_m[10] == Approx(2.5f));
  CHECK(r.scan.code[10] == kBeamValid);
  CHECK(r.pose.x_m == 1.0);
  CHECK(r.pose.th_rad == Approx(0.5));
  CHECK(r.odom.x_m == 3.0);
  CHECK(r.odom.th_rad == Approx(-0.5));
  CHECK(r.scan.stamp_ns == 1232658478261285000LL);
  // The recorded byte ranges point at the line and its six pose fields.
  const std::string line = kLog.substr(r.line_offset, r.line_length);
  CHECK(line.rfind("FLASER 181", 0) == 0);
  CHECK(line.back() == '\n');
  CHECK(line.substr(r.pose_fields_begin, r.pose_fields_end - r.pose_fields_begin) == "1 2 0.5 3 4 -0.5");

  REQUIRE(reader.next(r));  // NEFF skipped
  CHECK(r.kind == CarmenKind::kFlaser);
  CHECK(r.scan.beam_count == 180);
  // Default convention for 180 beams: 1 deg steps from -90 deg.
  CHECK(r.scan.geometry.angle_step_rad == Approx(std::numbers::pi / 180));
  CHECK_FALSE(reader.next(r));
  CHECK(reader.issue_count() == 0);
  CHECK(reader.flaser_count() == 2);
  CHECK(reader.odom_count() == 1);
}

TEST_CASE("carmen reader reads gzip by content and applies the beam settings", "[host][io]") {
  const fs::path p = temp_file("log_without_gz_suffix");
  std::string text = "FLASER 4 1.0 50.0 81.91 0.001 0 0 0 0 0 0 10.5 h 10.5\n";
  write_gz(p, text);
  CarmenSettings s;
  s.angles = BeamAngleConvention::kEvenSpread;
  CarmenReader reader(s);
  REQUIRE(reader.open(p));
  CarmenRecord r;
  REQUIRE(reader.next(r));
  CHECK(r.scan.code[0] == kBeamValid);
  CHECK(r.scan.code[1] == kBeamNoReturn);  // 50 m counts as no return by default
  CHECK(r.scan.code[2] == kBeamNoReturn);
  CHECK(r.scan.code[3] == kBeamOutOfRange);
  CHECK(r.scan.geometry.angle(3) == Approx(std::numbers::pi / 2));  // even spread: last beam at +90
  CHECK(r.ipc_timestamp.ns == 10'500'000'000LL);

  CarmenSettings s2;
  s2.no_return_threshold_m = 60.0;
  CarmenReader reader2(s2);
  REQUIRE(reader2.open(p));
  REQUIRE(reader2.next(r));
  CHECK(r.scan.code[1] == kBeamValid);
  CHECK(r.scan.code[2] == kBeamNoReturn);
  CHECK(r.scan.geometry.angle_step_rad == Approx(std::numbers::pi / 4));  // CARMEN step 180/n
}

TEST_CASE("carmen reader marks 0.5 deg scans as interlaced sweeps, 1 deg scans not", "[host][io]") {
  const fs::path p = temp_file("interlace.clf");
  write_plain(p, flaser(361, 2.0, "0 0 0 0 0 0", "1.0") + flaser(360, 2.0, "0 0 0 0 0 0", "1.2") +
                     flaser(181, 2.0, "0 0 0 0 0 0", "1.4") + flaser(180, 2.0, "0 0 0 0 0 0", "1.6"));
  CarmenSettings s;
  s.half_degree_interlace_s = 0.0133;
  CarmenReader reader(s);
  REQUIRE(reader.open(p));
  CarmenRecord r;
  for (const double want : {0.0133, 0.0133, 0.0, 0.0}) {
    REQUIRE(reader.next(r));
    INFO(r.scan.beam_count << " beams");
    CHECK(r.scan.geometry.interlace_delay_s == want);
  }
  CarmenReader off{CarmenSettings{}};  // off by default
  REQUIRE(off.open(p));
  REQUIRE(off.next(r));
  CHECK(r.scan.geometry.interlace_delay_s == 0.0);
}

TEST_CASE("carmen reader reports malformed lines with file and line number and keeps going", "[host][io]") {
  const fs::path p = temp_file("broken.clf");
  write_plain(p,
              "FLASER 3 1.0 2.0 0 0 0 0 0 0 1.0 h 1.0\n"          // too few fields
              "FLASER 2 1.0 abc 0 0 0 0 0 0 2.0 h 2.0\n"          // bad range
              "ODOM 1 2 3 0 0 0 notatime h 3.0\n"                 // bad timestamp
              "ODOM 1 2 0.5 0 0 0 4.0 h 4.0\n"                    // good
              "ODOM 1 2 0.5 0 0 0 1.5e-3 h 1.5e-3\n");           // good: exponent stamp (GMapping logs)
  CarmenReader reader;
  REQUIRE(reader.open(p));
  CarmenRecord r;
  REQUIRE(reader.next(r));
  CHECK(r.kind == CarmenKind::kOdom);
  CHECK(r.line_number == 4);
  REQUIRE(reader.next(r));
  CHECK(r.ipc_timestamp.ns == 1'500'000);
  CHECK(r.ipc_timestamp.view() == "1.5e-3");
  CHECK_FALSE(reader.next(r));
  REQUIRE(reader.issue_count() == 3);
  CHECK(reader.issues()[0].line_number == 1);
  CHECK(reader.issues()[1].line_number == 2);
  CHECK(reader.issues()[2].line_number == 3);
  const std::string msg = reader.issues()[1].to_string();
  CHECK(msg.find("broken.clf:2:") != std::string::npos);
  CHECK(msg.find("abc") != std::string::npos);
  CHECK(reader.issues()[2].message.find("ipc_timestamp") != std::string::npos);
  // 3 of 5 lines: a short log is refused at its end (its good records were read).
  CHECK(reader.refused());
  CHECK(reader.error().find("3 of 5 lines malformed (60.0 %)") != std::string::npos);
}

TEST_CASE("carmen reader: a log with 1 % malformed lines is read, the lines skipped and counted", "[host][io]") {
  const fs::path p = temp_file("one_percent.clf");
  write_plain(p, odom_log(2000, [](int n) { return n % 100 == 17; }));  // lines 17, 117, ..., 1917
  CarmenReader reader;
  REQUIRE(reader.open(p));
  CHECK(read_all(reader) == 1980);
  CHECK_FALSE(reader.refused());
  CHECK(reader.error().empty());
  CHECK(reader.lines() == 2000);
  CHECK(reader.issue_count() == 20);
  CHECK(reader.bad_line_count() == 20);
  REQUIRE(reader.issues().size() == 20);
  CHECK(reader.issues().front().line_number == 17);
  CHECK(reader.issues().back().line_number == 1917);
}

TEST_CASE("carmen reader refuses a log with 20 % malformed lines, naming the share and the first", "[host][io]") {
  const fs::path p = temp_file("twenty_percent.clf");
  write_plain(p, odom_log(2000, [](int n) { return n >= 17 && (n - 17) % 5 == 0; }));  // 17, 22, ...
  CarmenReader reader;
  REQUIRE(reader.open(p));
  // Refused once 200 lines are read (37 of them bad): it stops there, no record after.
  CHECK(read_all(reader) == 199 - 37);
  CHECK(reader.refused());
  CHECK(reader.lines() == 200);
  CHECK(reader.bad_line_count() == 37);
  const std::string& e = reader.error();
  INFO(e);
  CHECK(e.rfind(p.string() + ": ", 0) == 0);
  CHECK(e.find("37 of 200 lines malformed (18.5 %), more than max_bad_line_share 0.05") != std::string::npos);
  CHECK(e.find("; first at line 17: bad ipc_timestamp 'notatime'") != std::string::npos);
  CarmenRecord r;
  CHECK_FALSE(reader.next(r));  // and stays so
  // The share is configurable: 1 never refuses.
  CarmenSettings lax;
  lax.max_bad_line_share = 1.0;
  CarmenReader all(lax);
  REQUIRE(all.open(p));
  CHECK(read_all(all) == 2000 - 397);
  CHECK_FALSE(all.refused());
  CHECK(all.issue_count() == 397);
  // Reopening starts the count again.
  REQUIRE(reader.open(p));
  CHECK_FALSE(reader.refused());
  CHECK(reader.error().empty());
}

TEST_CASE("carmen reader: a few bad lines at the start do not refuse a log, the share is checked at the end",
          "[host][io]") {
  // 8 bad lines of the first 10: 4 % of 200 lines when the share is first checked.
  const fs::path start = temp_file("bad_start.clf");
  write_plain(start, odom_log(1000, [](int n) { return n <= 8; }));
  CarmenReader reader;
  REQUIRE(reader.open(start));
  CHECK(read_all(reader) == 992);
  CHECK_FALSE(reader.refused());
  CHECK(reader.issue_count() == 8);
  // A log shorter than 200 lines is judged at its end: 10 of 150 (6.7 %) refused, 3 of 150 not.
  const fs::path shorter = temp_file("short_bad.clf");
  write_plain(shorter, odom_log(150, [](int n) { return n % 15 == 0; }));
  REQUIRE(reader.open(shorter));
  CHECK(read_all(reader) == 140);
  CHECK(reader.refused());
  CHECK(reader.error().find("10 of 150 lines malformed (6.7 %)") != std::string::npos);
  CHECK(reader.error().find("first at line 15:") != std::string::npos);
  write_plain(shorter, odom_log(150, [](int n) { return n % 50 == 0; }));
  REQUIRE(reader.open(shorter));
  CHECK(read_all(reader) == 147);
  CHECK_FALSE(reader.refused());
}

TEST_CASE("carmen reader fails clearly on a missing file", "[host][io]") {
  CarmenReader reader;
  CHECK_FALSE(reader.open("/nonexistent/dir/log.clf.gz"));
  CHECK(reader.error().find("/nonexistent/dir/log.clf.gz") != std::string::npos);
}

TEST_CASE("carmen reader parses ROBOTLASER1 lines", "[host][io]") {
  const fs::path p = temp_file("robotlaser.clf");
  write_plain(p,
              "ROBOTLASER1 0 -1.5708 3.14159 0.0174533 81.9 0.01 0 3 1.0 2.0 3.0 0 "
              "1.1 2.1 0.1 1.0 2.0 0.1 0.2 0.05 0 0 0 77.25 host 77.25\n");
  CarmenReader reader;
  REQUIRE(reader.open(p));
  CarmenRecord r;
  REQUIRE(reader.next(r));
  CHECK(r.kind == CarmenKind::kRobotLaser);
  CHECK(r.scan.beam_count == 3);
  CHECK(r.scan.range_m[2] == Approx(3.0f));
  CHECK(r.scan.geometry.angle_min_rad == Approx(-1.5708));
  CHECK(r.scan.geometry.angle_step_rad == Approx(0.0174533));
  CHECK(r.pose.x_m == Approx(1.1));
  CHECK(r.odom.x_m == Approx(1.0));
  CHECK(r.tv_mps == Approx(0.2));
  CHECK(r.ipc_timestamp.ns == 77'250'000'000LL);
  CHECK(reader.issue_count() == 0);
}

TEST_CASE("carmen reader picks the laser offset: given, PARAM, file name", "[host][io]") {
  CHECK(laser_offset_from_file_name("/x/fr079.clf.gz") == Approx(-0.04));
  CHECK(laser_offset_from_file_name("/x/freiburg-079-corrected.log.gz") == Approx(-0.04));
  CHECK(laser_offset_from_file_name("/x/fr-clinic.clf.gz") == Approx(0.22));
  CHECK(laser_offset_from_file_name("/x/aces.clf.gz") == 0.0);

  const fs::path p = temp_file("fr079_like.clf");
  write_plain(p, "PARAM robot_frontlaser_offset 0.1 nohost 0\nODOM 0 0 0 0 0 0 1.0 h 1.0\n");
  {
    CarmenReader reader;
    REQUIRE(reader.open(p));
    CHECK(reader.laser_offset_x_m() == Approx(-0.04));  // file name before any PARAM
    CarmenRecord r;
    while (reader.next(r)) {
    }
    CHECK(reader.laser_offset_x_m() == Approx(0.1));
    CHECK(reader.laser_offset_source() == "PARAM");
  }
  {
    CarmenSettings s;
    s.laser_offset_x_m = 0.3;
    CarmenReader reader(s);
    REQUIRE(reader.open(p));
    CarmenRecord r;
    while (reader.next(r)) {
    }
    CHECK(reader.laser_offset_x_m() == Approx(0.3));
    CHECK(reader.laser_offset_source() == "given");
  }
}

TEST_CASE("carmen reader stamps parse exactly", "[host][io]") {
  std::int64_t ns = 0;
  REQUIRE(parse_stamp_ns("976052857.337530", ns));
  CHECK(ns == 976052857337530000LL);
  REQUIRE(parse_stamp_ns("0.5", ns));
  CHECK(ns == 500000000LL);
  REQUIRE(parse_stamp_ns("12", ns));
  CHECK(ns == 12000000000LL);
  CHECK_FALSE(parse_stamp_ns("1.2.3", ns));
  CHECK_FALSE(parse_stamp_ns("", ns));
}

TEST_CASE("carmen reader reads the real ACES and FR clinic logs without issues", "[host][io][data]") {
  const fs::path aces = splam::test::shared_file_or_skip("carmen/aces.clf.gz");
  CarmenReader reader;
  REQUIRE(reader.open(aces));
  CarmenRecord r;
  std::uint64_t flaser = 0, no_return = 0, beams = 0;
  std::int64_t last_ns = 0;
  bool monotonic = true;
  while (reader.next(r)) {
    if (r.kind != CarmenKind::kFlaser) continue;
    ++flaser;
    for (std::uint32_t i = 0; i < r.scan.beam_count; ++i) no_return += r.scan.code[i] == kBeamNoReturn;
    beams += r.scan.beam_count;
    monotonic = monotonic && r.scan.stamp_ns >= last_ns;
    last_ns = r.scan.stamp_ns;
  }
  CHECK(reader.issue_count() == 0);
  CHECK(flaser == 7374);
  CHECK(reader.odom_count() == 7375);
  CHECK(monotonic);
  CHECK(no_return > 0);
  CHECK(no_return < beams / 2);

  const fs::path clinic = splam::test::shared_file_or_skip("carmen/fr-clinic.clf.gz");
  CarmenReader reader2;
  REQUIRE(reader2.open(clinic));
  std::uint64_t n180 = 0, n181 = 0;
  while (reader2.next(r)) {
    if (r.kind != CarmenKind::kFlaser) continue;
    n180 += r.scan.beam_count == 180;
    n181 += r.scan.beam_count == 181;
  }
  CHECK(reader2.issue_count() == 0);
  CHECK(n180 == 5169);
  CHECK(n181 == 1748);
  CHECK(reader2.laser_offset_x_m() == Approx(0.22));
}

TEST_CASE("carmen reader reads every GMapping-corrected log without issues", "[host][io][data]") {
  for (const char* name : {"acapulco", "aces", "edmonton", "fhw", "freiburg-079"}) {
    const fs::path p = splam::test::shared_file_or_skip(std::string("carmen/gmapping-corrected/") + name +
                                                        "-corrected.log.gz");
    CarmenReader reader;
    REQUIRE(reader.open(p));
    CarmenRecord r;
    std::uint64_t params = 0;
    while (reader.next(r)) params += r.kind == CarmenKind::kParam;
    INFO(name << ": " << (reader.issues().empty() ? std::string() : reader.issues().front().to_string()));
    CHECK(reader.issue_count() == 0);
    CHECK(reader.flaser_count() > 300);
    if (std::string(name) == "freiburg-079") {
      CHECK(reader.laser_offset_x_m() == Approx(-0.04));
      CHECK(reader.laser_offset_source() == "PARAM");
    }
  }
}
