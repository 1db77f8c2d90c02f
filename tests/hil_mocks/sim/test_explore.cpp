// The lockstep harness exploring by itself (the SRT explorer and the controller): the Safe Region
// never reaches into a wall, determinism, and a whole exploration per world.
#include <catch2/catch.hpp>

#include <filesystem>

#include "firmware_host/common/paths.hpp"
#include "firmware_host/config/config.hpp"
#include "hil_mocks/sim/explore.hpp"
#include "hil_mocks/world/world.hpp"

using namespace splam;
namespace fs = std::filesystem;

namespace {

hil::sim::ExploreParams params_of(std::uint32_t seed) {
  const host::SplamConfig c = host::load_config(fs::path(SPLAM_SOURCE_DIR) / "config" / "sim.toml");
  hil::sim::ExploreParams p;
  p.sim = hil::sim::sim_params(c.sim, c.features, c.localization, c.map, seed);
  p.sim.graph = c.graph;
  p.planner = host::planner_params(c);
  p.control = c.control;
  return p;
}

hil::World world_of(const std::string& name) {
  return hil::World::load_file(fs::path(SPLAM_SOURCE_DIR) / "config" / "worlds" / (name + ".json"));
}

}  // namespace

TEST_CASE("explore: the Safe Region holds no point where the robot disk would touch a wall", "[explore]") {
  const hil::World world = world_of("corridors");
  auto p = params_of(1);
  p.stop_at_s = 300.0;
  int checked = 0, bad = 0;
  p.on_scan = [&](const core::SrtExplorer& x, const core::Pose2&, double) {
    const auto& t = x.tree();
    if (t.size() < 2) return;
    // The newest finished node's LSR: every bin's end, and half way, keep the disk off the walls.
    const int n = x.current_node();
    if (n < 0 || !t.node(n).finished) return;
    for (int b = 0; b < t.bins(); ++b) {
      const double a = t.bin_angle_map(n, b), r = t.range(n, b);
      if (r <= 0.0) continue;
      for (const double f : {0.5, 0.98}) {
        const core::Vec2 q = t.node(n).T_map_node.translation() + f * r * core::Vec2(std::cos(a), std::sin(a));
        ++checked;
        if (world.clearance_m(q) < hil::kRobotRadius_m) ++bad;
      }
    }
  };
  auto loc = hil::sim::make_localizer(p.sim);
  const auto r = hil::sim::run_exploration(world, p, *loc);
  CHECK(checked > 1000);
  CHECK(bad == 0);
  CHECK(r.collisions == 0);
}

TEST_CASE("explore: every goal segment keeps the robot disk off the walls", "[explore]") {
  const hil::World world = world_of("corridors");
  auto p = params_of(1);
  p.stop_at_s = 300.0;
  std::uint32_t last_id = 0;
  int segments = 0, bad = 0;
  p.on_scan = [&](const core::SrtExplorer& x, const core::Pose2&, double t_s) {
    const core::MotionGoal& g = x.goal();
    if (g.id == last_id || g.kind != core::MotionGoal::Kind::kSegment) return;
    last_id = g.id;
    ++segments;
    const core::Vec2 d = g.to - g.from;
    for (int i = 0; i <= 50; ++i) {
      const core::Vec2 q = g.from + d * (i / 50.0);
      if (world.clearance_m(q) < hil::kRobotRadius_m) {
        ++bad;
        WARN("t " << t_s << " goal " << g.id << " state " << core::explorer_state_name(x.state()) << " from "
                  << g.from.transpose() << " to " << g.to.transpose() << " touches at " << q.transpose()
                  << " covered by " << x.tree().covering_node(q, -1, 0.0));
        break;
      }
    }
  };
  auto loc = hil::sim::make_localizer(p.sim);
  (void)hil::sim::run_exploration(world, p, *loc);
  CHECK(segments > 10);
  CHECK(bad == 0);
}

TEST_CASE("explore: the same seed gives the same tree, commands and trajectory, another seed another tree",
          "[explore]") {
  const hil::World world = world_of("office");
  auto run = [&](std::uint32_t seed) {
    auto p = params_of(seed);
    p.stop_at_s = 150.0;
    std::vector<core::Vec2> nodes;
    p.on_scan = [&](const core::SrtExplorer& x, const core::Pose2&, double) {
      if (x.tree().size() > static_cast<int>(nodes.size()) && x.tree().node(x.tree().size() - 1).finished)
        nodes.push_back(x.tree().node(x.tree().size() - 1).T_map_node.translation());
    };
    auto loc = hil::sim::make_localizer(p.sim);
    auto r = hil::sim::run_exploration(world, p, *loc);
    return std::make_pair(r, nodes);
  };
  const auto [a, na] = run(1);
  const auto [b, nb] = run(1);
  const auto [c, nc] = run(2);
  REQUIRE(na.size() >= 4);
  CHECK(a.command_hash == b.command_hash);
  CHECK(a.commands == b.commands);
  REQUIRE(na.size() == nb.size());
  for (std::size_t i = 0; i < na.size(); ++i) CHECK(na[i] == nb[i]);
  REQUIRE(a.sim.samples.size() == b.sim.samples.size());
  bool same = true;
  for (std::size_t i = 0; i < a.sim.samples.size(); ++i) {
    const auto& s = a.sim.samples[i].corrected;
    const auto& t = b.sim.samples[i].corrected;
    same = same && s.x_m == t.x_m && s.y_m == t.y_m && s.th_rad == t.th_rad;
  }
  CHECK(same);
  // Another seed: another tree (the first node already differs).
  CHECK(c.command_hash != a.command_hash);
  REQUIRE(nc.size() >= 2);
  CHECK((nc[1] - na[1]).norm() > 0.01);
}
