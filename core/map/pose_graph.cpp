#include "core/map/pose_graph.hpp"

#include <Eigen/Sparse>
#include <Eigen/SparseCholesky>
#include <cmath>

namespace splam::core {

namespace {

Eigen::Matrix2d rot(double th) {
  Eigen::Matrix2d R;
  const double c = std::cos(th), s = std::sin(th);
  R << c, -s, s, c;
  return R;
}

}  // namespace

PoseGraph::PoseGraph(int node_capacity, int edge_capacity)
    : node_capacity_(static_cast<std::size_t>(std::max(node_capacity, 1))),
      edge_capacity_(static_cast<std::size_t>(std::max(edge_capacity, 0))) {
  nodes_.reserve(node_capacity_);
  edges_.reserve(edge_capacity_);
}

void PoseGraph::clear() {
  nodes_.clear();
  edges_.clear();
  refused_ = 0;
}

int PoseGraph::add_node(const Pose2& T_map_node) {
  if (nodes_.size() >= node_capacity_) {
    ++refused_;
    return -1;
  }
  nodes_.push_back(T_map_node);
  return static_cast<int>(nodes_.size()) - 1;
}

bool PoseGraph::add_edge(int from, int to, const Pose2& Z_from_to, const Eigen::Matrix3d& information) {
  if (from < 0 || to < 0 || from == to || from >= node_count() || to >= node_count()) return false;
  if (edges_.size() >= edge_capacity_) {
    ++refused_;
    return false;
  }
  edges_.push_back({from, to, Z_from_to, information});
  return true;
}

Eigen::Vector3d PoseGraph::error(const PoseGraphEdge& e) const {
  const Pose2& a = nodes_[static_cast<std::size_t>(e.from)];
  const Pose2& b = nodes_[static_cast<std::size_t>(e.to)];
  const Eigen::Vector2d d = rot(a.th_rad).transpose() * (b.translation() - a.translation()) - e.Z_from_to.translation();
  Eigen::Vector3d r;
  r.head<2>() = rot(e.Z_from_to.th_rad).transpose() * d;
  r(2) = wrap_angle(b.th_rad - a.th_rad - e.Z_from_to.th_rad);
  return r;
}

double PoseGraph::chi2(const PoseGraphEdge& e) const {
  const Eigen::Vector3d r = error(e);
  return r.dot(e.information * r);
}

double PoseGraph::total_chi2() const {
  double s = 0.0;
  for (const PoseGraphEdge& e : edges_) s += chi2(e);
  return s;
}

PoseGraphStats PoseGraph::optimize(int max_iterations) {
  PoseGraphStats st;
  st.chi2_before = total_chi2();
  st.chi2_after = st.chi2_before;
  const int n = node_count();
  if (n < 2 || edges_.empty()) return st;
  const int dim = 3 * (n - 1);  // node 0 fixed
  std::vector<Eigen::Triplet<double>> trip;
  trip.reserve(edges_.size() * 36 + static_cast<std::size_t>(dim));
  Eigen::VectorXd b(dim);
  Eigen::SimplicialLDLT<Eigen::SparseMatrix<double>> solver;
  bool pattern_known = false;
  for (int it = 0; it < max_iterations; ++it) {
    trip.clear();
    b.setZero();
    for (const PoseGraphEdge& e : edges_) {
      const Pose2& a = nodes_[static_cast<std::size_t>(e.from)];
      const Pose2& c = nodes_[static_cast<std::size_t>(e.to)];
      const Eigen::Matrix2d RzT = rot(e.Z_from_to.th_rad).transpose();
      const Eigen::Matrix2d RaT = rot(a.th_rad).transpose();
      const Eigen::Vector2d dt = c.translation() - a.translation();
      Eigen::Matrix2d dRaT;  // d(R_a^T)/d(th_a)
      const double ca = std::cos(a.th_rad), sa = std::sin(a.th_rad);
      dRaT << -sa, ca, -ca, -sa;
      Eigen::Matrix3d A = Eigen::Matrix3d::Zero(), B = Eigen::Matrix3d::Zero();
      A.topLeftCorner<2, 2>() = -RzT * RaT;
      A.block<2, 1>(0, 2) = RzT * dRaT * dt;
      A(2, 2) = -1.0;
      B.topLeftCorner<2, 2>() = RzT * RaT;
      B(2, 2) = 1.0;
      const Eigen::Vector3d r = error(e);
      const Eigen::Matrix3d& W = e.information;
      const int ia = 3 * (e.from - 1), ib = 3 * (e.to - 1);
      const Eigen::Matrix3d Haa = A.transpose() * W * A, Hab = A.transpose() * W * B, Hbb = B.transpose() * W * B;
      const Eigen::Vector3d ga = A.transpose() * W * r, gb = B.transpose() * W * r;
      for (int i = 0; i < 3; ++i)
        for (int j = 0; j < 3; ++j) {
          if (ia >= 0) trip.emplace_back(ia + i, ia + j, Haa(i, j));
          if (ib >= 0) trip.emplace_back(ib + i, ib + j, Hbb(i, j));
          if (ia >= 0 && ib >= 0) {
            trip.emplace_back(ia + i, ib + j, Hab(i, j));
            trip.emplace_back(ib + j, ia + i, Hab(i, j));
          }
        }
      if (ia >= 0) b.segment<3>(ia) += ga;
      if (ib >= 0) b.segment<3>(ib) += gb;
    }
    // A tiny damping keeps a node that only weak edges reach solvable.
    for (int i = 0; i < dim; ++i) trip.emplace_back(i, i, 1e-9);
    Eigen::SparseMatrix<double> H(dim, dim);
    H.setFromTriplets(trip.begin(), trip.end());
    if (!pattern_known) {
      solver.analyzePattern(H);
      pattern_known = true;
    }
    solver.factorize(H);
    if (solver.info() != Eigen::Success) return st;
    const Eigen::VectorXd dx = solver.solve(-b);
    if (solver.info() != Eigen::Success || !dx.allFinite()) return st;
    double step = 0.0;
    for (int k = 1; k < n; ++k) {
      Pose2& p = nodes_[static_cast<std::size_t>(k)];
      const int o = 3 * (k - 1);
      p.x_m += dx(o);
      p.y_m += dx(o + 1);
      p.th_rad = wrap_angle(p.th_rad + dx(o + 2));
      step = std::max({step, std::abs(dx(o)), std::abs(dx(o + 1)), std::abs(dx(o + 2))});
    }
    st.iterations = it + 1;
    st.solved = true;
    if (step < 1e-6) break;
  }
  st.chi2_after = total_chi2();
  return st;
}

}  // namespace splam::core
