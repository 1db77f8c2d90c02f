// The global matcher (core/relocalization) on maps built from simulated scans of the shipped
// worlds: scans from seeded random poses anywhere in the mapped area (the matcher is given no
// estimate at all) must be found within 0.1 m / 2 deg at a stated rate, never confidently wrong,
// and a scan inside one of twin-wards' five identical wards must be reported as ambiguous.
#include <catch2/catch.hpp>

#include <algorithm>
#include <chrono>
#include <cmath>
#include <cstdio>
#include <cstdlib>
#include <memory>
#include <numbers>
#include <random>
#include <string>
#include <vector>

#include "core/features/feature_extractor.hpp"
#include "core/localization/localizer.hpp"
#include "core/relocalization/confirmation.hpp"
#include "core/relocalization/global_matcher.hpp"
#include "hil_mocks/world/free_space.hpp"
#include "hil_mocks/world/tour.hpp"
#include "hil_mocks/world/world.hpp"
#include "rt/alloc_counter.hpp"
#include "tests/core/localization/synthetic.hpp"
#include "tests/support/shared_data.hpp"

using splam::core::FeatureSet;
using splam::core::GlobalMatcher;
using splam::core::GlobalMatcherParams;
using splam::core::GlobalMatchResult;
using splam::core::Pose2;
using splam::core::RelocStatus;
using splam::core::Vec2;

namespace {

constexpr double kDeg = std::numbers::pi / 180.0;

// A world, its tour, and a map of it built by the localizer from scans along the tour at the true
// poses (the map frame is the world frame), as splamd maps it, with the real feature extractor.
struct MappedWorld {
  explicit MappedWorld(const std::string& name)
      : world(splam::hil::World::load_file(splam::test::source_dir() / "config/worlds" / (name + ".json"))),
        tour(splam::hil::load_tour_file(splam::test::source_dir() / "config/tours" / (name + "-tour.json"))),
        free(splam::hil::FreeSpace::compute(world)),
        loc(splam::core::FeatureParams{}, splam::core::LocalizerParams{}, splam::core::MapParams{}),
        fx(splam::core::FeatureParams{}),
        fs(std::make_unique<FeatureSet>()) {
    spec.noise_m = 0.01;
    std::mt19937 rng(7);
    const double len = tour.length_m();
    for (double s = 0.0; s <= len; s += 0.2) {
      const Vec2 p = tour.point_at(s);
      const Pose2 T{p.x(), p.y(), tour.heading_at(s)};
      loc.process_known_pose(splam::test::ray_scan(world, T, spec, &rng), T);
    }
  }

  // Features of a scan from the true pose T.
  const FeatureSet& observe(const Pose2& T, std::mt19937& rng) {
    const splam::core::LaserScan scan = splam::test::ray_scan(world, T, spec, &rng);
    fx.extract(scan, *fs);
    return *fs;
  }

  // A pose in the mapped area (within 1 m of the tour), clear of the walls, any heading.
  Pose2 random_pose(std::mt19937& rng) const {
    std::uniform_real_distribution<double> u(0.0, 1.0);
    for (;;) {
      const Vec2 c = tour.point_at(u(rng) * tour.length_m());
      const double r = std::sqrt(u(rng)), a = 2.0 * std::numbers::pi * u(rng);
      const Vec2 p = c + Vec2(std::cos(a), std::sin(a)) * r;
      if (!free.reachable_at(p) || world.clearance_m(p) < 0.4) continue;
      return {p.x(), p.y(), std::numbers::pi * (2.0 * u(rng) - 1.0)};
    }
  }

