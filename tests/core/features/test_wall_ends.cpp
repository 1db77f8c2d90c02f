// Located wall ends (Feature::end_point / end_sigma_m, FeatureExtractor::locate_wall_ends) on
// exact ray-cast URG-04LX scans: jambs seen past, jambs with nothing behind, corners, and the ends
// that must stay unlocated (occlusions, the field of view, columns, grazing breaks).
#include <catch2/catch.hpp>

#include <cmath>
#include <memory>
#include <numbers>
#include <random>
#include <vector>

#include "core/features/feature_extractor.hpp"
#include "synthetic_scene.hpp"

using namespace splam::core;
using splam::test::Scene;

namespace {

struct EndRig {
  std::unique_ptr<FeatureExtractor> fx;
  std::unique_ptr<FeatureSet> fs = std::make_unique<FeatureSet>();
  std::unique_ptr<LaserScan> scan = std::make_unique<LaserScan>();
  std::vector<int> hit;
  explicit EndRig(const FeatureParams& p = {}) : fx(std::make_unique<FeatureExtractor>(p)) {}
  void extract(const Scene& s, double noise = 0.0, unsigned seed = 1) {
    std::mt19937 rng(seed);
    splam::test::cast_scan([&](Vec2 o, double a, double m) { return s.ray_cast(o, a, m); }, Pose2{}, noise, rng,
                           *scan, &hit);
    REQUIRE(fx->extract(*scan, *fs) == ExtractStatus::kOk);
  }
  // Features whose beams mostly hit element e.
  std::vector<int> features_on(int e) const { return splam::test::features_on(*fs, hit, e); }
  const Feature& item(int f) const { return fs->items[static_cast<std::size_t>(f)]; }
};

// The feature end nearest to p: its side (0/1) and the distance of its curve end to p.
int side_near(const Feature& F, const Vec2& p) {
  return (F.curve.front() - p).norm() <= (F.curve.back() - p).norm() ? 0 : 1;
}

// Error of a located end along the wall (the true wall direction d) and across it.
void end_errors(const Feature& F, int side, const Vec2& truth, const Vec2& d, double& along, double& across) {
  const Vec2 e = F.end_point[static_cast<std::size_t>(side)] - truth;
  const Vec2 u = d.normalized();
  along = std::abs(e.dot(u));
  across = std::abs(e.x() * u.y() - e.y() * u.x());
}

// Two walls on y = 1.5 with a 0.9 m doorway between x = 0.6 and x = 1.5, seen from the origin.
Scene doorway_scene(bool far_wall) {
  Scene s;
  s.segments.push_back({{-0.6, 1.5}, {0.6, 1.5}});  // 0: left jamb wall
  s.segments.push_back({{1.5, 1.5}, {2.7, 1.5}});   // 1: right jamb wall
  if (far_wall) s.segments.push_back({{-3.0, 2.5}, {6.0, 2.5}});  // 2: seen through the doorway
  return s;
}

// Calls fn(feature, side, true end, wall index) for each of the doorway's four jamb ends, after
// requiring that each jamb wall is one feature and that each of its ends is located.
template <class Fn>
void for_each_jamb(const EndRig& rig, const Scene& s, Fn fn) {
  for (int e = 0; e < 2; ++e) {
    const auto on = rig.features_on(e);
    REQUIRE(on.size() == 1);
    const Feature& F = rig.item(on[0]);
    for (const Vec2& truth : {s.segments[e].a, s.segments[e].b}) {
      const int side = side_near(F, truth);
      INFO("wall " << e << " end at x " << truth.x() << " side " << side);
      REQUIRE(F.end_sigma_m[side] > 0.0f);
      fn(F, side, truth, e);
    }
  }
}

void check_doorway(bool far_wall) {
  const Scene s = doorway_scene(far_wall);
  EndRig rig;
  rig.extract(s);
  for_each_jamb(rig, s, [&](const Feature& F, int side, const Vec2& truth, int e) {
    double along = 0.0, across = 0.0;
    end_errors(F, side, truth, s.segments[e].b - s.segments[e].a, along, across);
    INFO("along " << along << " across " << across << " sigma " << F.end_sigma_m[side]);
    CHECK(along < 0.015);
    CHECK(along < 3.0 * F.end_sigma_m[side]);
    CHECK(across < 0.005);
    // The sigma: a uniform error over the gap of two beams, and the fitted wall's offset moved
    // along it by the beam's incidence (about 1-3 cm here).
    CHECK(F.end_sigma_m[side] >= FeatureParams{}.wall_end_sigma_floor_m);
    CHECK(F.end_sigma_m[side] < 0.03);
  });
}

}  // namespace

