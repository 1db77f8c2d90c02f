#pragma once
// The spec's derived quantities: the reachable free space (cells of a 0.05 m grid anchored at the
// origin whose centre the robot can reach from the start, 8-connected, disk clear) and coverage
// (the fraction of those cells some beam of a true pose has passed over before hitting a wall).
#include <cmath>
#include <cstddef>
#include <cstdint>
#include <optional>
#include <vector>

#include "core/geometry/pose2.hpp"
#include "hil_mocks/world/world.hpp"

namespace splam::hil {

class FreeSpace {
 public:
  static constexpr double kCell_m = 0.05;
  /// The margin of cells around the walls' bounding box; reaching it means the walls leak.
  static constexpr double kMargin_m = 1.0;

  /// Flood fill from the world's start. A world loaded by World::load_* is known to be enclosed.
  static FreeSpace compute(const World& world, double robot_radius_m = kRobotRadius_m);
  /// Where the flood fill from the start escapes the walls' bounding box (nullopt: enclosed).
  static std::optional<core::Vec2> find_leak(const World& world, double robot_radius_m = kRobotRadius_m);

  /// Cell index along one axis: cell i covers [0.05 i, 0.05 (i+1)).
  static int cell_of(double coord_m) { return static_cast<int>(std::floor(coord_m / kCell_m)); }
  static core::Vec2 cell_center(int i, int j) { return {(i + 0.5) * kCell_m, (j + 0.5) * kCell_m}; }

  bool reachable(int i, int j) const {
    const int x = i - i0_, y = j - j0_;
    if (x < 0 || y < 0 || x >= nx_ || y >= ny_) return false;
    return state_[static_cast<std::size_t>(y) * nx_ + x] == kReachable;
  }
  bool reachable_at(core::Vec2 p) const { return reachable(cell_of(p.x()), cell_of(p.y())); }
  std::size_t reachable_count() const { return reachable_count_; }
  double area_m2() const { return static_cast<double>(reachable_count_) * kCell_m * kCell_m; }

  // The grid window (global cell indices i0..i0+nx-1, j0..j0+ny-1), for iteration and drawing.
  int i0() const { return i0_; }
  int j0() const { return j0_; }
  int nx() const { return nx_; }
  int ny() const { return ny_; }
  /// Dense index of a cell inside the window, or -1 outside.
  std::ptrdiff_t dense_index(int i, int j) const {
    const int x = i - i0_, y = j - j0_;
    if (x < 0 || y < 0 || x >= nx_ || y >= ny_) return -1;
    return static_cast<std::ptrdiff_t>(y) * nx_ + x;
  }
  bool reachable_dense(std::size_t k) const { return state_[k] == kReachable; }

 private:
  enum : std::uint8_t { kUnknown = 0, kReachable = 1, kBlocked = 2 };
  static FreeSpace flood(const World& world, double robot_radius_m, std::optional<core::Vec2>* leak);

  int i0_ = 0, j0_ = 0, nx_ = 0, ny_ = 0;
  std::vector<std::uint8_t> state_;
  std::size_t reachable_count_ = 0;
};

/// Which reachable cells beams have passed over. Keeps a reference to the FreeSpace.
class CoverageTracker {
 public:
  explicit CoverageTracker(const FreeSpace& free_space);

  /// [rt] Marks the reachable cells the segment from `origin` along `angle_rad` of `length_m`
  /// crosses (the beam up to its hit, or its maximum range). No allocation.
  void add_beam(core::Vec2 origin, double angle_rad, double length_m);
  /// [rt] Casts one beam and marks what it passed over; returns the hit like World::ray_cast.
  std::optional<RayHit> cast(const World& world, core::Vec2 origin, double angle_rad, double max_range_m);
  /// [rt] A whole scan from a true laser pose: beam k at T_world_laser.th + angle_min + k * step.
  void add_scan(const World& world, const core::Pose2& T_world_laser, double angle_min_rad, double angle_step_rad,
                int beam_count, double max_range_m);

  std::size_t covered_count() const { return covered_count_; }
  /// covered / reachable, in [0, 1].
  double coverage() const;
  bool covered(int i, int j) const;
  void reset();

 private:
  const FreeSpace* fs_;
  std::vector<std::uint8_t> seen_;
  std::size_t covered_count_ = 0;
};

}  // namespace splam::hil