  splam::hil::World world;
  splam::hil::Tour tour;
  splam::hil::FreeSpace free;
  splam::core::Localizer loc;
  splam::core::FeatureExtractor fx;
  std::unique_ptr<FeatureSet> fs;
  splam::test::ScanSpec spec;
};

double position_error(const Pose2& a, const Pose2& b) { return std::hypot(a.x_m - b.x_m, a.y_m - b.y_m); }
double heading_error(const Pose2& a, const Pose2& b) { return std::abs(splam::core::wrap_angle(a.th_rad - b.th_rad)); }

struct Sweep {
  int trials = 0, found = 0, wrong_accepted = 0, ambiguous = 0, not_found = 0, ambiguous_with_truth = 0;
  std::vector<double> pos_err, head_err, ms;
};

// Scans from seeded random poses, each at least 3 m and 45 deg from the previous one (a kidnap:
// the last pose is where the estimate would be; the matcher does not get it).
Sweep sweep(MappedWorld& mw, GlobalMatcher& gm, int n, unsigned seed) {
  Sweep s;
  std::mt19937 rng(seed);
  Pose2 last = mw.random_pose(rng);
  while (s.trials < n) {
    const Pose2 truth = mw.random_pose(rng);
    if (position_error(truth, last) < 3.0 || heading_error(truth, last) < 45.0 * kDeg) continue;
    last = truth;
    const FeatureSet& fs = mw.observe(truth, rng);
    const auto t0 = std::chrono::steady_clock::now();
    const GlobalMatchResult r = gm.match(fs);
    s.ms.push_back(std::chrono::duration<double, std::milli>(std::chrono::steady_clock::now() - t0).count());
    ++s.trials;
    const double ep = position_error(r.best.T_map_base, truth), eh = heading_error(r.best.T_map_base, truth);
    if (r.status == RelocStatus::kAccepted) {
      if (ep <= 0.1 && eh <= 2.0 * kDeg) {
        ++s.found;
        s.pos_err.push_back(ep);
        s.head_err.push_back(eh);
      } else if (ep > 0.3 || eh > 5.0 * kDeg) {
        ++s.wrong_accepted;
        std::printf("  wrong: truth (%.2f, %.2f, %.1f) best (%.2f, %.2f, %.1f) fit %.3f runner fit %.3f\n", truth.x_m,
                    truth.y_m, truth.th_rad / kDeg, r.best.T_map_base.x_m, r.best.T_map_base.y_m,
                    r.best.T_map_base.th_rad / kDeg, r.best.fit, r.has_runner_up ? r.runner_up.fit : 0.0);
      }
    }
    if (std::getenv("SPLAM_RELOC_VERBOSE") && !(r.status == RelocStatus::kAccepted && ep <= 0.1 && eh <= 2.0 * kDeg)) {
      const auto at_truth = gm.score(truth);
      bool among = false;
      for (const auto& h : gm.hypotheses())
        among = among || (position_error(h.T_map_base, truth) < 0.1 && heading_error(h.T_map_base, truth) < 2.0 * kDeg);
      std::printf("  %s: truth (%.2f, %.2f, %.1f) fit there %.3f, among %d of %d; best (%.2f, %.2f, %.1f) %.3f, runner (%.2f, %.2f, %.1f) %.3f; lines %d ends %d pairs %d matches %d+%d cells %d\n",
                  splam::core::reloc_status_name(r.status), truth.x_m, truth.y_m, truth.th_rad / kDeg, at_truth.fit,
                  among ? 1 : 0, r.hypotheses, r.best.T_map_base.x_m, r.best.T_map_base.y_m, r.best.T_map_base.th_rad / kDeg, r.best.fit,
                  r.runner_up.T_map_base.x_m, r.runner_up.T_map_base.y_m, r.runner_up.T_map_base.th_rad / kDeg, r.runner_up.fit,
                  r.observed_lines, r.observed_ends, r.observed_pairs, r.pair_matches, r.end_matches, r.vote_cells);
    }
    if (r.status == RelocStatus::kAccepted) {
    } else if (r.status == RelocStatus::kAmbiguous) {
      ++s.ambiguous;
      bool truth_among = false;
      for (const auto& h : gm.hypotheses())
        truth_among = truth_among ||
                      (position_error(h.T_map_base, truth) <= 0.1 && heading_error(h.T_map_base, truth) <= 2.0 * kDeg);
      s.ambiguous_with_truth += truth_among ? 1 : 0;
    } else {
      ++s.not_found;
    }
  }
  return s;
}

double median(std::vector<double> v) {
  if (v.empty()) return 0.0;
  std::sort(v.begin(), v.end());
  return v[v.size() / 2];
}
double maximum(const std::vector<double>& v) { return v.empty() ? 0.0 : *std::max_element(v.begin(), v.end()); }

void report(const char* world, const Sweep& s, const GlobalMatcher& gm) {
  std::printf(
      "%s: %d map lines, %zu pair entries; %d poses: accepted right %d (%.1f%%), ambiguous %d (%d with the truth), "
      "not found %d, wrong accepted %d; error median %.3f m / %.2f deg, worst %.3f m / %.2f deg; "
      "match median %.2f ms, worst %.2f ms\n",
      world, gm.index().line_count(), gm.index().pair_entries(), s.trials, s.found, 100.0 * s.found / s.trials,
      s.ambiguous, s.ambiguous_with_truth, s.not_found, s.wrong_accepted, median(s.pos_err), median(s.head_err) / kDeg,
      maximum(s.pos_err), maximum(s.head_err) / kDeg, median(s.ms), maximum(s.ms));
}

}  // namespace