TEST_CASE("wall ends: both jambs of a doorway seen past are located within 1.5 cm", "[features][ends]") {
  check_doorway(true);
}

TEST_CASE("wall ends: both jambs of a doorway with nothing behind it in range are located", "[features][ends]") {
  check_doorway(false);
}

TEST_CASE("wall ends: without the beam geometry a no-return jamb is not located", "[features][ends]") {
  // extract_from_points alone does not know where the no-return beams point.
  const Scene s = doorway_scene(false);
  EndRig rig;
  rig.extract(s);
  REQUIRE(rig.features_on(0).size() == 1);
  REQUIRE(rig.item(rig.features_on(0)[0]).end_sigma_m[1] > 0.0f);
  REQUIRE(rig.fx->extract_from_points(682, 2, *rig.fs) == ExtractStatus::kOk);
  int located = 0;
  for (int f = 0; f < rig.fs->count; ++f) located += (rig.item(f).end_sigma_m[0] > 0.0f) + (rig.item(f).end_sigma_m[1] > 0.0f);
  CHECK(located == 0);
}

TEST_CASE("wall ends: a concave room corner is located at the corner within 1 cm", "[features][ends]") {
  Scene s;
  const Vec2 corner(2.0, 1.5);
  s.segments.push_back({{2.0, -1.0}, corner});   // 0: the wall ahead
  s.segments.push_back({corner, {-0.5, 1.5}});   // 1: the wall on the left
  EndRig rig;
  rig.extract(s);
  int corners = 0;
  for (int e = 0; e < 2; ++e) {
    const auto on = rig.features_on(e);
    REQUIRE(!on.empty());
    // The feature of this wall whose end is nearest the corner.
    int best = -1, best_side = 0;
    double best_d = 1e9;
    for (int f : on) {
      const int side = side_near(rig.item(f), corner);
      const Vec2 q = side == 0 ? rig.item(f).curve.front() : rig.item(f).curve.back();
      if ((q - corner).norm() < best_d) {
        best_d = (q - corner).norm();
        best = f;
        best_side = side;
      }
    }
    const Feature& F = rig.item(best);
    INFO("wall " << e << " side " << best_side);
    REQUIRE(F.end_sigma_m[best_side] > 0.0f);
    const double err = (F.end_point[static_cast<std::size_t>(best_side)] - corner).norm();
    INFO("corner error " << err);
    CHECK(err < 0.01);
    // A corner is an intersection, not a gap: its sigma is the floor and what the two walls'
    // offsets (well measured this near) move it by.
    CHECK(F.end_sigma_m[best_side] >= FeatureParams{}.wall_end_sigma_floor_m);
    CHECK(F.end_sigma_m[best_side] < 1.2 * FeatureParams{}.wall_end_sigma_floor_m);
    ++corners;
  }
  CHECK(corners == 2);
}

