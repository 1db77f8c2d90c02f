// [graph]: loop closure, the pose graph beside the localizer (core/localization/graph_mapper.hpp
// documents each key). All keys optional; an absent key keeps the default.
#include "core/localization/graph_mapper.hpp"
#include "firmware_host/config/config.hpp"

namespace splam::host {

void read_section(TableReader& t, core::GraphMapperParams& p) {
  t.get("enabled", p.enabled);
  t.get("node_spacing_m", p.node_spacing_m, 0.01, 100.0);
  t.get("node_spacing_rad", p.node_spacing_rad, 0.01, 3.15);
  t.get("submap_nodes", p.submap_nodes, 1, 100000);
  t.get("max_submap_edges", p.max_submap_edges, 0, 64);
  t.get("loop_submap_gap", p.loop_submap_gap, 1, 100000);
  t.get("loop_trigger_m", p.loop_trigger_m, 0.0, 10.0);
  t.get("loop_trigger_rad", p.loop_trigger_rad, 0.0, 3.15);
  t.get("motion_sigma_m_per_sqrt_m", p.motion_sigma_m_per_sqrt_m, 0.0, 10.0);
  t.get("motion_sigma_rad_per_sqrt_m", p.motion_sigma_rad_per_sqrt_m, 0.0, 10.0);
  t.get("motion_sigma_rad_per_rad", p.motion_sigma_rad_per_rad, 0.0, 10.0);
  t.get("motion_sigma_floor_m", p.motion_sigma_floor_m, 1e-6, 10.0);
  t.get("motion_sigma_floor_rad", p.motion_sigma_floor_rad, 1e-6, 10.0);
  t.get("motion_from_covariance", p.motion_from_covariance);
  t.get("covariance_floor_m", p.covariance_floor_m, 1e-6, 10.0);
  t.get("covariance_floor_rad", p.covariance_floor_rad, 1e-6, 3.15);
  t.get("submap_information_scale", p.submap_information_scale, 1e-6, 1e6);
  t.get("submap_sigma_m", p.submap_sigma_m, 0.0, 10.0);
  t.get("submap_sigma_rad", p.submap_sigma_rad, 0.0, 3.15);
  t.get("max_match_correction_m", p.max_match_correction_m, 0.0, 100.0);
  t.get("max_match_correction_rad", p.max_match_correction_rad, 0.0, 3.15);
  t.get("iterations", p.iterations, 1, 100);
  t.get("apply_after_scans", p.apply_after_scans, 1, 1000);
  t.get("node_capacity", p.node_capacity, 2, 10'000'000);
  t.get("edge_capacity", p.edge_capacity, 1, 100'000'000);
  t.get("submap_capacity", p.submap_capacity, 1, 10'000'000);
  t.get("trajectory_capacity", p.trajectory_capacity, 0, 100'000'000);
}

}  // namespace splam::host
