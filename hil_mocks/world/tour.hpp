#pragma once
// A tour: the waypoints a simulated robot is driven through in a world (config/tours/*.json,
// {"world": "corridors", "waypoints": [[x, y], ...]}), and the checks a tour must pass.
#include <filesystem>
#include <string>
#include <string_view>
#include <vector>

#include "core/geometry/pose2.hpp"
#include "hil_mocks/world/free_space.hpp"
#include "hil_mocks/world/world.hpp"

namespace splam::hil {

struct Tour {
  std::string world;                    // the world's name (config/worlds/<world>.json)
  std::vector<core::Vec2> waypoints;

  /// Sum of the straight legs.
  double length_m() const;
  /// Position at arc length s along the legs (clamped to the ends).
  core::Vec2 point_at(double s_m) const;
  /// Heading of the leg holding arc length s.
  double heading_at(double s_m) const;
  /// Smallest wall clearance of the robot centre over every leg, sampled every `step_m` (exact
  /// to within step_m / 2, as clearance is 1-Lipschitz); `worst_leg` gets the leg index.
  double min_clearance_m(const World& world, double step_m = 0.01, int* worst_leg = nullptr) const;
};

/// Fraction of the reachable cells whose centre lies within `distance_m` of some leg.
double fraction_within(const FreeSpace& free_space, const Tour& tour, double distance_m);

/// Reads a tour file; throws WorldError naming the file and what is wrong.
Tour load_tour_file(const std::filesystem::path& path);
Tour load_tour_string(std::string_view json, const std::string& name_for_errors);

}  // namespace splam::hil