TEST_CASE("wall ends: a jamb seen at a grazing incidence gets the larger sigma it has", "[features][ends]") {
  // A: a round wall (radius 3.5 m, convex toward the laser, as a hall's wall seen from the
  // corridor round it) whose jamb at (1.5, 1.4), short of the wall's silhouette, is seen at a
  // grazing 19 deg with nothing behind it in range; B: a straight wall whose jamb at (0.3, -1.5)
  // is seen nearly square-on, past onto a far wall.
  Scene s;
  const Vec2 c(0.0, 4.6);
  const double radius = 3.5, a0 = 250.0 * std::numbers::pi / 180.0, a1 = 295.0 * std::numbers::pi / 180.0;
  const int chords = 55;  // 5 cm chords: a polygon the laser cannot tell from the arc
  auto on_arc = [&](int k) {
    const double a = a0 + (a1 - a0) * k / chords;
    return Vec2(c.x() + radius * std::cos(a), c.y() + radius * std::sin(a));
  };
  s.segments.push_back({{-2.0, -1.5}, {0.3, -1.5}});   // 0: B
  s.segments.push_back({{-4.0, -3.0}, {8.0, -3.0}});   // 1: behind B
  for (int k = 0; k < chords; ++k) s.segments.push_back({on_arc(k), on_arc(k + 1)});  // 2...: A
  const Vec2 end_a = on_arc(chords), end_b(0.3, -1.5);
  const Vec2 along_a(-std::sin(a1), std::cos(a1));
  // The features of A: those mostly on its chords.
  auto features_on_a = [&](const EndRig& rig) {
    std::vector<int> out;
    for (int f = 0; f < rig.fs->count; ++f) {
      const Feature& F = rig.item(f);
      int on = 0;
      for (int b = F.first_beam; b <= F.last_beam; ++b) on += rig.hit[static_cast<std::size_t>(b)] >= 2;
      if (2 * on > F.last_beam - F.first_beam + 1) out.push_back(f);
    }
    return out;
  };
  // Noisy scans (1 % of the range, the extractor's own noise model): the spread of each located
  // end along its wall against its sigmas, with the fit's term and without.
  for (const bool fit : {true, false}) {
    FeatureParams p;
    p.wall_end_fit_sigma = fit;
    EndRig rig(p);
    double z2_a = 0.0, z2_b = 0.0, sigma_a = 0.0, sigma_b = 0.0;
    int n_a = 0, n_b = 0;
    for (unsigned seed = 1; seed <= 60; ++seed) {
      rig.extract(s, 0.01, seed);
      for (int e = 0; e < 2; ++e) {
        const Vec2 truth = e == 0 ? end_a : end_b;
        for (int f : e == 0 ? features_on_a(rig) : rig.features_on(0)) {
          const Feature& F = rig.item(f);
          const int side = side_near(F, truth);
          if (!(F.end_sigma_m[side] > 0.0f) || (F.end_point[static_cast<std::size_t>(side)] - truth).norm() > 0.3) continue;
          const double err = (F.end_point[static_cast<std::size_t>(side)] - truth).dot(e == 0 ? along_a : Vec2(1.0, 0.0));
          const double z = err / F.end_sigma_m[side];
          (e == 0 ? z2_a : z2_b) += z * z;
          (e == 0 ? sigma_a : sigma_b) += F.end_sigma_m[side];
          ++(e == 0 ? n_a : n_b);
        }
      }
    }
    INFO("fit " << fit << ": grazing n " << n_a << " rms z " << std::sqrt(z2_a / std::max(n_a, 1)) << " mean sigma "
                << sigma_a / std::max(n_a, 1) << "; square-on n " << n_b << " rms z "
                << std::sqrt(z2_b / std::max(n_b, 1)) << " mean sigma " << sigma_b / std::max(n_b, 1));
    REQUIRE(n_a >= 30);
    REQUIRE(n_b >= 30);
    const double rms_z_a = std::sqrt(z2_a / n_a), rms_z_b = std::sqrt(z2_b / n_b);
    if (fit) {
      // The sigmas say how far the ends stray, at either incidence.
      CHECK(rms_z_a < 1.5);
      CHECK(rms_z_b < 1.5);
      CHECK(sigma_a / n_a > 1.5 * sigma_b / n_b);
    } else {
      // The gap alone: the grazing end strays well beyond its sigma.
      CHECK(rms_z_a > 1.5);
    }
  }
}

TEST_CASE("wall ends: an end occluded by a nearer box is not located", "[features][ends]") {
  Scene s;
  s.segments.push_back({{-1.0, 2.0}, {3.0, 2.0}});  // 0: a wall
  s.segments.push_back({{0.8, 1.0}, {1.2, 1.0}});   // 1: a box face in front of it
  s.segments.push_back({{0.8, 1.0}, {0.8, 0.9}});   // 2: its sides
  s.segments.push_back({{1.2, 1.0}, {1.2, 0.9}});   // 3
  EndRig rig;
  rig.extract(s);
  const auto on = rig.features_on(0);
  REQUIRE(on.size() == 2);  // the wall cut in two by the box's shadow
  int occluded = 0;
  for (int f : on) {
    const Feature& F = rig.item(f);
    for (int side = 0; side < 2; ++side) {
      const Vec2 q = side == 0 ? F.curve.front() : F.curve.back();
      // The ends at the shadow (x within the box's shadow on the wall: 1.6..2.4).
      if (q.x() > 1.2 && q.x() < 2.8) {
        ++occluded;
        CHECK(F.end_kind[side] == EndKind::kOcclusion);
        CHECK(F.end_sigma_m[side] == 0.0f);
      }
    }
  }
  CHECK(occluded == 2);
}

