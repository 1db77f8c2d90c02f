#pragma once
// Exploration by a Sensor-based Random Tree (Oriolo, Freda et al.; the paper's section 3) with
// frontier-biased draws (Freda and Oriolo 2005) and localization-aware choice of the next target
// (the paper's integrated exploration). The explorer turns scans and goal results into motion
// goals for the controller (core/control): a straight segment inside the Safe Region, or a turn in
// place; it never commands velocities itself.
//
// The cycle at a node: perceive (the scan on arrival; where the 120 degrees the laser cannot see
// lead to unexplored space, turn in place and perceive again), then draw directions, biased to the
// node's free arcs, and candidates at step_fraction of the LSR's extent there; a candidate is
// valid outside every other LSR and at least min_step_m away. Up to candidates_per_step valid ones
// are scored (expected new area, weighed by how well the localizer will hold the pose there and
// on the way) and the best becomes the next node. With none valid after max_failed_draws draws the
// node is exhausted and the robot goes, along the tree, straight to the nearest node (by tree
// path) that still has free arcs: backtracking parent by parent would redraw at every exhausted
// node on the way (later SRT work does the same). With no such node left exploration is complete:
// the robot returns to the root and stops, or patrols between tree nodes until patrol_until_s.
//
// Deterministic: the draws come from a SplitMix64 generator seeded by reset(); equal inputs give
// equal trees and goals, bit for bit. Allocated at construction; on_scan() and on_goal_result()
// do not allocate.
#include <cstdint>
#include <span>
#include <vector>

#include "core/geometry/pose2.hpp"
#include "core/map/feature_map.hpp"
#include "core/planner/localizability.hpp"
#include "core/planner/planner_params.hpp"
#include "core/planner/srt_tree.hpp"
#include "core/scan/laser_scan.hpp"

namespace splam::core {

enum class ExplorerState : std::uint8_t {
  kIdle,        // before reset()
  kPerceiving,  // at a new node: the next scan builds its LSR
  kTurning,     // at a new node: turning in place to see what the laser could not
  kPlanning,    // a plan is due at the next scan
  kMoving,      // to the chosen candidate (the next node)
  kTraversing,  // along the tree to a node with free arcs left
  kReturning,   // exploration complete (or the tree full, or asked): back to the root
  kPatrolling,  // after exploring: between tree nodes until patrol_until_s
  kFinished,    // at the root, stopped
  kStopped,     // stopped by request (stop()): no goals until resume
};
const char* explorer_state_name(ExplorerState s);

struct MotionGoal {
  enum class Kind : std::uint8_t { kNone, kSegment, kTurn };
  Kind kind = Kind::kNone;
  Vec2 from{0.0, 0.0}, to{0.0, 0.0};  // kSegment: map frame
  double heading_rad = 0.0;           // kTurn: the heading to reach
  int target_node = -1;               // the node the segment ends at (-1: a candidate)
  std::uint32_t id = 0;               // a new goal, a new id
};

/// The last planning step's figures (status, benchmarks, tests).
struct PlanStats {
  int draws = 0, valid = 0;
  double best_utility = 0.0, best_gain_m2 = 0.0, best_loc = 0.0;
  int free_arc_bins = 0;
};

class SrtExplorer {
 public:
  explicit SrtExplorer(const PlannerParams& params);

  /// Starts a new tree; the next scan is the root's, at the pose given with it.
  void reset(std::uint64_t seed);

  /// One localized scan (T_map_base at the scan, scan_index the localizer's count, t_s the run's
  /// time). Builds the current node's LSR while perceiving; plans when a plan is due.
  void on_scan(const LaserScan& scan, const Pose2& T_map_base, const Pose2& T_base_laser, std::uint64_t scan_index,
               double t_s, const FeatureMap& map);
  /// The controller's end of the current goal: reached, or not (gave up, blocked).
  void on_goal_result(bool reached, const Pose2& T_map_base);

  /// Ends exploration where it is and holds (the daemon's `ctl stop`); resume() goes on.
  void stop();
  void resume();
  /// Back to the root along the tree, then finished (the daemon's `ctl home`, a low battery).
  void go_home();

