#pragma once
// Small scan files written by the tests themselves: a CARMEN log of a box room (plain or gzip),
// and gzip copies of any bytes.
#include <zlib.h>

#include <cmath>
#include <cstdio>
#include <filesystem>
#include <fstream>
#include <numbers>
#include <string>

namespace splam::test {

/// A FLASER line of 180 beams (1 deg from -90 deg) in a box room: a wall `front_m` ahead, side
/// walls 1.5 m to either side; ranges beyond 8 m are written as the no-return 81.91 m.
inline std::string flaser_box_line(double front_m, double t_s) {
  std::string line = "FLASER 180";
  char buf[64];
  for (int i = 0; i < 180; ++i) {
    const double a = (-90.0 + i) * std::numbers::pi / 180.0;
    double r = 81.91;
    if (std::cos(a) > 1e-9) r = std::min(r, front_m / std::cos(a));
    if (std::abs(std::sin(a)) > 1e-9) r = std::min(r, 1.5 / std::abs(std::sin(a)));
    if (r > 8.0) r = 81.91;
    std::snprintf(buf, sizeof buf, " %.3f", r);
    line += buf;
  }
  std::snprintf(buf, sizeof buf, " 0 0 0 0 0 0 %.6f test %.6f\n", t_s, t_s);
  return line + buf;
}

/// A CARMEN log of two laser scans: front wall 2 m (index 0) and 3 m (index 1), ODOM lines between.
inline std::string box_room_log() {
  return "# box room for the splam-features tests\n"
         "ODOM 0 0 0 0 0 0 1.000000 test 1.000000\n" +
         flaser_box_line(2.0, 1.0) + "ODOM 0 0 0 0 0 0 1.100000 test 1.100000\n" + flaser_box_line(3.0, 1.2);
}

inline void write_file(const std::filesystem::path& path, const std::string& bytes) {
  std::ofstream out(path, std::ios::binary);
  out << bytes;
}

inline void write_gzip(const std::filesystem::path& path, const std::string& bytes) {
  gzFile f = gzopen(path.c_str(), "wb");
  gzwrite(f, bytes.data(), static_cast<unsigned>(bytes.size()));
  gzclose(f);
}

inline std::string read_bytes(const std::filesystem::path& path) {
  std::ifstream in(path, std::ios::binary);
  return std::string((std::istreambuf_iterator<char>(in)), std::istreambuf_iterator<char>());
}

}  // namespace splam::test
