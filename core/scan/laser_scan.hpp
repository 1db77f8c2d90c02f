#pragma once
// One laser scan as every layer sees it: the SCIP driver fills it from the sensor, the CARMEN
// reader from a log, the emulator's truth from ray casting, and the feature extractor reads it.
// Fixed capacity, so a scan moves through the rings without touching the heap.
#include <array>
#include <cstddef>
#include <cstdint>

namespace splam::core {

/// More than any sensor here needs: URG-04LX 769 steps, CARMEN logs at most 361 beams.
inline constexpr std::size_t kMaxBeams = 1440;

/// Per-beam status. 0 is a valid range; 1..19 keep the URG-04LX's own error code (a range below
/// 20 mm is a code, never a distance); the named codes below are this project's.
enum BeamCode : std::uint8_t {
  kBeamValid = 0,
  kBeamNoReturn = 250,    // nothing hit (SCIP 0, CARMEN's fixed max-range value)
  kBeamOutOfRange = 251,  // outside [range_min_m, range_max_m]
};

struct ScanGeometry {
  double angle_min_rad = 0.0;   // angle of beam 0 in the sensor frame (x forward, y left)
  double angle_step_rad = 0.0;  // signed step between consecutive beams (the paper's alpha)
  double range_min_m = 0.0;
  double range_max_m = 0.0;
  double beam_period_s = 0.0;   // time between consecutive beams (motion skew); 0 if unknown
  double interlace_delay_s = 0.0;  // odd beams swept this long after the even ones (a SICK LMS at
                                   // 0.5 deg interlaces two 1 deg sweeps); 0 = one sweep

  double angle(std::size_t i) const { return angle_min_rad + angle_step_rad * static_cast<double>(i); }
};

struct LaserScan {
  ScanGeometry geometry;
  std::uint32_t beam_count = 0;
  std::int64_t stamp_ns = 0;      // host time of beam 0
  std::uint64_t sequence = 0;     // running scan number from the source
  std::array<float, kMaxBeams> range_m{};
  std::array<std::uint8_t, kMaxBeams> code{};  // BeamCode or a sensor error code

  bool valid(std::size_t i) const { return code[i] == kBeamValid; }
};

}  // namespace splam::core
