// [carmen]: how splam-offline reads CARMEN logs (firmware_host/io/carmen_log.hpp). Flags of
// splam-offline override these.
#include <numbers>

#include "firmware_host/config/config.hpp"

namespace splam::host {

void read_section(TableReader& t, io::CarmenSettings& out) {
  std::string angles = out.angles == io::BeamAngleConvention::kCarmenStep ? "carmen" : "even";
  t.get_choice("beam_angles", angles, {"carmen", "even"});
  out.angles = angles == "carmen" ? io::BeamAngleConvention::kCarmenStep : io::BeamAngleConvention::kEvenSpread;
  t.get("no_return_threshold_m", out.no_return_threshold_m, 1.0, 1000.0);
  t.get("range_min_m", out.range_min_m, 0.0, 1.0);
  t.get("laser_latency_s", out.laser_latency_s, 0.0, 1.0);
  t.get("laser_latency_max_s", out.laser_latency_max_s, 0.0, 0.6);
  t.get("half_degree_interlace_s", out.half_degree_interlace_s, 0.0, 0.1);
  t.get("max_bad_line_share", out.max_bad_line_share, 0.0, 1.0);
  double fov_deg = out.fov_rad * 180.0 / std::numbers::pi;
  t.get("fov_deg", fov_deg, 1.0, 360.0);
  out.fov_rad = fov_deg * std::numbers::pi / 180.0;
  if (t.has("laser_offset_x_m")) {  // absent: PARAM line, else the file name
    double v = 0.0;
    t.get("laser_offset_x_m", v, -2.0, 2.0);
    out.laser_offset_x_m = v;
  }
}

}  // namespace splam::host
