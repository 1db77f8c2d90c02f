#pragma once
// The Sensor-based Random Tree's data (Oriolo, Vendittelli, Freda, Franceschini 2004; the paper's
// section 3): nodes, each a configuration with the Local Safe Region (LSR) perceived there, and the
// Safe Region, their union. The LSR is kept in the node's own frame (per-direction ranges relative
// to its heading), so a correction of the map moves a node and its LSR together (relocate()).
//
// Everything is allocated at construction (capacity x lsr_bins ranges); no member allocates
// afterwards. Which nodes' LSRs can hold a point is answered from a uniform grid of cell
// perception_radius_m (the 3 x 3 cells round the point), so validity checks cost the same
// whatever the size of the tree.
#include <cstdint>
#include <span>
#include <vector>

#include "core/geometry/pose2.hpp"
#include "core/planner/planner_params.hpp"
#include "core/scan/laser_scan.hpp"

namespace splam::core {

struct SrtNode {
  Pose2 T_map_node{};
  int parent = -1;
  std::uint64_t scan = 0;   // the scan it was perceived at (its pose follows that scan's correction)
  float reach_m = 0.0f;     // the LSR's largest range
  float ball_m = 0.0f;      // its smallest range over the seen directions (SRT-Ball's radius)
  int failed_draws = 0;
  bool exhausted = false;   // nothing valid left to draw here
  bool finished = false;    // its LSR is complete (finish_node)
  double path_m = 0.0;      // length of the tree path from the root
};

class SrtTree {
 public:
  explicit SrtTree(const PlannerParams& params);

  void clear();
  int size() const { return count_; }
  bool full() const { return count_ >= params_.capacity; }
  const SrtNode& node(int i) const { return nodes_[static_cast<std::size_t>(i)]; }
  SrtNode& mutable_node(int i) { return nodes_[static_cast<std::size_t>(i)]; }
  const PlannerParams& params() const { return params_; }
  int bins() const { return bins_; }

  /// [rt] A new node at T_map_node (the robot's pose), child of parent (-1 for the root); -1 when full.
  int begin_node(const Pose2& T_map_node, int parent, std::uint64_t scan);
  /// [rt] Adds one scan taken at the node (T_map_laser: the laser's pose at the scan) to its LSR.
  void add_scan(int node, const LaserScan& scan, const Pose2& T_map_laser);
  /// [rt] Completes the LSR (shape, keep-out zones and boundary, reach) and indexes the node.
  void finish_node(int node);

  /// The LSR's range of the node in bin b (node frame), and bin b's direction in the map frame.
  double range(int node, int b) const { return ranges_[idx(node, b)]; }
  double bin_angle_map(int node, int b) const;
  int bin_of(int node, double angle_map_rad) const;
  bool bin_seen(int node, int b) const { return (flags_[idx(node, b)] & kSeen) != 0; }
  /// A bin whose beams met nothing within the perception radius, or the far side of an occlusion
  /// edge (the LSR's boundary there is not an obstacle: a frontier unless another LSR covers it).
  bool bin_free(int node, int b) const { return (flags_[idx(node, b)] & kFree) != 0; }

  /// [rt] Is p (map frame) inside the node's LSR by more than tol_m?
  bool in_lsr(int node, const Vec2& p, double tol_m = 0.0) const;
  /// [rt] Is p inside some finished node's LSR other than `except` (by more than tol_m)? Returns
  /// that node, or -1.
  int covering_node(const Vec2& p, int except = -1, double tol_m = 0.0) const;
  /// [rt] The node's free arcs: its free bins whose boundary point no other LSR covers, in runs at
  /// least min_free_arc_rad wide. Writes the bins to out (at most out.size()), returns how many.
  int free_arcs(int node, std::span<int> out) const;

  /// [rt] The tree path from node a to node b (a, ..., b, through their common ancestor), into out;
  /// returns its length in nodes (0 when out is too small).
  int path(int a, int b, std::span<int> out) const;

  /// Re-expresses every node after a map correction: pose_of_scan(scan) gives the corrected pose
  /// of the scan a node was perceived at. LSRs move with their nodes; the index is rebuilt.
  template <typename PoseOfScan>
  void relocate(PoseOfScan&& pose_of_scan) {
    for (int i = 0; i < count_; ++i) nodes_[static_cast<std::size_t>(i)].T_map_node = pose_of_scan(nodes_[static_cast<std::size_t>(i)].scan);
    rebuild_index();
  }

  /// Nodes examined by covering_node() since construction (the cost of validity checks).
  std::uint64_t index_probes() const { return probes_; }

 private:
  enum : std::uint8_t { kSeen = 1, kFree = 2 };
  std::size_t idx(int node, int b) const {
    return static_cast<std::size_t>(node) * static_cast<std::size_t>(bins_) + static_cast<std::size_t>(b);
  }
  /// [rt] The disk-travel limit of an obstacle at (rho, phi) (node frame) on the bins near phi.
  void constrain(int node, double rho, double phi);
  void constrain_by_unseen(int node);
  void index_insert(int node);
  void rebuild_index();
  std::uint32_t bucket(std::int64_t cx, std::int64_t cy) const;
  std::int64_t cell(double v) const;

  PlannerParams params_;
  int bins_ = 180;
  double bin_rad_ = 0.0;
  int count_ = 0;
  std::vector<SrtNode> nodes_;
  std::vector<float> ranges_;      // capacity x bins: the LSR (while perceiving: the disk constraint)
  std::vector<float> raw_min_;     // capacity x bins: nearest return per bin (while perceiving)
  std::vector<std::uint8_t> flags_;
  std::vector<std::uint8_t> jump_;  // finish_node(): occlusion edges found
  // Spatial index: hash of the node's grid cell -> singly linked list of nodes.
  std::vector<std::int32_t> head_, next_;
  std::vector<std::int64_t> node_cx_, node_cy_;
  double cell_m_ = 4.0;
  mutable std::uint64_t probes_ = 0;
  // path(): marks of a's ancestors.
  mutable std::vector<std::uint32_t> mark_;
  mutable std::uint32_t mark_stamp_ = 0;
};

}  // namespace splam::core
