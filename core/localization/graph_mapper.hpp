#pragma once
// Loop closure for the feature map: a pose graph beside the Localizer.
//
// Every node_spacing_m of travel the current estimate becomes a node. Consecutive nodes are
// joined by the estimate's own motion (an edge as tight as the localizer's covariance there:
// loose only in the directions the scans left to the odometry). The map is cut into
// submaps: the features first seen while submap_nodes consecutive nodes were made. At each new
// node the scan is matched again against each submap it was matched to, alone
// (Localizer::match_submap, no odometry prior), and each match is an edge to the node from the
// submap's node nearest the match (a submap is not rigid over its length), with the scan's
// information (none in the directions the submap leaves unconstrained) and the submap's own
// error. A match against a submap made long before (loop_submap_gap submaps back or more) that
// disagrees with the estimate closes a loop: the graph is optimized, each part of each feature
// moves with the correction of the node nearest it among those that saw the feature, and the
// Localizer's pose with the newest node's. Past scans' poses are kept with their node (blended
// toward the next), so the whole trajectory follows.
//
// This closes the loops the Localizer's own association reaches (the drift within its gates);
// a global matcher for larger ones (and kidnapping) is for later. Nodes, edges, submaps and
// the trajectory are stored in fixed capacity; the optimization allocates (sparse Cholesky) and
// runs only on a loop's event.
//
// Two ways to run it. after_scan() does everything at the scan that closed the loop (the offline
// tools). The daemon keeps the solve off the scan path with the step API: record() at every
// scan; when wants_optimization(), begin_optimization() copies the graph to be solved; solve()
// works on that copy only, on any thread, while record() goes on; apply_optimization() at a
// later scan of the caller's choosing moves the map, the pose and the nodes made meanwhile (with
// the newest solved node, as the pose). One optimization is in flight at a time; a loop closed
// meanwhile is optimized after it.
#include <Eigen/Core>
#include <Eigen/LU>
#include <cstdint>
#include <vector>

#include "core/geometry/pose2.hpp"
#include "core/localization/localizer.hpp"
#include "core/map/pose_graph.hpp"

namespace splam::core {

struct GraphMapperParams {
  bool enabled = false;
  double node_spacing_m = 0.5;      // a node every this much travel ...
  double node_spacing_rad = 0.35;   // ... or this much turn
  int submap_nodes = 8;             // nodes per submap
  int max_submap_edges = 3;         // submaps a node is matched against (those holding most points)
  int loop_submap_gap = 3;          // a submap this many before the current one closes a loop
  double loop_trigger_m = 0.01;     // ... when its match disagrees with the estimate by this
  double loop_trigger_rad = 0.002;  // ... or this
  // The edge between consecutive nodes (the estimate's own motion): its standard deviations.
  double motion_sigma_m_per_sqrt_m = 0.02;
  double motion_sigma_rad_per_sqrt_m = 0.01;
  double motion_sigma_rad_per_rad = 0.02;
  double motion_sigma_floor_m = 0.002;
  double motion_sigma_floor_rad = 0.002;
  // ... tightened by the Localizer's own covariance at the newer node plus this (the estimate is
  // locally precise wherever the scans constrain it: only its unconstrained directions are loose).
  // Rotunda seeds 1-8: 0.041 m mean ATE RMSE with 3 mm / 1 mrad, 0.043 m with 5 mm / 2 mrad,
  // 0.060 m with the motion model alone (the graph then bends the precise local chain to fit
  // the submap matches' few-centimetre errors).
  bool motion_from_covariance = true;
  double covariance_floor_m = 0.003;
  double covariance_floor_rad = 0.001;
  double submap_information_scale = 1.0;  // a submap edge's information: the scan's times this
  // ... and the submap's own error relative to the node the edge hangs from (the scan's
  // information assumes an exact map): standard deviations added to the scan's.
  double submap_sigma_m = 0.02;
  double submap_sigma_rad = 0.005;
  // A submap match that moves the pose further than this from the estimate is a wrong match:
  // drift this large is for a global matcher.
  double max_match_correction_m = 0.2;
  double max_match_correction_rad = 0.05;
  int iterations = 10;              // Gauss-Newton iterations per optimization
  // The daemon (step API): an optimization begun at scan k is applied at scan k + this under
  // --sim and --replay (on the robot: the first scan after its solve finished). 1 is the robot's
  // case while a solve takes less than a scan period: 23 ms with 1 000 nodes, 193 ms with 4 000
  // (bench-graph). Corridors seed 1: 0.039 m ATE with 1, 0.047 m with 2, 0.056 m with 3.
  int apply_after_scans = 1;
  int node_capacity = 20000;
  int edge_capacity = 100000;
  int submap_capacity = 4000;
  int trajectory_capacity = 200000;  // scans whose corrected pose is kept
};

struct GraphStep {
  int node = -1;         // node made at this scan, or -1
  int edges = 0;         // submap edges added
  int loop_edges = 0;    // ... of which close a loop
  bool optimized = false;  // after_scan, apply_optimization: the map and pose were moved
  double correction_m = 0.0, correction_rad = 0.0;  // of the current pose by the optimization
  int moved_features = 0;
  double chi2_before = 0.0, chi2_after = 0.0;
};

class GraphMapper {
 public:
  explicit GraphMapper(const GraphMapperParams& params = {});