TEST_CASE("wall ends: a wall running out of the field of view or out of range is not located there", "[features][ends]") {
  Scene s;
  s.segments.push_back({{-5.0, -1.0}, {2.0, -1.0}});  // 0: through the first beam (-120 deg)
  s.segments.push_back({{0.5, 1.0}, {12.0, 1.0}});    // 1: on past the 5.6 m range
  EndRig rig;
  rig.extract(s);
  const auto side0 = rig.features_on(0);
  REQUIRE(!side0.empty());
  const Feature& A = rig.item(side0.front());
  REQUIRE(A.first_beam == 0);
  CHECK(A.end_sigma_m[0] == 0.0f);
  // Its other end, at x = 2 with nothing behind, is a real end and located.
  const Feature& A1 = rig.item(side0.back());
  REQUIRE(A1.end_sigma_m[1] > 0.0f);
  CHECK(std::abs(A1.end_point[1].x() - 2.0) < 0.015);
  const auto far = rig.features_on(1);
  REQUIRE(!far.empty());
  // The far end of the wall (the first-beam end, toward +x: the wall is seen at decreasing bearing).
  int far_feature = far.front();
  for (int f : far)
    if (rig.item(f).first_beam < rig.item(far_feature).first_beam) far_feature = f;
  const Feature& B = rig.item(far_feature);
  INFO("far end at x " << B.curve.front().x());
  CHECK(B.curve.front().x() > 4.0);
  CHECK(B.end_sigma_m[0] == 0.0f);
}

TEST_CASE("wall ends: a small column's silhouette ends are not located", "[features][ends]") {
  Scene s;
  s.segments.push_back({{3.5, -3.0}, {3.5, 3.0}});    // 0: a wall behind: the silhouettes are seen past
  s.ellipses.push_back({{1.5, 0.0}, 0.25, 0.25, 0});  // 1: the column
  EndRig rig;
  rig.extract(s);
  const auto on = rig.features_on(1);
  REQUIRE(!on.empty());
  for (int f : on) {
    CHECK(rig.item(f).end_sigma_m[0] == 0.0f);
    CHECK(rig.item(f).end_sigma_m[1] == 0.0f);
  }
}

TEST_CASE("wall ends: a grazing wall whose cluster breaks has no located end at the break", "[features][ends]") {
  // A wall 0.3 m to the side, seen along: past a few metres the beams hit it tens of cm apart and
  // the cluster breaks, but the next point lies on the wall's extension: no end there.
  Scene s;
  s.segments.push_back({{0.3, 0.3}, {5.2, 0.3}});
  EndRig rig;
  rig.extract(s);
  const auto on = rig.features_on(0);
  REQUIRE(!on.empty());
  int breaks = 0;
  for (int f : on) {
    const Feature& F = rig.item(f);
    for (int side = 0; side < 2; ++side) {
      const int beam = side == 0 ? F.first_beam : F.last_beam;
      const int next = beam + (side == 0 ? -1 : 1);
      if (next < 0 || next >= 682 || rig.hit[next] != 0) continue;
      ++breaks;
      INFO("feature " << f << " side " << side << " beam " << beam);
      CHECK(F.end_sigma_m[side] == 0.0f);
    }
  }
  INFO("features on the wall " << on.size());
  // The test is about breaks: the scene must produce at least one.
  CHECK(breaks >= 1);
}

TEST_CASE("wall ends: a jamb whose next beam returns beyond the sensor's range is located", "[features][ends]") {
  // The URG driver codes a reading past dmax kBeamOutOfRange and keeps its range: the beam saw
  // past the wall's line as surely as a no-return beam does.
  const Scene s = doorway_scene(false);
  EndRig rig;
  rig.extract(s);
  int relabelled = 0;
  for (int i = 0; i < 682; ++i)
    if (rig.scan->code[i] == kBeamNoReturn) {
      rig.scan->code[i] = kBeamOutOfRange;
      rig.scan->range_m[i] = 6.0f;
      ++relabelled;
    }
  REQUIRE(relabelled > 50);
  REQUIRE(rig.fx->extract(*rig.scan, *rig.fs) == ExtractStatus::kOk);
  for_each_jamb(rig, s, [&](const Feature& F, int side, const Vec2& truth, int) {
    CHECK((F.end_point[static_cast<std::size_t>(side)] - truth).norm() < 0.015);
  });
}

