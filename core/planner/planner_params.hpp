#pragma once
// The exploration planner's settings ([planner] in the configs, firmware_host/config/
// section_planner.cpp): the Sensor-based Random Tree (Oriolo, Freda et al.), its Local Safe
// Regions, the frontier bias of the draws and the localization-aware scoring of candidates.
// Distances in metres, angles in radians.
#include <cstdint>
#include <vector>

#include "core/geometry/pose2.hpp"

namespace splam::core {

/// The shape of a node's Local Safe Region.
enum class LsrShape : std::uint8_t {
  kStar,  // SRT-Star: per direction, the range the robot disk can travel (the default)
  kBall,  // SRT-Ball: the disk of the smallest such range
};
const char* lsr_shape_name(LsrShape s);

/// A simple polygon (map frame), vertices in order; closed implicitly.
struct Polygon2 {
  std::vector<Vec2> vertices;
  /// Even-odd rule; false for fewer than three vertices.
  bool contains(const Vec2& p) const;
  /// The distance along the ray p + t d (d unit) to the first edge crossed, or `none` when it
  /// crosses none within max_t.
  double ray_exit(const Vec2& p, const Vec2& d, double max_t) const;
};

struct PlannerParams {
  LsrShape lsr = LsrShape::kStar;
  double perception_radius_m = 4.0;  // an LSR reaches at most this far (the URG-04LX sees 5.6 m)
  double robot_radius_m = 0.26;      // the P3DX footprint of the world spec, rounded up
  double safety_margin_m = 0.10;     // the LSR keeps the disk this much clear of every return
  int lsr_bins = 180;                // directions of a star LSR (2 degrees each)
  double step_fraction = 0.6;        // a candidate at this fraction of the LSR's extent in its direction
  double min_step_m = 0.6;           // candidates nearer the current node are not valid
  int max_failed_draws = 40;         // draws at a node before it counts as exhausted
  double free_arc_bias = 0.9;        // share of draws aimed at the free arcs (the rest uniform)
  double min_free_arc_rad = 0.07;    // free arcs narrower than this (4 degrees) are noise
  double jump_free_m = 1.0;          // an occlusion edge (the nearest return this much farther in
                                     // the next direction) makes the farther side a frontier; 0: off
  double covered_tolerance_m = 0.10; // a point this far inside another LSR counts as covered
  int capacity = 4000;               // nodes; when full the tree stops growing and says so
  double return_home_battery_v = 11.5;  // the daemon sends the robot to the root below this (SIP); 0: never
  int candidates_per_step = 6;       // valid candidates drawn and scored before one is chosen
  double shortcut_tolerance_m = 0.2; // a straight leg skipping tree nodes stays this far inside the LSRs

  // Integrated exploration: how well the robot will localize at a candidate and on the way.
  bool localization_aware = true;    // false: candidates by expected new area alone
  int score_beams = 72;              // beams cast against the map per evaluated pose (thinned)
  double degenerate_eig = 8.0;       // the localizer's threshold (effective points); set from [localization]
  double loc_good_factor = 3.0;      // weakest direction this many times degenerate_eig counts as fully held
  double loc_floor = 0.15;           // the worst-localized candidate keeps this share of its new area
  double beam_count_real = 682.0;    // beams of the real scan (the thinned cast is scaled up to it)
  double end_weight = 0.6;           // the localizer's end_weight (wall ends in the expected information)
  double point_sigma_m = 0.05;       // the localizer's point_sigma_m
  double rotation_scale_m = 2.0;     // the localizer's rotation_scale_m
  double fov_rad = 4.18879;          // the laser's field of view (240 degrees)
  double gain_sample_m = 0.25;       // new-area sampling step along a cast beam

  // At a new node the robot turns in place when the 120 degrees the laser did not see lead,
  // through the parent's LSR, to unexplored space (not to a wall the parent saw).
  double turn_rad = 2.27;            // the turn that completes the view (130 degrees: 120 plus overlap)
  double unseen_free_m = 1.0;        // an unseen direction whose ray leaves the parent's LSR this
                                     // much before the perception radius, through a free arc, matters

  // Keep-out zones (stairs, glass: invisible to a 2-D laser) and the exploration boundary.
  std::vector<Polygon2> keep_out;
  Polygon2 boundary;                 // empty: no boundary

  double patrol_until_s = 0.0;       // > 0: after exploring, drive between tree nodes until then
};

}  // namespace splam::core
