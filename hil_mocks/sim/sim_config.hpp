#pragma once
// The simulated robot's own settings, read from the [sim] section of config/sim.toml
// (firmware_host/config/section_sim.cpp): what the lockstep harness needs beyond the features,
// localization and map sections it shares with the real robot.
#include <string>
#include <vector>

#include "hil_mocks/faults/fault_injector.hpp"

namespace splam::hil::sim {

/// Odometry error (the issue: at least 2% of distance and 1 deg per metre in heading, systematic
/// plus random). Odometry reports ds * (1 + scale_error) + noise and turns dth + heading_bias * ds
/// (+ dth * rot_scale_error) + noise. The defaults are those of config/sim.toml.
struct OdometryErrorParams {
  double scale_error = 0.02;                   // systematic, fraction of distance
  double heading_bias_rad_per_m = 0.0174533;   // systematic, 1 deg per metre
  double rot_scale_error = 0.01;               // systematic, fraction of the turn
  double trans_noise_m_per_sqrt_m = 0.01;      // random
  double rot_noise_rad_per_sqrt_m = 0.0087;    // random, 0.5 deg per sqrt(metre)
  double rot_noise_rad_per_sqrt_rad = 0.01;    // random, turning in place
};

/// [sim]: [sim.odometry] is OdometryErrorParams.
struct SimConfig {
  OdometryErrorParams odometry;
  // The subclass the simulated robot names in its SYNC2 reply: another robot's (e.g. "p3at")
  // tests that the daemon refuses it.
  std::string robot_subclass = "p3dx-sh";
  // [sim.faults.arcos], [sim.faults.scip]: byte faults and pulled cables on each link (none by
  // default), for the reliability scenarios.
  faults::FaultParams arcos_faults, scip_faults;
  std::vector<double> urg_hardware_trouble_s;  // [sim.faults.scip] hardware_trouble_s: status 50, reset clears it
};

}  // namespace splam::hil::sim
