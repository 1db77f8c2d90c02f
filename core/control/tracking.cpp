#include "core/control/tracking.hpp"

#include <algorithm>
#include <cmath>

namespace splam::core {

double turn_rate_radps(double heading_error_rad, double w_max_radps, const ControlParams& p) {
  const double e = std::abs(heading_error_rad);
  const double w = std::min({w_max_radps, p.k_turn * e,
                             std::sqrt(2.0 * p.profile_decel_share * p.alpha_max_radps2 * e)});
  return heading_error_rad < 0.0 ? -w : w;
}

TrackingOutput track_segment(const Pose2& T_map_base, const SegmentGoal& goal, bool was_turning,
                             double v_max_mps, double w_max_radps, const ControlParams& p) {
  TrackingOutput out;
  const Vec2 pos = T_map_base.translation();
  const Vec2 to_target = goal.p_map_to - pos;
  out.distance_m = to_target.norm();

  Vec2 seg = goal.p_map_to - goal.p_map_from;
  const double seg_len_m = seg.norm();
  Vec2 u;
  if (seg_len_m > 1e-6) {
    u = seg / seg_len_m;
  } else if (out.distance_m > 1e-9) {
    u = to_target / out.distance_m;  // a point goal: the line through the robot and the target
  } else {
    out.arrived = true;
    return out;
  }
  const Vec2 from_robot = pos - (seg_len_m > 1e-6 ? goal.p_map_from : pos);
  const double along_m = u.dot(from_robot);
  out.cross_track_m = u.x() * from_robot.y() - u.y() * from_robot.x();
  out.arrived = out.distance_m <= p.reach_m || (seg_len_m > 1e-6 && along_m >= seg_len_m);
  if (out.arrived) return out;

  const double th_desired = std::atan2(u.y(), u.x()) - std::atan2(out.cross_track_m, p.lookahead_m);
  out.heading_error_rad = wrap_angle(th_desired - T_map_base.th_rad);
  const double e = std::abs(out.heading_error_rad);
  out.turning = was_turning ? e > p.turn_done_rad : e > p.turn_start_rad;
  if (out.turning) {
    out.w_radps = turn_rate_radps(out.heading_error_rad, w_max_radps, p);
    return out;
  }
  out.w_radps = std::clamp(p.k_heading * out.heading_error_rad, -w_max_radps, w_max_radps);
  // Braking to `to` from the remaining distance, and slower while the heading is off.
  const double v_stop = std::sqrt(2.0 * p.profile_decel_share * p.a_max_mps2 * out.distance_m);
  out.v_mps = std::min(v_max_mps, v_stop) * std::max(0.0, std::cos(out.heading_error_rad));
  return out;
}

}  // namespace splam::core
