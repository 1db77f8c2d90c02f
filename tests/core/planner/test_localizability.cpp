// The planner's expected localizability: the information the localizer will have at a pose,
// cast against a feature map built by hand (line features of known walls).
#include <catch2/catch.hpp>

#include <Eigen/Eigenvalues>
#include <cmath>
#include <memory>
#include <vector>

#include "core/map/feature_map.hpp"
#include "core/planner/localizability.hpp"

using namespace splam;
using core::Pose2;
using core::Vec2;

namespace {

constexpr double kPi = 3.14159265358979323846;

/// A wall as a line feature: points every 5 cm from a to b (what the extractor would hand over).
int add_wall(core::FeatureMap& map, const Vec2& a, const Vec2& b) {
  std::vector<Vec2> pts;
  const int n = std::max(2, static_cast<int>(std::ceil((b - a).norm() / 0.05)) + 1);
  for (int i = 0; i < n; ++i) pts.push_back(a + (b - a) * (static_cast<double>(i) / (n - 1)));
  const int slot = map.add_line(pts, 0);
  REQUIRE(slot >= 0);
  return slot;
}

/// A 2 m wide corridor along x from 0 to `length_m`, its end walls closing it.
void add_corridor(core::FeatureMap& map, double length_m) {
  add_wall(map, {0.0, 0.0}, {length_m, 0.0});
  add_wall(map, {0.0, 2.0}, {length_m, 2.0});
  add_wall(map, {0.0, 0.0}, {0.0, 2.0});
  add_wall(map, {length_m, 0.0}, {length_m, 2.0});
}

core::LocalizabilityEval eval_at(const core::PlannerParams& p, const core::FeatureMap& map, const Pose2& T_map_base) {
  core::LocalizabilityModel m(p);
  m.gather(map, T_map_base.translation(), p.perception_radius_m + core::LocalizabilityModel::kLaserRange_m);
  return m.evaluate(T_map_base);
}

/// The unit direction of the weakest information (the localizer's unconstrained axis).
Eigen::Vector3d weakest_direction(const core::LocalizabilityEval& e) {
  Eigen::SelfAdjointEigenSolver<Eigen::Matrix3d> es(e.information);
  return es.eigenvectors().col(0);
}

}  // namespace

TEST_CASE("a long corridor leaves the along-corridor direction unconstrained until an end wall is in view",
          "[planner]") {
  core::PlannerParams p;
  auto map = std::make_unique<core::FeatureMap>();
  add_corridor(*map, 30.0);

  // In the middle both end walls are 15 m off, far beyond the laser: only the side walls answer.
  const core::LocalizabilityEval mid = eval_at(p, *map, {15.0, 1.0, 0.0});
  CHECK(mid.hits > 20);
  CHECK(mid.weakest < 0.05 * p.degenerate_eig);
  // ... and the weak direction is x (along the corridor), not y or the heading.
  CHECK(std::abs(weakest_direction(mid)(0)) > 0.99);
  // Facing along the corridor or across it makes no difference to which way is weak.
  CHECK(eval_at(p, *map, {15.0, 1.0, kPi / 2.0}).weakest < 0.05 * p.degenerate_eig);

  // 3 m from the east end, facing it: the end wall pins x.
  const core::LocalizabilityEval end = eval_at(p, *map, {27.0, 1.0, 0.0});
  CHECK(end.weakest > p.loc_good_factor * p.degenerate_eig);
  // Facing away from the end wall (it is behind, outside the 240 degrees): weak again.
  CHECK(eval_at(p, *map, {27.0, 1.0, kPi}).weakest < 0.05 * p.degenerate_eig);
}

TEST_CASE("a closed room constrains every direction", "[planner]") {
  core::PlannerParams p;
  auto map = std::make_unique<core::FeatureMap>();
  add_wall(*map, {0.0, 0.0}, {6.0, 0.0});
  add_wall(*map, {6.0, 0.0}, {6.0, 5.0});
  add_wall(*map, {6.0, 5.0}, {0.0, 5.0});
  add_wall(*map, {0.0, 5.0}, {0.0, 0.0});
  core::LocalizabilityModel m(p);
  m.gather(*map, {3.0, 2.5}, 10.0);
  CHECK(m.segment_count() == 4);
  for (const double th : {0.0, 1.0, 2.5, -2.0}) {
    INFO("heading " << th);
    const core::LocalizabilityEval e = m.evaluate({3.0, 2.5, th});
    CHECK(e.weakest > p.loc_good_factor * p.degenerate_eig);
    CHECK(m.score(e) == Approx(1.0));
    // All 72 beams of the 240 degrees meet a wall at under 4 m.
    CHECK(e.hits > 60);
  }
}

