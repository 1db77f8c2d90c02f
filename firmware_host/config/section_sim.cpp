// [sim]: the simulated robot's own settings (hil_mocks/sim/sim_config.hpp), read only from
// config/sim.toml in practice; every key optional. [sim.odometry] is the odometry error of the
// lockstep harness: systematic (scale_error, heading_bias_rad_per_m, rot_scale_error) plus random
// (the *_noise_* keys, standard deviations growing with the square root of distance or turn).
#include "firmware_host/config/config.hpp"
#include "hil_mocks/sim/sim_config.hpp"

namespace splam::host {

void read_section(TableReader& t, hil::sim::SimConfig& c) {
  t.get("robot_subclass", c.robot_subclass);
  TableReader o = t.sub("odometry");
  hil::sim::OdometryErrorParams& p = c.odometry;
  o.get("scale_error", p.scale_error, -0.5, 0.5);
  o.get("heading_bias_rad_per_m", p.heading_bias_rad_per_m, -0.5, 0.5);
  o.get("rot_scale_error", p.rot_scale_error, -0.5, 0.5);
  o.get("trans_noise_m_per_sqrt_m", p.trans_noise_m_per_sqrt_m, 0.0, 1.0);
  o.get("rot_noise_rad_per_sqrt_m", p.rot_noise_rad_per_sqrt_m, 0.0, 1.0);
  o.get("rot_noise_rad_per_sqrt_rad", p.rot_noise_rad_per_sqrt_rad, 0.0, 1.0);
  TableReader f = t.sub("faults");
  for (const char* link : {"arcos", "scip"}) {
    TableReader l = f.sub(link);
    hil::faults::FaultParams& fp = std::string(link) == "arcos" ? c.arcos_faults : c.scip_faults;
    l.get("bit_flip_rate", fp.bit_flip_rate, 0.0, 1.0);
    l.get("drop_rate", fp.drop_rate, 0.0, 1.0);
    l.get("duplicate_rate", fp.duplicate_rate, 0.0, 1.0);
    l.get("burst_rate", fp.burst_rate, 0.0, 1.0);
    l.get("burst_bytes", fp.burst_bytes, 1, 4096);
    l.get("outages_s", fp.outages_s, 0.0, 1e7);
    if (std::string(link) == "scip") l.get("hardware_trouble_s", c.urg_hardware_trouble_s, 0.0, 1e7);
    const char* key = "";
    if (const char* why = fp.problem(&key)) l.fail(key, why);
  }
}

}  // namespace splam::host
