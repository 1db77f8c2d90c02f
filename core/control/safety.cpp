#include "core/control/safety.hpp"

#include <algorithm>
#include <cmath>

namespace splam::core {

namespace {

struct Zone {
  double half_width_m, half_width2, contact2;
};

// One return against the zone; NaN coordinates fail every comparison and are ignored.
inline void check_point(double x, double y, const Zone& z, bool sonar, PathClearance& c) {
  if (x * x + y * y < z.contact2) {
    if (!c.contact) {
      c.contact = true;
      c.free_m = 0.0;
      c.from_sonar = sonar;
      c.p_base_nearest = {x, y};
    }
    return;
  }
  if (!(x >= 0.0 && std::abs(y) < z.half_width_m)) return;
  const double free_m = std::max(0.0, x - std::sqrt(z.half_width2 - y * y));
  if (free_m < c.free_m) {
    c.free_m = free_m;
    c.from_sonar = sonar;
    c.p_base_nearest = {x, y};
  }
}

}  // namespace

PathClearance path_clearance(std::span<const Vec2> laser_base, std::span<const SonarReading> sonars,
                             const ControlParams& p) {
  const double hw = p.robot_radius_m + p.side_margin_m;
  const double rc = p.robot_radius_m + p.contact_margin_m;
  const Zone z{hw, hw * hw, rc * rc};
  PathClearance c;
  for (const Vec2& q : laser_base) check_point(q.x(), q.y(), z, false, c);
  for (const SonarReading& s : sonars) {
    if (!(s.range_m > 0.0 && s.range_m <= p.sonar_max_range_m)) continue;
    for (int k = -1; k <= 1; ++k) {
      const double a = s.th_rad + k * p.sonar_half_cone_rad;
      check_point(s.x_m + s.range_m * std::cos(a), s.y_m + s.range_m * std::sin(a), z, true, c);
    }
  }
  return c;
}

double stopping_speed_mps(double free_m, double decel_mps2, double reaction_s, double margin_m) {
  const double room_m = free_m - margin_m;
  if (!(room_m > 0.0)) return 0.0;
  if (std::isinf(room_m)) return std::numeric_limits<double>::infinity();
  // v * reaction + v^2 / (2 decel) = room, solved for v.
  const double bt = decel_mps2 * reaction_s;
  return std::sqrt(bt * bt + 2.0 * decel_mps2 * room_m) - bt;
}

SafetyLimit limit_translation(double v_wanted_mps, double v_prev_mps, double v_meas_mps, double dt_s,
                              const PathClearance& clearance, const ControlParams& p) {
  SafetyLimit out;
  out.v_mps = v_wanted_mps;
  if (!(v_wanted_mps > 0.0)) return out;
  double v_slow = stopping_speed_mps(clearance.free_m, p.slow_decel_mps2, p.reaction_s, p.stop_margin_m);
  if (v_slow < p.creep_mps) v_slow = 0.0;
  if (v_wanted_mps <= v_slow) return out;

  const double v_stop = stopping_speed_mps(clearance.free_m, p.brake_decel_mps2, p.reaction_s, p.stop_margin_m);
  const double v_now = std::max(v_prev_mps, v_meas_mps);
  out.limited = true;
  out.v_mps = std::max(0.0, std::min(v_wanted_mps, std::max(v_slow, v_prev_mps - p.brake_decel_mps2 * dt_s)));
  out.reason = (v_slow == 0.0 || v_now > v_stop) ? CommandReason::kSafetyStop : CommandReason::kSafetySlow;
  return out;
}

}  // namespace splam::core
