#pragma once
// Confirmation of global-matcher answers over a few scans. Each place a scan's hypotheses propose
// becomes a track; at every later scan each track is carried by the odometry since the last one,
// refined on the new scan and scored there (GlobalMatcher::refine/score: the place is tested
// whether or not the new scan's own hypotheses list it), and dropped when it no longer fits. A
// place is confirmed once it has fitted several consecutive scans and every other place still
// alive fits clearly worse; while two places keep fitting equally (identical rooms) it stays
// ambiguous, resolved by moving until one stops fitting, never by chance.
// Pure; a fixed number of tracks, no allocation after construction.
#include <cstdint>
#include <vector>

#include "core/geometry/pose2.hpp"
#include "core/relocalization/global_matcher.hpp"

namespace splam::core {

struct RelocConfirmParams {
  int scans_needed = 3;        // consecutive agreeing scans to confirm
  double agree_m = 0.25;       // a hypothesis within this (and agree_rad) of a carried track agrees
  double agree_rad = 0.1;
  int max_tracks = 8;
  double min_fit = 0.55;       // hypotheses below this start no track
  double keep_fit = 0.8;       // a carried track fitting the new scan worse than this is dropped
};

enum class ConfirmStatus : std::uint8_t {
  kPending,    // not yet enough agreeing scans
  kConfirmed,  // one place fitting scans_needed scans in a row, every other clearly worse
  kAmbiguous,  // two or more places agree over scans_needed scans
};
const char* confirm_status_name(ConfirmStatus s);

struct ConfirmResult {
  ConfirmStatus status = ConfirmStatus::kPending;
  Pose2 T_map_base{};     // the confirmed (or best) track's pose at this scan
  int streak = 0;         // its consecutive agreeing scans
  int tracks = 0;         // places alive
  int agreeing_tracks = 0;  // places with a streak of at least scans_needed
};

class RelocConfirmer {
 public:
  explicit RelocConfirmer(const RelocConfirmParams& params = {});
  void reset();
  /// [rt] One scan: the matcher right after its match() on that scan (its hypotheses, and its
  /// refine/score on that scan's points), and the odometry pose at that scan.
  ConfirmResult add(const GlobalMatcher& gm, const Pose2& T_odom_base);

 private:
  struct Track {
    Pose2 T_map_base{};
    int streak = 0;
    double fit = 0.0;
    bool alive = false;
    bool hit = false;
  };
  RelocConfirmParams params_;
  std::vector<Track> tracks_;
  Pose2 T_odom_last_{};
  bool have_odom_ = false;
};

}  // namespace splam::core