TEST_CASE("the score is in [0, 1] and grows with the weakest eigenvalue", "[planner]") {
  core::PlannerParams p;
  core::LocalizabilityModel m(p);
  const double good = p.loc_good_factor * p.degenerate_eig;
  double prev = -1.0;
  for (double w = 0.0; w <= 3.0 * good; w += good / 50.0) {
    core::LocalizabilityEval e;
    e.weakest = w;
    const double s = m.score(e);
    CHECK(s >= 0.0);
    CHECK(s <= 1.0);
    CHECK(s >= prev);
    prev = s;
  }
  core::LocalizabilityEval e;
  CHECK(m.score(e) == 0.0);
  e.weakest = p.degenerate_eig;  // the localizer's threshold: a third of the way to "fully held"
  CHECK(m.score(e) == Approx(1.0 / p.loc_good_factor));
  e.weakest = 10.0 * good;
  CHECK(m.score(e) == 1.0);

  // On real evaluations along the corridor towards its end: the score follows the weakest eigenvalue.
  auto map = std::make_unique<core::FeatureMap>();
  add_corridor(*map, 30.0);
  m.gather(*map, {25.0, 1.0}, 12.0);
  std::vector<core::LocalizabilityEval> evs;
  for (double x = 20.0; x <= 29.0; x += 0.5) evs.push_back(m.evaluate({x, 1.0, 0.0}));
  for (const auto& a : evs) {
    CHECK(m.score(a) >= 0.0);
    CHECK(m.score(a) <= 1.0);
    for (const auto& b : evs)
      if (a.weakest < b.weakest) CHECK(m.score(a) <= m.score(b));
  }
  CHECK(m.score(evs.front()) < 0.05);  // 10 m from the end: nothing pins x
  CHECK(m.score(evs.back()) == Approx(1.0));
}

TEST_CASE("wall-end marks in view constrain the along-corridor direction", "[planner]") {
  core::PlannerParams p;
  // A corridor with a door in its north wall between x = 10 and x = 11; the end walls far away.
  auto build = [](core::FeatureMap& map, bool marks) {
    add_wall(map, {0.0, 0.0}, {30.0, 0.0});
    const int west = add_wall(map, {0.0, 2.0}, {10.0, 2.0});
    const int east = add_wall(map, {11.0, 2.0}, {30.0, 2.0});
    if (marks) {
      // The door jambs, located to 2 cm (as the localizer marks the ends it has seen).
      for (int i = 0; i < 5; ++i) {
        REQUIRE(map.observe_end(west, {10.0, 2.0}, {1.0, 0.0}, 0.02));
        REQUIRE(map.observe_end(east, {11.0, 2.0}, {-1.0, 0.0}, 0.02));
      }
    }
  };
  auto plain = std::make_unique<core::FeatureMap>();
  auto marked = std::make_unique<core::FeatureMap>();
  build(*plain, false);
  build(*marked, true);
  const Pose2 pose{8.5, 1.0, 0.0};
  const core::LocalizabilityEval e0 = eval_at(p, *plain, pose);
  const core::LocalizabilityEval e1 = eval_at(p, *marked, pose);
  CHECK(e0.weakest < 0.05 * p.degenerate_eig);
  // The marks add along-x information: the weakest eigenvalue rises clearly ...
  CHECK(e1.weakest > e0.weakest + 0.1 * p.degenerate_eig);
  CHECK(e1.information(0, 0) > e0.information(0, 0) + 1.0);
  // ... and the beams are the same (marks are not walls).
  CHECK(e1.hits == e0.hits);
  // Marks behind the robot (outside the field of view) add nothing.
  const Pose2 away{8.5, 1.0, kPi};
  const core::LocalizabilityEval b0 = eval_at(p, *plain, away);
  const core::LocalizabilityEval b1 = eval_at(p, *marked, away);
  CHECK((b1.information - b0.information).norm() < 1e-9);
}

