// [relocalization]: knowing when the localizer is lost and finding the robot again with the global
// matcher (core/localization/loss_detector.hpp, core/relocalization/).
#include "firmware_host/config/config.hpp"

namespace splam::host {

void read_section(TableReader& t, core::LossDetectorParams& p) {
  t.get("enabled", p.enabled);
  t.get("min_observed", p.min_observed, 1, 1000);
  t.get("min_matched_ratio", p.min_matched_ratio, 0.0, 1.0);
  t.get("disagree_scans", p.disagree_scans, 1, 10000);
  t.get("starved_scans", p.starved_scans, 1, 100000);
  t.get("young_share", p.young_share, 0.0, 1.0);
  t.get("min_young_points", p.min_young_points, 0, 100000);
}

}  // namespace splam::host
