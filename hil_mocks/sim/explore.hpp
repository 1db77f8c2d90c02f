#pragma once
// The lockstep harness exploring on its own: the simulated P3DX and URG-04LX of lockstep.hpp,
// with the SRT explorer (core/planner) choosing targets from the localized poses and the
// controller (core/control) driving to them, instead of a hand-written tour. The laser sweeps
// beam by beam (100 ms a turn of 1024 steps) from the robot's pose at each beam's time, so every
// scan is skewed by the motion as the real one is, and the localizer corrects that skew from the
// odometry over the sweep. The 16 sonars are cast from the true pose; a collision is the bumper.
//
// Deterministic from the seed: the same seed gives the same tree, commands and trajectory.
#include <array>
#include <cstdint>
#include <functional>
#include <string>
#include <vector>

#include "core/control/control_params.hpp"
#include "core/planner/planner_params.hpp"
#include "core/planner/srt_explorer.hpp"
#include "hil_mocks/sim/lockstep.hpp"

namespace splam::hil::sim {

enum class ExplorerKind : std::uint8_t {
  kSrt,       // the product: core/planner's SRT explorer
  kFrontier,  // the baseline: nearest frontier on an occupancy grid (Yamauchi)
};

struct ExploreParams {
  SimParams sim;                 // robot, laser, localizer, map, graph, seed, max_sim_s
  core::PlannerParams planner;
  core::ControlParams control;
  ExplorerKind explorer = ExplorerKind::kSrt;
  double stop_at_s = 0.0;        // > 0: stop there (the outputs of a moment of the run)
  bool motion_skew = true;       // false: every beam of a scan from the pose at its start (no skew)
  bool deskew = true;            // false: the localizer is not told the motion over the sweep
  bool verbose_events = false;   // every goal and its end in the events (debugging a run)
  // Called after every scan with the explorer and the true pose (tests that look inside).
  std::function<void(const core::SrtExplorer&, const core::Pose2& truth, double t_s)> on_scan;
};

struct ExploreEvent {
  double t_s = 0.0;
  std::string text;
};

struct ExploreResult {
  SimResult sim;                    // samples, ATE (after loop closure) and the rest
  double coverage = 0.0;            // world-format.md's, from the true poses' beams
  double time_to_95_s = -1.0, path_to_95_m = -1.0;
  bool exploration_complete = false;
  int collisions = 0;               // bumper events (the disk touching a wall), counted once per contact
  int srt_nodes = 0;
  bool tree_full = false;
  std::vector<std::array<core::Vec2, 2>> tree_edges;  // parent -> child, for map.svg
  std::uint64_t commands = 0;       // velocity commands issued
  std::uint64_t command_hash = 0xCBF29CE484222325ull;  // FNV-1a over every command's (v, w) bits: determinism
  std::uint64_t low_quality_scans = 0;  // quality below [control] min_quality
  std::uint64_t safety_stops = 0;   // control cycles that braked for an obstacle
  std::uint64_t plans = 0;
  double end_s = 0.0;
  std::vector<ExploreEvent> events;
};

/// Explores `world` from its start. The localizer is the caller's (its map is there to read after
/// the run); it is reset to the start pose (the map frame is the world frame).
ExploreResult run_exploration(const World& world, const ExploreParams& params, core::Localizer& localizer);

}  // namespace splam::hil::sim
