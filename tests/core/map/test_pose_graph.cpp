#include <catch2/catch.hpp>
#include <cmath>
#include <random>
#include <vector>

#include "core/map/pose_graph.hpp"

using namespace splam::core;

namespace {
Eigen::Matrix3d info_of(double sigma_m, double sigma_rad) {
  return Eigen::Vector3d(1.0 / (sigma_m * sigma_m), 1.0 / (sigma_m * sigma_m), 1.0 / (sigma_rad * sigma_rad)).asDiagonal();
}
double pos_err(const Pose2& a, const Pose2& b) { return (a.translation() - b.translation()).norm(); }
}  // namespace

TEST_CASE("pose graph edge error is zero at the measured relative pose and grows with its offset", "[core][map]") {
  PoseGraph g(4, 4);
  const Pose2 a{1.0, 2.0, 0.7}, b{2.5, 1.0, -0.4};
  REQUIRE(g.add_node(a) == 0);
  REQUIRE(g.add_node(b) == 1);
  REQUIRE(g.add_edge(0, 1, between(a, b), info_of(0.01, 0.01)));
  CHECK(g.error(g.edge(0)).norm() < 1e-12);
  g.set_pose(1, Pose2{2.5 + 0.01, 1.0, -0.4});
  // 1 cm off in the map frame is 1 cm in the edge's frame: chi2 = (0.01/0.01)^2.
  CHECK(g.chi2(g.edge(0)) == Approx(1.0).epsilon(1e-6));
}

TEST_CASE("pose graph closes a square loop: biased odometry is bent back onto the loop edge", "[core][map]") {
  // A 4 x 4 m square driven in 16 steps of 1 m with a turn of 90 deg at each corner; the
  // odometry edges carry 2 % too much distance and 1 deg per step too much turn; one loop edge
  // from the last node to the first says where the robot really is.
  std::vector<Pose2> truth;
  Pose2 t{};
  truth.push_back(t);
  for (int i = 1; i <= 16; ++i) {
    const double turn = (i % 4 == 0) ? std::numbers::pi / 2 : 0.0;
    t = t * Pose2{1.0, 0.0, turn};
    truth.push_back(t);
  }
  PoseGraph g(64, 64);
  Pose2 dead = truth[0];
  g.add_node(dead);
  for (int i = 1; i <= 16; ++i) {
    Pose2 z = between(truth[static_cast<std::size_t>(i) - 1], truth[static_cast<std::size_t>(i)]);
    z.x_m *= 1.02;
    z.th_rad += 0.0175;
    dead = dead * z;
    REQUIRE(g.add_node(dead) == i);
    REQUIRE(g.add_edge(i - 1, i, z, info_of(0.02, 0.02)));
  }
  const double before = pos_err(g.pose(16), truth[16]);
  REQUIRE(before > 0.5);
  REQUIRE(g.add_edge(0, 16, between(truth[0], truth[16]), info_of(0.005, 0.002)));
  const double chi_before = g.total_chi2();
  const PoseGraphStats st = g.optimize(20);
  CHECK(st.solved);
  CHECK(st.chi2_after < 0.1 * chi_before);
  // Node 0 stays; the loop's end comes to within a few millimetres of the truth.
  CHECK(pos_err(g.pose(0), truth[0]) == 0.0);
  CHECK(pos_err(g.pose(16), truth[16]) < 0.02);
  double worst = 0.0;
  for (int i = 0; i <= 16; ++i) worst = std::max(worst, pos_err(g.pose(i), truth[static_cast<std::size_t>(i)]));
  CHECK(worst < 0.5 * before);
}

TEST_CASE("pose graph: an edge with no information in one direction leaves it to the others", "[core][map]") {
  // Three nodes on a line; the direct edge 0 -> 2 knows only y (a corridor's cross-track); x is
  // held by the chain. The solve must not fail on the singular edge.
  PoseGraph g(3, 3);
  g.add_node({0, 0, 0});
  g.add_node({1.0, 0.05, 0});
  g.add_node({2.0, 0.10, 0});
  g.add_edge(0, 1, Pose2{1.0, 0.0, 0.0}, info_of(0.05, 0.01));
  g.add_edge(1, 2, Pose2{1.0, 0.0, 0.0}, info_of(0.05, 0.01));
  Eigen::Matrix3d only_y = Eigen::Matrix3d::Zero();
  only_y(1, 1) = 1e6;
  g.add_edge(0, 2, Pose2{5.0, 0.0, 0.0}, only_y);  // its x (5 m) is wrong and must not matter
  const PoseGraphStats st = g.optimize();
  REQUIRE(st.solved);
  CHECK(g.pose(2).x_m == Approx(2.0).margin(1e-6));
  CHECK(g.pose(2).y_m == Approx(0.0).margin(1e-3));
}

TEST_CASE("pose graph refuses nodes and edges beyond its capacity and invalid edges, and counts them", "[core][map]") {
  PoseGraph g(2, 1);
  CHECK(g.add_node({}) == 0);
  CHECK(g.add_node({1, 0, 0}) == 1);
  CHECK(g.add_node({2, 0, 0}) == -1);
  CHECK_FALSE(g.add_edge(0, 0, {}, Eigen::Matrix3d::Identity()));  // to itself
  CHECK_FALSE(g.add_edge(0, 5, {}, Eigen::Matrix3d::Identity()));  // no such node
  CHECK(g.add_edge(0, 1, {1, 0, 0}, Eigen::Matrix3d::Identity()));
  CHECK_FALSE(g.add_edge(1, 0, {-1, 0, 0}, Eigen::Matrix3d::Identity()));
  CHECK(g.refused() == 2);
  CHECK(g.node_count() == 2);
  CHECK(g.edge_count() == 1);
  // Consistent already: optimizing changes nothing.
  g.optimize();
  CHECK(g.pose(1).x_m == Approx(1.0));
}