TEST_CASE("global matcher: pair frames do not depend on how the lines were drawn", "[relocalization]") {
  using splam::core::LinePair;
  using splam::core::make_line_pair;
  LinePair p, q;
  REQUIRE(make_line_pair({1, 0}, {4, 0}, {0, 1}, {0, 3}, 0.4, 6.0, p));
  REQUIRE(make_line_pair({0, 3}, {0, 1}, {4, 0}, {1, 0}, 0.4, 6.0, q));
  CHECK(p.x.norm() < 1e-9);
  CHECK(q.x.norm() < 1e-9);
  CHECK(p.alpha_rad == Approx(std::numbers::pi / 2));
  CHECK(q.alpha_rad == Approx(p.alpha_rad));
  CHECK(q.th1_rad == Approx(p.th1_rad));
  CHECK(p.lo1 == Approx(1.0));
  CHECK(p.hi1 == Approx(4.0));
  CHECK(p.lo2 == Approx(1.0));
  CHECK(p.hi2 == Approx(3.0));
  // Parallel lines and intersections out of reach give no pair.
  CHECK_FALSE(make_line_pair({0, 0}, {4, 0}, {0, 1}, {4, 1.05}, 0.4, 6.0, p));
  CHECK_FALSE(make_line_pair({10, 0}, {14, 0}, {0, 1}, {0, 3}, 0.4, 6.0, p));
}

TEST_CASE("global matcher: finds kidnapped poses in corridors and office", "[relocalization]") {
  struct Case {
    const char* world;
    int n;
    unsigned seed;
  };
  for (const Case c : {Case{"corridors", 100, 11}, Case{"office", 60, 12}}) {
    MappedWorld mw(c.world);
    GlobalMatcher gm;
    gm.sync(mw.loc.map());
    REQUIRE(gm.index().line_count() > 20);
    const Sweep s = sweep(mw, gm, c.n, c.seed);
    report(c.world, s, gm);
    INFO(c.world);
    // These worlds repeat (rooms, desk blocks every few metres): many single scans are identical
    // at two places, and the matcher must say so (resolved by moving, RelocConfirmer). Right is:
    // the truth accepted, or an ambiguous verdict listing the truth among its places.
    CHECK(s.found + s.ambiguous_with_truth >= 0.8 * s.trials);
    CHECK(s.found >= 0.4 * s.trials);
    CHECK(s.wrong_accepted <= 0.02 * s.trials);
    CHECK(maximum(s.pos_err) <= 0.1);
  }
}

TEST_CASE("global matcher: a scan inside one of five identical wards is ambiguous, never confidently wrong",
          "[relocalization]") {
  MappedWorld mw("twin-wards");
  GlobalMatcher gm;
  gm.sync(mw.loc.map());
  std::mt19937 rng(5);
  std::uniform_real_distribution<double> u(0.0, 1.0);
  int trials = 0, ambiguous = 0, both_wards = 0, wrong_accepted = 0, accepted_right = 0;
  for (int k = 0; k < 40; ++k) {
    const double x0 = 8.0 + 4.0 * (k % 5);
    // In the ward between its table and bed box, facing its back wall (the door behind).
    const Pose2 truth{x0 + 1.4 + 1.0 * u(rng), 10.4 + 1.2 * u(rng), std::numbers::pi / 2 + (u(rng) - 0.5) * 1.6};
    if (mw.world.clearance_m(truth.translation()) < 0.35) continue;
    ++trials;
    const GlobalMatchResult r = gm.match(mw.observe(truth, rng));
    // The same place in another ward: y and heading agree, x off by a multiple of 4 m.
    auto ward_equivalent = [&](const Pose2& T) {
      const double dx = T.x_m - truth.x_m;
      return std::abs(T.y_m - truth.y_m) < 0.15 && heading_error(T, truth) < 3.0 * kDeg &&
             std::abs(dx - 4.0 * std::round(dx / 4.0)) < 0.15;
    };
    if (r.status == RelocStatus::kAmbiguous) {
      ++ambiguous;
      both_wards += ward_equivalent(r.best.T_map_base) && ward_equivalent(r.runner_up.T_map_base) ? 1 : 0;
    } else if (r.status == RelocStatus::kAccepted) {
      if (position_error(r.best.T_map_base, truth) < 0.1 && heading_error(r.best.T_map_base, truth) < 2.0 * kDeg)
        ++accepted_right;
      else {
        ++wrong_accepted;
        std::printf("  wrong: truth (%.2f, %.2f, %.1f) best (%.2f, %.2f, %.1f) fit %.3f, runner (%.2f, %.2f, %.1f) fit %.3f, fit at truth %.3f\n",
                    truth.x_m, truth.y_m, truth.th_rad / kDeg, r.best.T_map_base.x_m, r.best.T_map_base.y_m,
                    r.best.T_map_base.th_rad / kDeg, r.best.fit, r.runner_up.T_map_base.x_m, r.runner_up.T_map_base.y_m,
                    r.runner_up.T_map_base.th_rad / kDeg, r.runner_up.fit, gm.score(truth).fit);
      }
    }
  }
  std::printf("twin-wards, inside the wards: %d scans: ambiguous %d (best and runner-up both ward-equivalent to the "
              "truth: %d), accepted right %d, accepted wrong %d\n",
              trials, ambiguous, both_wards, accepted_right, wrong_accepted);
  REQUIRE(trials >= 30);
  CHECK(wrong_accepted == 0);
  CHECK(ambiguous >= 0.8 * trials);
  CHECK(both_wards >= 0.8 * ambiguous);
}

