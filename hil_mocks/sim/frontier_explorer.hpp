#pragma once
// The frontier-exploration baseline (Yamauchi 1997: drive to the nearest boundary between
// known-free and unknown space) that the Sensor-based Random Tree explorer is compared against.
// The explorer's brain only: a log-odds occupancy grid fed with scans at the ESTIMATED pose,
// frontier clusters, and the path to the nearest reachable one as a few straight legs for a
// segment-tracking controller. Deterministic: the same calls give the same answers.
#include <cstddef>
#include <cstdint>
#include <optional>
#include <vector>

#include "core/geometry/pose2.hpp"
#include "core/scan/laser_scan.hpp"
#include "hil_mocks/world/world.hpp"

namespace splam::hil::sim {

struct FrontierExplorerParams {
  double cell_m = 0.05;
  double robot_radius_m = kRobotRadius_m;
  // Obstacles are inflated by radius + margin: the margin absorbs the cell quantization (a wall
  // anywhere in its cell, a leg anywhere in its cells) and some pose error.
  double margin_m = 0.10;
  // path_clear accepts legs this much nearer to obstacles than planning does: each new noisy scan
  // puts a few hits a little nearer, and a path planned right at the inflation edge would
  // otherwise be "blocked" over and over by the same wall.
  double recheck_slack_m = 0.05;
  // Within near_robot_m of the robot, unknown cells are traversable (its own footprint and the
  // blind wedge behind the laser are never seen) and the clearance may drop to near_clearance_m
  // (the robot may already stand inside the margin and must be able to leave).
  double near_robot_m = 0.5;
  double near_clearance_m = 0.29;
  double free_range_m = 4.0;      // a no-return beam clears cells up to here
  double hit_free_stop_m = 0.05;  // a beam clears cells up to this short of its hit: grazing
                                  // beams must not erase the wall they end on
  float hit_log_odds = 0.85f;
  float miss_log_odds = -0.4f;
  float min_log_odds = -2.0f, max_log_odds = 3.5f;  // clamped, so the grid can change its mind
  float occupied_log_odds = 0.0f;  // an observed cell above is occupied, otherwise free
  double min_frontier_m = 0.3;     // smaller clusters (cells x cell_m) are ignored
  // Targets nearer than this by path are taken only when nothing farther remains: the nearest
  // frontier cell is often just beside the robot (the edge of its blind wedge).
  double min_goal_m = 0.5;
  double blacklist_radius_m = 0.4;  // targets this close together count as the same target
  int max_attempts = 4;             // a target chosen this many times is never chosen again
};

class FrontierExplorer {
 public:
  enum class Cell : std::uint8_t { kUnknown, kFree, kOccupied };

  /// One frontier cluster that counts (at least min_frontier_m), for drawing and inspection.
  struct Frontier {
    std::vector<core::Vec2> cells_m;  // cell centres, in grid order
    core::Vec2 centroid_m{0.0, 0.0};
    double length_m = 0.0;  // cells x cell_m
  };

  /// The grid covers `bounds` in the map frame (allocated here, never grown); cell (i, j) covers
  /// [origin + cell i, origin + cell (i+1)), anchored at multiples of cell_m like FreeSpace's.
  /// Throws std::invalid_argument on a bad cell size or an empty box.
  explicit FrontierExplorer(const Box2& bounds, const FrontierExplorerParams& params = {});

  /// Updates the grid from one scan at the laser's estimated pose: free along each beam up to its
  /// hit, occupied at the hit; no-return beams free up to free_range_m; other codes ignored.
  void integrate(const core::LaserScan& scan, const core::Pose2& T_map_laser);

  /// The path to the nearest reachable frontier cluster (by path length over the inflated grid),
  /// ending on its cell nearest by path (at least min_goal_m away when any is): path[0] is the
  /// robot's position, then the waypoints of straight legs (line-of-sight pruned on the inflated
  /// grid). False (path empty) when no reachable frontier remains: exploration is done.
  /// Each call counts an attempt at the chosen target; call it when the last path was finished or
  /// blocked.
  bool next_path(const core::Pose2& T_map_base, std::vector<core::Vec2>& path);

