// [planner]: the SRT explorer (core/planner/planner_params.hpp documents each key). All keys
// optional. Keep-out zones are a table of named polygons, each a flat list of coordinates
// x0, y0, x1, y1, ... (map frame, metres): [planner.keep_out] stairs = [10, 2, 12, 2, 12, 4, 10, 4].
#include "core/planner/planner_params.hpp"
#include "firmware_host/config/config.hpp"

namespace splam::host {

namespace {

core::Polygon2 read_polygon(TableReader& t, const std::string& key) {
  std::vector<double> xy;
  t.get(key, xy, -1e6, 1e6, 6, 20000);
  if (xy.size() % 2 != 0)
    t.fail(key, "must list x, y pairs (an even count of numbers), got " + std::to_string(xy.size()));
  core::Polygon2 p;
  for (std::size_t i = 0; i + 1 < xy.size(); i += 2) p.vertices.emplace_back(xy[i], xy[i + 1]);
  return p;
}

}  // namespace

void read_section(TableReader& t, core::PlannerParams& p) {
  std::string lsr = core::lsr_shape_name(p.lsr);
  t.get_choice("lsr", lsr, {"star", "ball"});
  p.lsr = lsr == "ball" ? core::LsrShape::kBall : core::LsrShape::kStar;
  t.get("perception_radius_m", p.perception_radius_m, 0.5, 30.0);
  t.get("robot_radius_m", p.robot_radius_m, 0.05, 2.0);
  t.get("safety_margin_m", p.safety_margin_m, 0.0, 2.0);
  t.get("lsr_bins", p.lsr_bins, 8, 3600);
  t.get("step_fraction", p.step_fraction, 0.05, 1.0);
  t.get("min_step_m", p.min_step_m, 0.0, 30.0);
  t.get("max_failed_draws", p.max_failed_draws, 1, 100000);
  t.get("free_arc_bias", p.free_arc_bias, 0.0, 1.0);
  t.get("min_free_arc_rad", p.min_free_arc_rad, 0.0, 6.3);
  t.get("jump_free_m", p.jump_free_m, 0.0, 30.0);
  t.get("covered_tolerance_m", p.covered_tolerance_m, 0.0, 5.0);
  t.get("capacity", p.capacity, 2, 10'000'000);
  t.get("return_home_battery_v", p.return_home_battery_v, 0.0, 60.0);
  t.get("candidates_per_step", p.candidates_per_step, 1, 1000);
  t.get("shortcut_tolerance_m", p.shortcut_tolerance_m, 0.0, 5.0);
  t.get("localization_aware", p.localization_aware);
  t.get("score_beams", p.score_beams, 4, 4096);
  t.get("loc_good_factor", p.loc_good_factor, 0.01, 1000.0);
  t.get("loc_floor", p.loc_floor, 0.0, 1.0);
  t.get("gain_sample_m", p.gain_sample_m, 0.01, 5.0);
  t.get("turn_rad", p.turn_rad, 0.0, 6.3);
  t.get("unseen_free_m", p.unseen_free_m, 0.0, 30.0);
  t.get("patrol_until_s", p.patrol_until_s, 0.0, 1e9);
  if (t.has("boundary")) p.boundary = read_polygon(t, "boundary");
  TableReader zones = t.sub("keep_out");
  for (const std::string& k : zones.keys()) p.keep_out.push_back(read_polygon(zones, k));
}

core::PlannerParams planner_params(const SplamConfig& c) {
  core::PlannerParams p = c.planner;
  p.degenerate_eig = c.localization.degenerate_eig;
  p.end_weight = c.localization.end_weight;
  p.point_sigma_m = c.localization.point_sigma_m;
  p.rotation_scale_m = c.localization.rotation_scale_m;
  return p;
}

}  // namespace splam::host