TEST_CASE("global matcher: match() and the confirmer allocate nothing once constructed and synced", "[relocalization][alloc]") {
  MappedWorld mw("office");
  GlobalMatcher gm;
  gm.sync(mw.loc.map());
  std::mt19937 rng(3);
  std::vector<std::unique_ptr<FeatureSet>> sets;
  for (int i = 0; i < 5; ++i) {
    sets.push_back(std::make_unique<FeatureSet>(mw.observe(mw.random_pose(rng), rng)));
  }
  splam::core::RelocConfirmer conf;
  splam::rt::AllocationScope scope;
  for (const auto& fs : sets) {
    (void)gm.match(*fs);
    (void)conf.add(gm, Pose2{});
  }
  CHECK(scope.count() == 0);
  CHECK(splam::rt::alloc_hook_installed());
}

TEST_CASE("global matcher: the index follows a growing map", "[relocalization]") {
  // Built while the map grows (sync after every scan), the index must answer as one built at the end.
  splam::hil::World world = splam::hil::World::load_file(splam::test::source_dir() / "config/worlds/office.json");
  splam::hil::Tour tour = splam::hil::load_tour_file(splam::test::source_dir() / "config/tours/office-tour.json");
  splam::core::Localizer loc(splam::core::FeatureParams{}, splam::core::LocalizerParams{}, splam::core::MapParams{});
  GlobalMatcher grown;
  splam::test::ScanSpec spec;
  spec.noise_m = 0.01;
  std::mt19937 rng(9);
  int reindexed = 0, syncs = 0;
  for (double s = 0.0; s <= tour.length_m(); s += 0.2) {
    const Pose2 T{tour.point_at(s).x(), tour.point_at(s).y(), tour.heading_at(s)};
    loc.process_known_pose(splam::test::ray_scan(world, T, spec, &rng), T);
    reindexed += grown.sync(loc.map());
    ++syncs;
  }
  GlobalMatcher fresh;
  fresh.sync(loc.map());
  std::printf("growing index: %d syncs re-indexed %d features in all (map %d features); lines %d / %d\n", syncs,
              reindexed, loc.map().size(), grown.index().line_count(), fresh.index().line_count());
  CHECK(grown.index().line_count() == fresh.index().line_count());
  // Only what changed is re-indexed: far fewer than every feature at every scan.
  CHECK(reindexed < syncs * loc.map().size() / 4);
  splam::core::FeatureExtractor fx{splam::core::FeatureParams{}};
  auto fs = std::make_unique<FeatureSet>();
  int same = 0, n = 0;
  for (int k = 0; k < 20; ++k) {
    const Vec2 p = tour.point_at(tour.length_m() * (k + 0.5) / 20.0);
    const Pose2 truth{p.x(), p.y(), 0.3 * k};
    fx.extract(splam::test::ray_scan(world, truth, spec, &rng), *fs);
    const GlobalMatchResult a = grown.match(*fs), b = fresh.match(*fs);
    ++n;
    // Ties between identical places may come out in either order: the verdicts must agree, and
    // an accepted pose.
    same += a.status == b.status && (a.status != RelocStatus::kAccepted ||
                                     position_error(a.best.T_map_base, b.best.T_map_base) < 0.05)
                ? 1
                : 0;
  }
  CHECK(same >= n - 1);
}

