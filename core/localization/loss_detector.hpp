#pragma once
// Knowing when the localizer is lost (issue 18): fed the localizer's result at every scan, it says
// "lost" when the scan's features stop agreeing with the map at the predicted pose for several
// scans in a row while the scan does see structure (a kidnap: the map around the prediction is
// there, but what is observed does not fit it), or when too little is matched for too long.
// A scan disagrees when it has at least min_observed features and either the pose solve was not
// taken (prediction only), or fewer than min_matched_ratio of its features were associated, or
// nearly all its matched points lie on features the map gained in the last few scans: after a
// kidnap the first scan's features enter the map at the wrong place and the next scans match
// those alone, consistently (mapping from a wrong pose agrees with itself), never the old map.
// Pure; buffers at construction, update() does not allocate.
#include <cstdint>
#include <vector>

#include "core/localization/localizer.hpp"

namespace splam::core {

struct LossDetectorParams {
  // The daemon watches for a loss and relocalizes with the global matcher only when enabled: off
  // by default while a false loss can still relocalize the robot at a wrong place (corridors
  // seed 4 was put 16 m off in a run without a kidnap; docs/daemon.md).
  bool enabled = false;
  int min_observed = 2;             // features a scan needs for its disagreement to count
  double min_matched_ratio = 0.25;  // matched / observed below this: the scan disagrees
  int disagree_scans = 6;           // consecutive disagreeing scans: lost
  int starved_scans = 40;           // consecutive prediction-only scans, whatever was observed: lost
  std::uint64_t young_scans = 20;   // a map feature first seen this few scans ago is young ...
  double young_share = 0.9;         // ... and a scan whose matched points lie this much on young ones disagrees
                                    // (corridors seed 1, 44 463 scans: at most 0.81 past the start; kidnaps 0.95-1)
  int min_young_points = 20;        // ... counted when it matched at least this many points
  int slot_capacity = 512;          // matched slots examined per scan
};

enum class LossCause : std::uint8_t {
  kNone,
  kDisagreement,  // disagree_scans scans in a row did not fit the map at the prediction
  kStarved,       // starved_scans scans in a row kept the prediction
};
const char* loss_cause_name(LossCause c);

struct LossVerdict {
  bool lost = false;            // lost at this scan (stays set until reset())
  bool newly_lost = false;      // this scan made it lost
  LossCause cause = LossCause::kNone;
  int disagree_streak = 0;
  int starved_streak = 0;
  double young_share = 0.0;     // of this scan's matched points
  bool disagrees = false;       // this scan
};

class LossDetector {
 public:
  explicit LossDetector(const LossDetectorParams& params = {});
  const LossDetectorParams& params() const { return params_; }

  /// Back to localized (after a relocalization, or a reset of the localizer).
  void reset();
  /// [rt] One scan's localization result, right after loc.process*() gave it.
  LossVerdict update(const Localizer& loc, const LocalizationResult& r);
  bool lost() const { return lost_; }
  /// The longest disagreeing streak seen since construction (a margin for tuning).
  int max_disagree_streak() const { return max_disagree_; }
  int max_starved_streak() const { return max_starved_; }
  /// The localizer's scan count at the first scan of the current disagreeing streak (what the
  /// map gained from then on was placed from a wrong pose when the streak ends in a loss).
  std::uint64_t disagree_since_scan() const { return since_scan_; }

 private:
  LossDetectorParams params_;
  std::vector<int> slots_, points_;
  bool lost_ = false;
  LossCause cause_ = LossCause::kNone;
  int disagree_ = 0, starved_ = 0;
  std::uint64_t since_scan_ = 0;
  int max_disagree_ = 0, max_starved_ = 0;
};

}  // namespace splam::core
