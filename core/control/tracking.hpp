#pragma once
// Segment tracking, stateless: the desired (v, w) from the pose to a segment `from -> to` (two
// tree nodes), before the rate limits and the safety filter. Large heading errors turn in place;
// otherwise the heading is steered toward the point of the segment lookahead_m ahead of the
// robot's projection (cross-track and heading feedback in one), and the speed is held to what
// stops at `to`.
#include "core/control/control_params.hpp"
#include "core/geometry/pose2.hpp"

namespace splam::core {

struct SegmentGoal {
  Vec2 p_map_from{0.0, 0.0};
  Vec2 p_map_to{0.0, 0.0};
  bool has_final_heading = false;  // turn to this at arrival
  double final_heading_rad = 0.0;  // map frame
};

struct TrackingOutput {
  double v_mps = 0.0;
  double w_radps = 0.0;
  bool turning = false;          // in place (v = 0)
  bool arrived = false;          // within reach_m of `to` or past it along the segment
  double cross_track_m = 0.0;    // left of the segment positive
  double heading_error_rad = 0.0;
  double distance_m = 0.0;       // to `to`
};

/// [rt] The desired command toward goal.p_map_to; was_turning is the last cycle's `turning`
/// (the turn-in-place hysteresis). v_max and w_max are the capped bounds.
TrackingOutput track_segment(const Pose2& T_map_base, const SegmentGoal& goal, bool was_turning,
                             double v_max_mps, double w_max_radps, const ControlParams& p);

/// [rt] Turn rate toward a heading error: proportional near the target, never faster than what
/// stops there at profile_decel_share * alpha_max, nor than w_max.
double turn_rate_radps(double heading_error_rad, double w_max_radps, const ControlParams& p);

}  // namespace splam::core