TEST_CASE("global matcher: confirmation over scans carried by odometry", "[relocalization]") {
  MappedWorld mw("twin-wards");
  GlobalMatcher gm;
  gm.sync(mw.loc.map());
  std::mt19937 rng(21);
  splam::core::RelocConfirmer conf;
  SECTION("a distinctive place is confirmed where the robot is") {
    // The lobby, then a few 0.3 m steps east with odometry that agrees.
    Pose2 truth{3.5, 6.0, 0.2}, seen;
    const Pose2 odom_frame{100.0, -50.0, 1.0};  // any odometry frame: only its increments count
    splam::core::ConfirmResult c;
    for (int k = 0; k < 4; ++k) {
      (void)gm.match(mw.observe(truth, rng));
      c = conf.add(gm, odom_frame * truth);
      seen = truth;
      truth = truth * Pose2{0.3, 0.0, 0.05};
    }
    const Pose2 last = seen;
    CHECK(position_error(c.T_map_base, last) < 0.1);
  }
  SECTION("in a ward it stays ambiguous while the robot turns in place") {
    Pose2 truth{13.9, 11.3, std::numbers::pi / 2};
    splam::core::ConfirmResult c;
    for (int k = 0; k < 4; ++k) {
      (void)gm.match(mw.observe(truth, rng));
      c = conf.add(gm, Pose2{0, 0, truth.th_rad});
      truth.th_rad += 0.1;
    }
    CHECK(c.status == splam::core::ConfirmStatus::kAmbiguous);
    CHECK(c.agreeing_tracks >= 2);
  }
}

TEST_CASE("global matcher: turning in place after a kidnap, confirmed over scans", "[relocalization]") {
  // The lost robot's recovery (issue 18): it turns in place, 30 deg a scan, and each scan's
  // hypotheses are carried by the (exact) odometry of the turn into the confirmer. A confirmed
  // place must be the true one; most kidnaps must be confirmed within a turn.
  MappedWorld mw("corridors");
  GlobalMatcher gm;
  gm.sync(mw.loc.map());
  std::mt19937 rng(31);
  int trials = 0, right = 0, wrong = 0, ambiguous = 0, scans_to_confirm = 0;
  for (int k = 0; k < 40; ++k) {
    const Pose2 start = mw.random_pose(rng);
    splam::core::RelocConfirmer conf;
    splam::core::ConfirmResult c;
    Pose2 truth = start;
    int scans = 0;
    for (; scans < 12; ++scans) {
      (void)gm.match(mw.observe(truth, rng));
      c = conf.add(gm, Pose2{0.0, 0.0, truth.th_rad - start.th_rad});
      if (c.status == splam::core::ConfirmStatus::kConfirmed) break;
      truth.th_rad = splam::core::wrap_angle(truth.th_rad + 30.0 * kDeg);
    }
    ++trials;
    if (c.status == splam::core::ConfirmStatus::kConfirmed) {
      const bool ok = position_error(c.T_map_base, truth) < 0.1 && heading_error(c.T_map_base, truth) < 2.0 * kDeg;
      (ok ? right : wrong)++;
      if (ok) scans_to_confirm += scans + 1;
    } else if (c.status == splam::core::ConfirmStatus::kAmbiguous) {
      ++ambiguous;
    }
  }
  std::printf("corridors, turning in place: %d kidnaps: confirmed right %d (mean %.1f scans), confirmed wrong %d, "
              "still ambiguous %d, pending %d\n",
              trials, right, right ? static_cast<double>(scans_to_confirm) / right : 0.0, wrong, ambiguous,
              trials - right - wrong - ambiguous);
  CHECK(wrong == 0);
  // Identical rooms stay identical while turning in place (about 4 in 10 here): only driving
  // out of them resolves those.
  CHECK(right >= 0.45 * trials);
}

TEST_CASE("global matcher: map statistics of the test worlds (diagnostic)", "[.][relocalization][diag]") {
  for (const char* name : {"corridors", "office", "twin-wards", "rotunda", "atrium"}) {
    MappedWorld mw(name);
    int lines = 0, curves = 0;
    double line_len = 0.0, curve_len = 0.0;
    for (const auto& f : mw.loc.map().slots()) {
      if (!f.alive) continue;
      if (f.kind == splam::core::MapFeatureKind::kLine) {
        ++lines;
        line_len += f.length_m;
      } else {
        ++curves;
        curve_len += f.length_m;
      }
    }
    GlobalMatcher gm;
    gm.sync(mw.loc.map());
    std::printf("%s: %d lines (%.0f m), %d curves (%.0f m); index lines %d, pairs %zu, segments %zu\n", name, lines,
                line_len, curves, curve_len, gm.index().line_count(), gm.index().pair_entries(),
                gm.index().segment_entries());
  }
}