  const GraphMapperParams& params() const { return params_; }
  void reset();

  /// After each Localizer::process*() call, before the next: the node, edges and, on a loop,
  /// the optimization (features moved in loc's map, loc's pose corrected). Does nothing when
  /// disabled but keep the trajectory.
  GraphStep after_scan(Localizer& loc, const LocalizationResult& r);

  // The step API (see the top). record() is after_scan() without the optimization.
  GraphStep record(Localizer& loc, const LocalizationResult& r);
  /// A loop was closed and no optimization is in flight.
  bool wants_optimization() const { return pending_ && !in_flight_; }
  bool in_flight() const { return in_flight_; }
  /// Copies the graph to be solved (the nodes up to the newest); false when one is in flight.
  bool begin_optimization();
  /// Solves the copy. Touches nothing record(), corrected_pose() or the Localizer use, so it may
  /// run on another thread between begin_optimization() and apply_optimization().
  void solve();
  /// After solve(): the correction into the map, loc's pose, the nodes and the trajectory.
  /// Applied at a later scan than it began, the pose is matched again against the corrected map
  /// from its corrected place: meanwhile the localizer may have reached, by itself, the loop's
  /// old walls (which the correction barely moves), and moving it with the newest node's
  /// correction would then count the loop's error twice.
  GraphStep apply_optimization(Localizer& loc);

  /// Scans given to after_scan (those beyond trajectory_capacity are not kept).
  std::size_t scan_count() const { return trajectory_.size(); }
  /// The i-th scan's pose as the graph now places it: its online estimate moved by its node's
  /// correction, blended toward the next node's by its share of the scans between them (no
  /// steps in the trajectory where consecutive nodes were corrected differently).
  Pose2 corrected_pose(std::size_t i) const;

  const PoseGraph& graph() const { return graph_; }
  int submap_count() const { return static_cast<int>(submaps_.size()); }
  std::uint64_t loop_edges() const { return loop_edges_; }
  std::uint64_t optimizations() const { return optimizations_; }
  std::uint64_t refused() const { return refused_ + graph_.refused(); }

 private:
  struct Submap {
    int anchor = 0;             // node
    std::uint64_t first_scan = 0;  // features first seen from this scan on (to the next submap's)
  };
  struct ScanPose {
    int node = 0;             // the last node made at or before this scan
    std::uint64_t scan = 0;   // the Localizer's scan count
    Pose2 T_online{};         // the estimate as given (in the frame of the scans after `node`)
  };
  int submap_of(std::uint64_t first_scan) const;
  Eigen::Matrix3d motion_information(const Pose2& d) const;

  GraphMapperParams params_;
  PoseGraph graph_;
  PoseGraph work_;            // the copy being solved (step API)
  int work_last_ = -1;        // its newest node
  std::uint64_t work_scan_ = 0, last_scan_ = 0;  // the Localizer's scan count at begin, at record
  PoseGraphStats work_stats_;
  bool in_flight_ = false, pending_ = false;
  std::vector<Submap> submaps_;
  std::vector<ScanPose> trajectory_;
  /// The node a scan's pose hangs from (the last made at or before it).
  int node_of_scan(std::uint64_t scan) const;
  std::vector<std::uint64_t> node_scan_;  // the Localizer's scan count when each node was made
  // Each node's online pose as made (the frame of the scans before it) and after the correction
  // the correction applied while it was the newest (the frame of the scans after it).
  std::vector<Pose2> node_before_, node_after_;
  std::vector<Pose2> before_;  // node poses before an optimization
  std::vector<Pose2> correction_;  // and each node's correction by it (new * inverse(old))
  std::vector<int> slots_, points_, submap_points_, submap_ids_;
  std::uint64_t loop_edges_ = 0, optimizations_ = 0, refused_ = 0;
};

}  // namespace splam::core
