#pragma once
// A 2-D pose graph: nodes are poses in the map frame, edges are measured relative poses with
// their information. optimize() is Gauss-Newton over every node but the first (held fixed: the
// start is exact), on the sparse normal equations.
//
// The edge error is e = [R_z^T (R_i^T (t_j - t_i) - t_z); wrap(th_j - th_i - th_z)]: the
// measured pose of j in i's frame compared with the estimated one, in the measurement's frame.
//
// Nodes and edges are stored in fixed capacity (refused and counted when full). optimize()
// allocates (the sparse factorization): it runs on a loop-closure event, not on every scan.
#include <Eigen/Core>
#include <cstdint>
#include <vector>

#include "core/geometry/pose2.hpp"

namespace splam::core {

struct PoseGraphEdge {
  int from = 0, to = 0;
  Pose2 Z_from_to{};                                   // measured pose of `to` in `from`'s frame
  Eigen::Matrix3d information = Eigen::Matrix3d::Identity();  // of e (x, y, th)
};

struct PoseGraphStats {
  int iterations = 0;
  double chi2_before = 0.0, chi2_after = 0.0;
  bool solved = false;  // false: the normal equations could not be factored (nothing changed)
};

class PoseGraph {
 public:
  PoseGraph(int node_capacity, int edge_capacity);

  void clear();
  /// A node at pose T; its index, or -1 when full (counted).
  int add_node(const Pose2& T_map_node);
  /// An edge between existing nodes; false when full (counted) or the nodes are invalid.
  bool add_edge(int from, int to, const Pose2& Z_from_to, const Eigen::Matrix3d& information);

  int node_count() const { return static_cast<int>(nodes_.size()); }
  int edge_count() const { return static_cast<int>(edges_.size()); }
  std::uint64_t refused() const { return refused_; }
  const Pose2& pose(int node) const { return nodes_[static_cast<std::size_t>(node)]; }
  void set_pose(int node, const Pose2& T) { nodes_[static_cast<std::size_t>(node)] = T; }
  const PoseGraphEdge& edge(int i) const { return edges_[static_cast<std::size_t>(i)]; }

  /// The error of an edge at the current poses, and its chi^2 (e^T information e).
  Eigen::Vector3d error(const PoseGraphEdge& e) const;
  double chi2(const PoseGraphEdge& e) const;
  double total_chi2() const;

  /// Gauss-Newton from the current poses until the step is below 1e-6 (m and rad) or after
  /// max_iterations. Node 0 stays where it is.
  PoseGraphStats optimize(int max_iterations = 10);

 private:
  std::size_t node_capacity_, edge_capacity_;
  std::vector<Pose2> nodes_;
  std::vector<PoseGraphEdge> edges_;
  std::uint64_t refused_ = 0;
};

}  // namespace splam::core
