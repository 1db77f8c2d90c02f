#pragma once
// One laser scan from a file, the kind told by its content (gzip or not): a raw SCIP 2.0 reply
// as the URG-04LX sent it (GD/GS/MD/MS, decoded by drivers/scip/scip_codec.hpp; a PP reply in the
// same bytes gives the geometry, else the URG-04LX's known one: 1024 steps a turn, front 384,
// 20..5600 mm), or a CARMEN log (the N-th FLASER/ROBOTLASER1 line, by firmware_host/io/carmen_log).
#include <filesystem>
#include <string>

#include "core/scan/laser_scan.hpp"
#include "firmware_host/io/carmen_log.hpp"

namespace splam::host::features {

enum class ScanFileKind { kScip, kCarmen };

struct ScanFileInfo {
  ScanFileKind kind = ScanFileKind::kScip;
  int scans_seen = 0;     // scans read up to and including the one returned
  std::string geometry;   // how the beam angles were set (for the report)
};

/// The kind of the file, told by its first (decompressed) bytes. False, with a message naming the
/// file, when it cannot be read or is empty.
bool scan_file_kind(const std::filesystem::path& path, ScanFileKind& kind, std::string& error);

/// Reads scan number `index` (from 0) of the file into scan; a CARMEN log is read with `carmen`
/// (beam angles, no-return threshold: the [carmen] section). False, with a message naming the
/// file and what is wrong, when it cannot.
bool load_scan_file(const std::filesystem::path& path, int index, core::LaserScan& scan, ScanFileInfo& info,
                    std::string& error, const io::CarmenSettings& carmen = {});

/// Tells a SCIP reply from a CARMEN log by the first line of the (decompressed) content.
bool looks_like_scip(const std::string& first_bytes);

}  // namespace splam::host::features