TEST_CASE("nothing in range: no information", "[planner]") {
  core::PlannerParams p;
  auto empty = std::make_unique<core::FeatureMap>();
  const core::LocalizabilityEval e = eval_at(p, *empty, {1.0, 2.0, 0.3});
  CHECK(e.hits == 0);
  CHECK(e.weakest == 0.0);
  CHECK(e.information.isZero());
  core::LocalizabilityModel m(p);
  CHECK(m.score(e) == 0.0);

  // A wall 8 m away (beyond the laser's 5.6 m) is not hit either; the hit ranges say so.
  auto far = std::make_unique<core::FeatureMap>();
  add_wall(*far, {9.0, -3.0}, {9.0, 3.0});
  m.gather(*far, {1.0, 0.0}, 12.0);
  CHECK(m.segment_count() == 1);
  std::vector<float> ranges(static_cast<std::size_t>(p.score_beams), -1.0f);
  const core::LocalizabilityEval f = m.evaluate({1.0, 0.0, 0.0}, ranges);
  CHECK(f.hits == 0);
  CHECK(f.weakest == 0.0);
  for (const float r : ranges) CHECK(r == Approx(core::LocalizabilityModel::kLaserRange_m));
}

TEST_CASE("beams and marks behind a nearer wall do not count", "[planner]") {
  core::PlannerParams p;
  // The robot south of a wall y = 0; behind it (north) a parallel wall and a wall with a marked end.
  auto near_only = std::make_unique<core::FeatureMap>();
  auto with_hidden = std::make_unique<core::FeatureMap>();
  add_wall(*near_only, {-10.0, 0.0}, {10.0, 0.0});
  add_wall(*with_hidden, {-10.0, 0.0}, {10.0, 0.0});
  add_wall(*with_hidden, {-10.0, 1.0}, {10.0, 1.0});      // parallel, behind
  const int jamb = add_wall(*with_hidden, {1.0, 2.0}, {1.0, 5.0});  // across, behind, ending at y = 2
  REQUIRE(with_hidden->observe_end(jamb, {1.0, 2.0}, {0.0, -1.0}, 0.02));
  const Pose2 pose{0.0, -1.5, kPi / 2.0};  // facing the walls

  std::vector<float> r0(static_cast<std::size_t>(p.score_beams)), r1(r0.size());
  core::LocalizabilityModel m0(p), m1(p);
  m0.gather(*near_only, pose.translation(), 10.0);
  m1.gather(*with_hidden, pose.translation(), 10.0);
  CHECK(m1.segment_count() == 3);
  const core::LocalizabilityEval e0 = m0.evaluate(pose, r0);
  const core::LocalizabilityEval e1 = m1.evaluate(pose, r1);
  CHECK(e1.hits == e0.hits);
  CHECK((e1.information - e0.information).norm() < 1e-9 * (1.0 + e0.information.norm()));
  for (std::size_t k = 0; k < r0.size(); ++k) CHECK(r1[k] == r0[k]);
}

TEST_CASE("a visible mark counts where the same mark hidden does not", "[planner]") {
  core::PlannerParams p;
  // A wall along x ending at (2, 1): its end is marked. From the south-west it is in clear view;
  // a short wall between hides it from a second pose.
  auto build = [](core::FeatureMap& map, bool mark, bool screen) {
    const int w = add_wall(map, {-6.0, 1.0}, {2.0, 1.0});
    if (mark) REQUIRE(map.observe_end(w, {2.0, 1.0}, {1.0, 0.0}, 0.02));
    if (screen) add_wall(map, {2.5, -0.5}, {2.5, 2.5});  // east of the end, between it and the robot
  };
  auto marked = std::make_unique<core::FeatureMap>(), plain = std::make_unique<core::FeatureMap>();
  build(*marked, true, true);
  build(*plain, false, true);
  // Visible: from (0, 0) facing north-east the end at (2, 1) is 2.2 m away, nothing before it.
  const Pose2 seen{0.0, 0.0, 0.6};
  CHECK(eval_at(p, *marked, seen).information(0, 0) > eval_at(p, *plain, seen).information(0, 0) + 1.0);
  // Hidden: from (4, 1) facing west the screen at x = 2.5 is 1.5 m off, the end 2 m, behind it.
  const Pose2 hidden{4.0, 1.0, kPi};
  const core::LocalizabilityEval h1 = eval_at(p, *marked, hidden), h0 = eval_at(p, *plain, hidden);
  CHECK(h1.hits == h0.hits);
  CHECK((h1.information - h0.information).norm() < 1e-9 * (1.0 + h0.information.norm()));
}