  const MotionGoal& goal() const { return goal_; }
  ExplorerState state() const { return state_; }
  bool exploration_complete() const { return complete_; }
  bool tree_full() const { return tree_full_; }
  const SrtTree& tree() const { return tree_; }
  int current_node() const { return current_; }
  const PlanStats& last_plan() const { return stats_; }
  std::uint64_t plans() const { return plans_; }
  const PlannerParams& params() const { return params_; }

  /// After a map correction: re-expresses the tree (pose_of_scan(scan) is the corrected pose of
  /// a scan) and moves the current goal with its nodes.
  template <typename PoseOfScan>
  void relocate(PoseOfScan&& pose_of_scan) {
    Pose2 before{};
    const bool have = current_ >= 0;
    if (have) before = tree_.node(current_).T_map_node;
    tree_.relocate(pose_of_scan);
    if (have) relocate_goal(tree_.node(current_).T_map_node * before.inverse());
  }

  /// [planner] One planning step from node `from` (draws, validity, scoring): the index of the
  /// chosen candidate in candidate(), or -1. Public for tests and benchmarks.
  int plan_candidates(int from, const FeatureMap& map);
  Vec2 candidate(int i) const { return cand_[static_cast<std::size_t>(i)]; }
  double candidate_utility(int i) const { return cand_utility_[static_cast<std::size_t>(i)]; }
  int candidate_count() const { return n_cand_; }
  /// Is the straight segment a -> b inside the Safe Region all along (sampled every 0.1 m), each
  /// point by more than tol_m inside some LSR?
  bool segment_in_safe_region(const Vec2& a, const Vec2& b, double tol_m = 0.0) const;
  /// The clearance at q (inside the node's LSR) from the returns the node saw, as its LSR tells.
  double clearance_m(int node, const Vec2& q) const;
  /// Whether the directions the first scan at `node` did not see lead to unexplored space.
  bool unseen_sector_matters(int node) const;

 private:
  double uniform();  // [0, 1)
  bool ray_in_lsr(int node, const Vec2& q) const;
  Vec2 centred(int node, const Vec2& q) const;
  void plan(const FeatureMap& map, double t_s);
  /// The tree path from the current node to `target`, shortened where a straight leg stays in
  /// the Safe Region; starts its first leg. False when there is no such path.
  bool start_traverse(int target, ExplorerState state);
  void next_leg();
  void set_segment(const Vec2& from, const Vec2& to, int target_node);
  void set_turn(double heading_rad);
  void relocate_goal(const Pose2& T_new_old);
  int nearest_open_node();
  double candidate_utility(const Vec2& from, const Vec2& c, double gain_m2, double& loc) const;
  double expected_gain_m2(const Vec2& c, double heading_rad, std::span<const float> hit_range) const;

  PlannerParams params_;
  SrtTree tree_;
  LocalizabilityModel loc_;
  ExplorerState state_ = ExplorerState::kIdle;
  ExplorerState resume_state_ = ExplorerState::kPlanning;
  MotionGoal goal_;
  std::uint64_t rng_ = 0;
  int current_ = -1;      // the node the robot is at (or left from)
  int perceiving_ = -1;   // the node whose LSR is being built
  int node_scans_ = 0;
  int failures_ = 0;  // goals not reached in a row
  static constexpr int kMaxFailures = 4;
  bool complete_ = false, tree_full_ = false;
  PlanStats stats_;
  std::uint64_t plans_ = 0;
  // Candidates of the last plan.
  std::vector<Vec2> cand_;
  std::vector<double> cand_utility_;
  int n_cand_ = 0;
  std::vector<int> arcs_;
  std::vector<float> hits_;
  // Traversal along the tree.
  std::vector<int> path_;
  int path_len_ = 0, path_pos_ = 0;
  std::vector<double> dist_;
  std::vector<int> lca_;
  std::vector<std::uint8_t> anc_;
};

}  // namespace splam::core
