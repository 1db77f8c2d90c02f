#include "core/localization/loss_detector.hpp"

#include <algorithm>

namespace splam::core {

const char* loss_cause_name(LossCause c) {
  switch (c) {
    case LossCause::kNone: return "none";
    case LossCause::kDisagreement: return "the scans disagree with the map";
    case LossCause::kStarved: return "too little matched for too long";
  }
  return "?";
}

LossDetector::LossDetector(const LossDetectorParams& params)
    : params_(params),
      slots_(static_cast<std::size_t>(std::max(1, params.slot_capacity))),
      points_(static_cast<std::size_t>(std::max(1, params.slot_capacity))) {}

void LossDetector::reset() {
  lost_ = false;
  cause_ = LossCause::kNone;
  disagree_ = 0;
  starved_ = 0;
}

LossVerdict LossDetector::update(const Localizer& loc, const LocalizationResult& r) {
  LossVerdict v;
  // The share of the matched points on features the map gained in the last young_scans scans.
  const int n = loc.matched_slots(slots_, points_);
  const std::uint64_t now = loc.scans();
  int all = 0, young = 0;
  std::uint64_t young_from = now;  // the first scan of the young features matched
  for (int i = 0; i < n; ++i) {
    const MapFeature& f = loc.map().feature(slots_[static_cast<std::size_t>(i)]);
    const int p = points_[static_cast<std::size_t>(i)];
    all += p;
    if (f.first_scan + params_.young_scans >= now) {
      young += p;
      young_from = std::min(young_from, f.first_scan);
    }
  }
  v.young_share = all > 0 ? static_cast<double>(young) / all : 0.0;
  // Not while the whole map is young (the start of a run).
  const bool young_only = now > 2 * params_.young_scans && all >= params_.min_young_points &&
                          v.young_share >= params_.young_share;
  if (r.status == LocStatus::kInitialized) {
    disagree_ = starved_ = 0;
  } else {
    const bool fallback = r.status == LocStatus::kPredictionOnly;
    const bool structure = r.observed >= params_.min_observed;
    const bool few = static_cast<double>(r.matched) < params_.min_matched_ratio * static_cast<double>(r.observed);
    v.disagrees = structure && (fallback || few || young_only);
    if (v.disagrees && disagree_ == 0) since_scan_ = young_only ? young_from : now;
    disagree_ = v.disagrees ? disagree_ + 1 : 0;
    starved_ = fallback ? starved_ + 1 : 0;
    max_disagree_ = std::max(max_disagree_, disagree_);
    max_starved_ = std::max(max_starved_, starved_);
  }
  if (!lost_) {
    if (disagree_ >= params_.disagree_scans) cause_ = LossCause::kDisagreement;
    else if (starved_ >= params_.starved_scans) cause_ = LossCause::kStarved;
    if (cause_ != LossCause::kNone) {
      lost_ = true;
      v.newly_lost = true;
    }
  }
  v.lost = lost_;
  v.cause = cause_;
  v.disagree_streak = disagree_;
  v.starved_streak = starved_;
  return v;
}

}  // namespace splam::core