  /// Whether every leg of `path` is still traversable on the current grid. path[0] stands for the
  /// robot (pass its current position followed by the waypoints still ahead): the allowances near
  /// the robot apply around it. False for an empty path.
  bool path_clear(const std::vector<core::Vec2>& path) const;

  // The grid, to draw or inspect. Indices outside the grid read as unknown / no clearance.
  int nx() const { return nx_; }
  int ny() const { return ny_; }
  double cell_m() const { return p_.cell_m; }
  core::Vec2 origin_m() const { return origin_m_; }  // the corner of cell (0, 0)
  bool cell_of(const core::Vec2& p_map, int& ix, int& iy) const;
  core::Vec2 cell_center(int ix, int iy) const;
  Cell cell(int ix, int iy) const;
  Cell cell_at(const core::Vec2& p_map) const;
  float log_odds(int ix, int iy) const;
  /// Distance from the cell's centre to the nearest occupied cell's centre, capped a little above
  /// the inflation radius.
  double clearance_m(int ix, int iy) const;
  double inflation_radius_m() const { return inflate_m_; }
  std::size_t free_count() const { return free_count_; }
  std::size_t occupied_count() const { return occupied_count_; }
  std::size_t unknown_count() const { return unknown_count_; }

  /// The clusters that count (computed on the call).
  std::vector<Frontier> frontiers() const;
  /// The target of the last next_path that found one.
  std::optional<core::Vec2> target() const { return target_; }
  /// The targets given up on (chosen max_attempts times).
  std::vector<core::Vec2> blacklisted() const;
  const FrontierExplorerParams& params() const { return p_; }

 private:
  struct StencilCell {
    int di, dj;
    float distance_m;
  };
  struct TargetRecord {
    core::Vec2 point_m;
    int attempts;
  };

  int col(std::size_t k) const { return static_cast<int>(k % static_cast<std::size_t>(nx_)); }
  int row(std::size_t k) const { return static_cast<int>(k / static_cast<std::size_t>(nx_)); }
  std::size_t index(int ix, int iy) const { return static_cast<std::size_t>(iy) * static_cast<std::size_t>(nx_) + ix; }
  Cell state(std::size_t k) const;
  core::Vec2 center(std::size_t k) const;
  void update_cell(std::size_t k, float delta);
  void stamp_clearance(std::size_t k);
  void rebuild_clearance();
  bool is_frontier(std::size_t k) const;
  void label_frontiers(std::vector<int>& label, std::vector<int>& cluster_size) const;
  bool traversable(std::size_t k, const core::Vec2& robot_m, double min_clearance_m) const;
  bool segment_clear(const core::Vec2& a, const core::Vec2& b, const core::Vec2& robot_m,
                     double min_clearance_m) const;
  bool is_blacklisted(const core::Vec2& p) const;
  template <class Fn>
  void walk_cells(const core::Vec2& a, const core::Vec2& b, Fn&& fn) const;

  FrontierExplorerParams p_;
  double inflate_m_ = 0.0, clearance_cap_m_ = 0.0;
  int min_frontier_cells_ = 1;
  core::Vec2 origin_m_{0.0, 0.0};
  int nx_ = 0, ny_ = 0;
  std::vector<float> log_odds_;
  std::vector<std::uint32_t> stamp_;  // the scan that last updated the cell; 0: never observed
  std::vector<float> clearance_m_;
  std::vector<StencilCell> stencil_;
  std::uint32_t scan_id_ = 0;
  bool clearance_stale_ = false;  // an occupied cell turned free: the field needs a rebuild
  std::size_t free_count_ = 0, occupied_count_ = 0, unknown_count_ = 0;

  std::vector<TargetRecord> targets_;
  std::optional<core::Vec2> target_;

  // next_path's working buffers, kept to spare the allocations.
  std::vector<int> label_, cluster_size_, parent_;
  std::vector<double> cost_m_;
};

}  // namespace splam::hil::sim
