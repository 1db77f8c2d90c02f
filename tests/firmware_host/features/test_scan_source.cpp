// splam-features' scan files: the kind told by the content, gzip or not; CARMEN --index; a SCIP
// reply with or without a PP reply in front.
#include <catch2/catch.hpp>

#include <unistd.h>

#include <cmath>
#include <filesystem>
#include <memory>
#include <numbers>
#include <string>

#include "drivers/scip/scip_codec.hpp"
#include "firmware_host/features/scan_source.hpp"
#include "scan_files.hpp"
#include "tests/support/shared_data.hpp"

using splam::core::LaserScan;
namespace sf = splam::host::features;

namespace {

std::filesystem::path temp_dir(const char* what) {
  const auto dir = std::filesystem::temp_directory_path() / (std::string("splam_") + what + "_" + std::to_string(::getpid()));
  std::filesystem::create_directories(dir);
  return dir;
}

bool same_scan(const LaserScan& a, const LaserScan& b) {
  if (a.beam_count != b.beam_count || a.geometry.angle_min_rad != b.geometry.angle_min_rad ||
      a.geometry.angle_step_rad != b.geometry.angle_step_rad)
    return false;
  for (std::uint32_t i = 0; i < a.beam_count; ++i)
    if (a.range_m[i] != b.range_m[i] || a.code[i] != b.code[i]) return false;
  return true;
}

// A PP reply as the URG-04LX sends it, with the given front step (checksums computed).
std::string pp_reply(int front_step) {
  std::string out = "PP\n00P\n";
  for (const std::string& field : {std::string("MODL:URG-04LX(Hokuyo Automatic Co.,Ltd.)"), std::string("DMIN:20"),
                                  std::string("DMAX:5600"), std::string("ARES:1024"), std::string("AMIN:44"),
                                  std::string("AMAX:725"), "AFRT:" + std::to_string(front_step),
                                  std::string("SCAN:600")})
    out += field + ";" + splam::drivers::scip::checksum(field) + "\n";
  return out + "\n";
}

}  // namespace

TEST_CASE("a CARMEN log is read plain or gzip, its N-th laser line by index", "[features][tool]") {
  const auto dir = temp_dir("scan_source_carmen");
  const std::string log = splam::test::box_room_log();
  splam::test::write_file(dir / "box.clf", log);
  splam::test::write_gzip(dir / "box.clf.gz", log);
  auto plain = std::make_unique<LaserScan>();
  auto gz = std::make_unique<LaserScan>();
  for (int index : {0, 1}) {
    INFO("index " << index);
    sf::ScanFileInfo info;
    std::string error;
    sf::ScanFileKind kind = sf::ScanFileKind::kScip;
    REQUIRE(sf::scan_file_kind(dir / "box.clf.gz", kind, error));
    CHECK(kind == sf::ScanFileKind::kCarmen);
    REQUIRE(sf::load_scan_file(dir / "box.clf", index, *plain, info, error));
    CHECK(info.kind == sf::ScanFileKind::kCarmen);
    CHECK(info.scans_seen == index + 1);
    REQUIRE(sf::load_scan_file(dir / "box.clf.gz", index, *gz, info, error));
    CHECK(same_scan(*plain, *gz));
    REQUIRE(plain->beam_count == 180u);
    // Beam 90 looks straight ahead: the front wall, 2 m in the first scan and 3 m in the second.
    CHECK(plain->range_m[90] == Approx(index == 0 ? 2.0 : 3.0).margin(1e-4));
    CHECK(plain->geometry.angle_min_rad == Approx(-std::numbers::pi / 2));
    CHECK(plain->geometry.angle_step_rad == Approx(std::numbers::pi / 180));
  }
  // The reader takes the caller's [carmen] settings: with a no-return threshold of 1.8 m the front
  // wall's 2 m beams read as nothing hit, the side walls' 1.5 m beams stay valid.
  sf::ScanFileInfo info;
  std::string error;
  splam::host::io::CarmenSettings near;
  near.no_return_threshold_m = 1.8;
  REQUIRE(sf::load_scan_file(dir / "box.clf", 0, *plain, info, error, near));
  CHECK(plain->code[90] == splam::core::kBeamNoReturn);
  CHECK(plain->code[0] == splam::core::kBeamValid);
  REQUIRE(sf::load_scan_file(dir / "box.clf", 0, *plain, info, error));
  CHECK(plain->code[90] == splam::core::kBeamValid);
  // Past the last laser line, and a file that is neither: refused with the file named.
  CHECK_FALSE(sf::load_scan_file(dir / "box.clf", 2, *plain, info, error));
  CHECK(error.find("box.clf") != std::string::npos);
  CHECK(error.find("no index 2") != std::string::npos);
  splam::test::write_file(dir / "empty.bin", "");
  CHECK_FALSE(sf::load_scan_file(dir / "empty.bin", 0, *plain, info, error));
  CHECK(error.find("empty.bin") != std::string::npos);
  std::filesystem::remove_all(dir);
}

TEST_CASE("a raw SCIP reply is read plain or gzip, with the PP reply's geometry or the URG-04LX's known one",
          "[features][tool][shared]") {
  const auto capture = splam::test::shared_file_or_skip("scip/urg04lx-ug01-gd-0044-0725-01.bin");
  const auto dir = temp_dir("scan_source_scip");
  const std::string bytes = splam::test::read_bytes(capture);
  splam::test::write_gzip(dir / "capture.bin.gz", bytes);
  splam::test::write_file(dir / "pp_real.bin", pp_reply(384) + bytes);
  splam::test::write_file(dir / "pp_front394.bin", pp_reply(394) + bytes);
  splam::test::write_gzip(dir / "pp_front394.bin.gz", pp_reply(394) + bytes);

  auto raw = std::make_unique<LaserScan>();
  auto other = std::make_unique<LaserScan>();
  sf::ScanFileInfo info;
  std::string error;
  // Without a PP reply: steps 44..725 of 1024, front 384.
  REQUIRE(sf::load_scan_file(capture, 0, *raw, info, error));
  CHECK(info.kind == sf::ScanFileKind::kScip);
  CHECK(info.geometry.find("URG-04LX defaults") != std::string::npos);
  REQUIRE(raw->beam_count == 682u);
  const double step = 2 * std::numbers::pi / 1024;
  CHECK(raw->geometry.angle_step_rad == Approx(step));
  CHECK(raw->geometry.angle_min_rad == Approx((44 - 384) * step));
  REQUIRE(sf::load_scan_file(dir / "capture.bin.gz", 0, *other, info, error));
  CHECK(same_scan(*raw, *other));
  // The real PP reply gives the same geometry, now from the reply.
  REQUIRE(sf::load_scan_file(dir / "pp_real.bin", 0, *other, info, error));
  CHECK(info.geometry.find("PP reply") != std::string::npos);
  CHECK(same_scan(*raw, *other));
  // A PP reply with another front step turns every beam by 10 steps, gzip or not.
  for (const char* f : {"pp_front394.bin", "pp_front394.bin.gz"}) {
    INFO(f);
    REQUIRE(sf::load_scan_file(dir / f, 0, *other, info, error));
    CHECK(other->geometry.angle_min_rad == Approx((44 - 394) * step));
    CHECK(other->beam_count == raw->beam_count);
    CHECK(other->range_m[300] == raw->range_m[300]);
  }
  // Only one scan in the capture.
  CHECK_FALSE(sf::load_scan_file(capture, 1, *other, info, error));
  CHECK(error.find("no index 1") != std::string::npos);
  std::filesystem::remove_all(dir);
}