TEST_CASE("wall ends: at the simulator's 1 percent range noise the doorway's jambs are located within 3 sigma", "[features][ends]") {
  // Measured over 50 seeds: 200 of 200 jambs located and within 3 sigma each way (worst 3.0 cm
  // seen past, 3.8 cm with nothing behind: the range noise moves the last point along the wall).
  for (bool far_wall : {true, false}) {
    const Scene s = doorway_scene(far_wall);
    int total = 0, located = 0, within = 0;
    for (unsigned seed = 1; seed <= 20; ++seed) {
      EndRig rig;
      rig.extract(s, 0.01, seed);
      for (int e = 0; e < 2; ++e) {
        const auto on = rig.features_on(e);
        for (const Vec2& truth : {s.segments[e].a, s.segments[e].b}) {
          ++total;
          if (on.size() != 1) continue;
          const Feature& F = rig.item(on[0]);
          const int side = side_near(F, truth);
          if (!(F.end_sigma_m[side] > 0.0f)) continue;
          ++located;
          double along = 0.0, across = 0.0;
          end_errors(F, side, truth, s.segments[e].b - s.segments[e].a, along, across);
          within += along < 3.0 * F.end_sigma_m[side];
        }
      }
    }
    INFO("far wall " << far_wall << ": located " << located << " of " << total << ", within 3 sigma " << within);
    CHECK(located >= 0.95 * total);
    CHECK(within >= 0.95 * located);
  }
}

TEST_CASE("wall ends: located jambs are unbiased over the beams' phase", "[features][ends]") {
  // The end is put midway between the last beam on the wall and the first past it: over scenes
  // shifted by fractions of the beam spacing the signed error along the wall averages out
  // (taking the last beam on the wall instead would put it about half a gap inside).
  double sum = 0.0, worst = 0.0;
  int n = 0;
  for (int k = 0; k < 20; ++k) {
    const double dx = 0.001 * k;
    Scene s = doorway_scene(true);
    for (auto& seg : s.segments) {
      seg.a.x() += dx;
      seg.b.x() += dx;
    }
    EndRig rig;
    rig.extract(s);
    for_each_jamb(rig, s, [&](const Feature& F, int side, const Vec2& truth, int) {
      Vec2 q, t_out;
      feature_end(F, side, q, t_out);
      const double signed_along = (F.end_point[static_cast<std::size_t>(side)] - truth).dot(t_out);
      sum += signed_along;
      worst = std::max(worst, std::abs(signed_along));
      ++n;
    });
  }
  INFO("mean signed error " << sum / n << " worst " << worst << " over " << n);
  CHECK(std::abs(sum / n) < 0.002);
  CHECK(worst < 0.015);
}

TEST_CASE("wall ends: each refusal holds alone", "[features][ends]") {
  // The rules overlap (a column's silhouette is also a grazing view and a wide gap along its
  // tangent): each is checked with the others relaxed.
  SECTION("the column radius") {
    Scene s;
    s.segments.push_back({{3.5, -3.0}, {3.5, 3.0}});
    s.ellipses.push_back({{1.5, 0.0}, 0.25, 0.25, 0});
    auto located_on_column = [&](const FeatureParams& p) {
      EndRig rig(p);
      rig.extract(s);
      int located = 0;
      for (int f : rig.features_on(1))
        located += (rig.item(f).end_sigma_m[0] > 0.0f) + (rig.item(f).end_sigma_m[1] > 0.0f);
      return located;
    };
    FeatureParams p;
    p.wall_end_min_sin = 0.0;
    p.wall_end_max_gap_m = 10.0;
    CHECK(located_on_column(p) == 0);
  }
  SECTION("the grazing margin") {
    Scene s;
    s.segments.push_back({{0.3, 0.3}, {5.2, 0.3}});
    auto located_at_breaks = [&](const FeatureParams& p) {
      EndRig rig(p);
      rig.extract(s);
      int located = 0;
      for (int f : rig.features_on(0))
        for (int side = 0; side < 2; ++side) {
          const Feature& F = rig.item(f);
          const int next = (side == 0 ? F.first_beam : F.last_beam) + (side == 0 ? -1 : 1);
          if (next >= 0 && next < 682 && rig.hit[next] == 0) located += F.end_sigma_m[side] > 0.0f;
        }
      return located;
    };
    FeatureParams p;
    p.wall_end_min_sin = 0.0;      // the beams at the break run within 5 deg of the wall ...
    p.wall_end_max_gap_m = 10.0;   // ... and tens of cm apart along it
    CHECK(located_at_breaks(p) == 0);
  }
}
