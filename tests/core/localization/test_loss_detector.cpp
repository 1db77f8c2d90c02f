#include <catch2/catch.hpp>

#include "core/features/feature_params.hpp"
#include "core/localization/localizer.hpp"
#include "core/localization/loss_detector.hpp"
#include "core/map/feature_map.hpp"

using namespace splam::core;

namespace {

LocalizationResult result(LocStatus status, int observed, int matched) {
  LocalizationResult r;
  r.status = status;
  r.observed = observed;
  r.matched = matched;
  return r;
}

}  // namespace

TEST_CASE("loss detector: scans that stop matching while they see structure make it lost", "[core][localization]") {
  const Localizer loc(FeatureParams{}, LocalizerParams{}, MapParams{});  // an empty map: no young share
  LossDetectorParams p;
  p.disagree_scans = 6;
  LossDetector d(p);
  CHECK_FALSE(d.update(loc, result(LocStatus::kInitialized, 5, 0)).lost);
  // Five scans kept the prediction with five features seen, then one matched: no loss.
  for (int i = 0; i < 5; ++i) CHECK_FALSE(d.update(loc, result(LocStatus::kPredictionOnly, 5, 0)).lost);
  CHECK_FALSE(d.update(loc, result(LocStatus::kLocalized, 5, 4)).lost);
  // Under min_matched_ratio (1 of 5 < 0.25) counts as disagreeing too: six in a row is lost.
  LossVerdict v;
  for (int i = 0; i < 5; ++i) {
    v = d.update(loc, result(LocStatus::kLocalized, 5, 1));
    CHECK_FALSE(v.lost);
    CHECK(v.disagrees);
  }
  v = d.update(loc, result(LocStatus::kLocalized, 5, 1));
  CHECK(v.lost);
  CHECK(v.newly_lost);
  CHECK(v.cause == LossCause::kDisagreement);
  // It stays lost (said once) until reset().
  v = d.update(loc, result(LocStatus::kLocalized, 5, 5));
  CHECK(v.lost);
  CHECK_FALSE(v.newly_lost);
  d.reset();
  CHECK_FALSE(d.update(loc, result(LocStatus::kLocalized, 5, 5)).lost);
  CHECK(d.max_disagree_streak() == 6);
}

TEST_CASE("loss detector: no structure is no disagreement, but a long starvation is a loss", "[core][localization]") {
  const Localizer loc(FeatureParams{}, LocalizerParams{}, MapParams{});
  LossDetectorParams p;
  p.starved_scans = 40;
  LossDetector d(p);
  LossVerdict v;
  // A featureless stretch (one feature seen, under min_observed): prediction only, not a disagreement.
  for (int i = 0; i < 39; ++i) {
    v = d.update(loc, result(LocStatus::kPredictionOnly, 1, 0));
    CHECK_FALSE(v.disagrees);
    CHECK_FALSE(v.lost);
  }
  v = d.update(loc, result(LocStatus::kPredictionOnly, 1, 0));
  CHECK(v.lost);
  CHECK(v.cause == LossCause::kStarved);
  CHECK(v.starved_streak == 40);
}
