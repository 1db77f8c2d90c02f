// [map]: the feature map's capacities and index (core/map/feature_map.hpp). All keys optional.
#include "core/map/feature_map.hpp"
#include "firmware_host/config/config.hpp"

namespace splam::host {

void read_section(TableReader& t, core::MapParams& p) {
  t.get("capacity", p.capacity, 1, 1'000'000);
  t.get("grid_cell_m", p.grid_cell_m, 0.05, 100.0);
  t.get("grid_nodes_per_feature", p.grid_nodes_per_feature, 4, 4096);
  t.get("curve_capacity", p.curve_capacity, 0, 1'000'000);
  if (p.curve_capacity > p.capacity) t.fail("curve_capacity", "must be <= capacity (" + std::to_string(p.capacity) + ")");
  t.get("curve_vertices", p.curve_vertices, 4, 4096);
  t.get("curve_vertex_step_m", p.curve_vertex_step_m, 0.005, 10.0);
  t.get("line_weight_cap", p.line_weight_cap, 1.0, 1e9);
  t.get("end_mark_tolerance_m", p.end_mark_tolerance_m, 0.0, 10.0);
  t.get("end_mark_observations_cap", p.end_mark_observations_cap, 1.0, 1e9);
}

}  // namespace splam::host
