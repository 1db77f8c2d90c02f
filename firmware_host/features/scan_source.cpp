#include "firmware_host/features/scan_source.hpp"

#include <zlib.h>

#include <cctype>
#include <cmath>
#include <cstdlib>
#include <memory>
#include <numbers>
#include <string_view>
#include <vector>

#include "drivers/scip/scip_codec.hpp"
#include "firmware_host/io/carmen_log.hpp"

namespace splam::host::features {
namespace {

// The whole (decompressed) content; zlib reads plain files too.
bool read_all(const std::filesystem::path& path, std::string& out, std::string& error) {
  gzFile f = gzopen(path.c_str(), "rb");
  if (!f) {
    error = path.string() + ": cannot open";
    return false;
  }
  char buf[1 << 16];
  int n = 0;
  while ((n = gzread(f, buf, sizeof buf)) > 0) out.append(buf, static_cast<std::size_t>(n));
  const bool bad = n < 0;
  gzclose(f);
  if (bad) error = path.string() + ": read error (corrupt gzip?)";
  return !bad;
}

int pp_int(const drivers::scip::Reply& r, std::string_view key, int fallback) {
  const std::string_view v = r.value(key);
  if (v.empty()) return fallback;
  return std::atoi(std::string(v).c_str());
}

bool load_scip(const std::filesystem::path& path, const std::string& bytes, int index, core::LaserScan& scan,
               ScanFileInfo& info, std::string& error) {
  namespace scip = drivers::scip;
  // URG-04LX defaults (its PP reply): used unless the bytes hold a PP reply.
  int ares = 1024, afrt = 384, dmin = 20, dmax = 5600, rpm = 600;
  bool have_pp = false;
  auto parser = std::make_unique<scip::ReplyParser>();
  std::vector<std::uint32_t> values(core::kMaxBeams * 2);
  std::span<const char> rest(bytes.data(), bytes.size());
  int scans = 0;
  while (!rest.empty()) {
    scip::Reply r;
    bool got = false;
    const std::size_t used = parser->push(rest, &r, &got);
    rest = rest.subspan(used);
    if (!got) {
      if (used == 0) break;
      continue;
    }
    if (r.echo.command == scip::Command::kPP) {
      ares = pp_int(r, "ARES", ares);
      afrt = pp_int(r, "AFRT", afrt);
      dmin = pp_int(r, "DMIN", dmin);
      dmax = pp_int(r, "DMAX", dmax);
      rpm = pp_int(r, "SCAN", rpm);
      have_pp = true;
      continue;
    }
    if (!scip::is_scan_command(r.echo.command) || !r.echo.has_scan_params) continue;
    if (r.echo.scan.value_count() > values.size()) continue;
    const std::size_t n = scip::decode_scan_values(r, values);
    if (n == 0) continue;
    if (scans++ != index) continue;
    if (n > core::kMaxBeams) {
      error = path.string() + ": scan " + std::to_string(index) + " has " + std::to_string(n) +
              " beams, more than kMaxBeams";
      return false;
    }
    const int cluster = std::max(1, r.echo.scan.cluster);
    const double step = 2.0 * std::numbers::pi / ares;
    scan.geometry.angle_step_rad = step * cluster;
    scan.geometry.angle_min_rad = (r.echo.scan.start + (cluster - 1) / 2.0 - afrt) * step;
    scan.geometry.range_min_m = dmin * 1e-3;
    scan.geometry.range_max_m = dmax * 1e-3;
    scan.geometry.beam_period_s = cluster * 60.0 / (rpm * static_cast<double>(ares));
    scan.beam_count = static_cast<std::uint32_t>(n);
    scan.stamp_ns = static_cast<std::int64_t>(r.timestamp_ms) * 1000000;
    scan.sequence = static_cast<std::uint64_t>(index);
    for (std::size_t i = 0; i < n; ++i) {
      const std::uint32_t v = values[i];
      if (v == 0) {
        scan.range_m[i] = 0.0f;
        scan.code[i] = core::kBeamNoReturn;
      } else if (v < static_cast<std::uint32_t>(dmin)) {
        scan.range_m[i] = 0.0f;  // an error code, never a distance
        scan.code[i] = static_cast<std::uint8_t>(v);
      } else {
        scan.range_m[i] = static_cast<float>(v * 1e-3);
        scan.code[i] = v > static_cast<std::uint32_t>(dmax) ? core::kBeamOutOfRange : core::kBeamValid;
      }
    }
    info.kind = ScanFileKind::kScip;
    info.scans_seen = scans;
    info.geometry = std::string(have_pp ? "PP reply" : "URG-04LX defaults") + ": steps " +
                    std::to_string(r.echo.scan.start) + ".." + std::to_string(r.echo.scan.end) + " of " +
                    std::to_string(ares) + ", front " + std::to_string(afrt);
    return true;
  }
  error = path.string() + ": " + (scans == 0 ? std::string("no valid SCIP scan reply")
                                             : "only " + std::to_string(scans) + " scan replies, no index " +
                                                   std::to_string(index));
  return false;
}

}  // namespace

bool looks_like_scip(const std::string& first) {
  // A SCIP reply opens with its echo: two capital letters and parameters, no spaces; a CARMEN log
  // with a word (FLASER, ODOM, PARAM, ...) and spaces, or a '#' comment.
  const std::size_t eol = first.find('\n');
  const std::string_view line(first.data(), eol == std::string::npos ? first.size() : eol);
  if (line.size() < 2 || line.size() > 40) return false;
  if (!std::isupper(static_cast<unsigned char>(line[0])) || !std::isupper(static_cast<unsigned char>(line[1])))
    return false;
  return line.find(' ') == std::string_view::npos;
}

bool scan_file_kind(const std::filesystem::path& path, ScanFileKind& kind, std::string& error) {
  gzFile f = gzopen(path.c_str(), "rb");
  if (!f) {
    error = path.string() + ": cannot open";
    return false;
  }
  char buf[256];
  const int n = gzread(f, buf, sizeof buf);
  gzclose(f);
  if (n <= 0) {
    error = path.string() + ": empty or unreadable";
    return false;
  }
  kind = looks_like_scip(std::string(buf, static_cast<std::size_t>(n))) ? ScanFileKind::kScip : ScanFileKind::kCarmen;
  return true;
}

bool load_scan_file(const std::filesystem::path& path, int index, core::LaserScan& scan, ScanFileInfo& info,
                    std::string& error, const io::CarmenSettings& carmen) {
  if (index < 0) {
    error = "--index must be >= 0";
    return false;
  }
  ScanFileKind kind = ScanFileKind::kScip;
  if (!scan_file_kind(path, kind, error)) return false;
  if (kind == ScanFileKind::kScip) {
    std::string bytes;
    if (!read_all(path, bytes, error)) return false;
    return load_scip(path, bytes, index, scan, info, error);
  }
  auto reader = std::make_unique<io::CarmenReader>(carmen);
  if (!reader->open(path)) {
    error = path.string() + ": " + reader->error();
    return false;
  }
  auto rec = std::make_unique<io::CarmenRecord>();
  int scans = 0;
  while (reader->next(*rec)) {
    if (rec->kind != io::CarmenKind::kFlaser && rec->kind != io::CarmenKind::kRobotLaser) continue;
    if (scans++ != index) continue;
    scan = rec->scan;
    scan.sequence = static_cast<std::uint64_t>(index);
    info.kind = ScanFileKind::kCarmen;
    info.scans_seen = scans;
    info.geometry = "CARMEN line " + std::to_string(rec->line_number) + ", " + std::to_string(scan.beam_count) +
                    " beams from " + std::to_string(scan.geometry.angle_min_rad * 180.0 / std::numbers::pi) +
                    " deg, step " + std::to_string(scan.geometry.angle_step_rad * 180.0 / std::numbers::pi) + " deg";
    return true;
  }
  error = path.string() + ": " + (scans == 0 ? std::string("no FLASER or ROBOTLASER1 line")
                                             : "only " + std::to_string(scans) + " laser lines, no index " +
                                                   std::to_string(index));
  return false;
}

}  // namespace splam::host::features
