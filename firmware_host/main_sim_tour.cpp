// sim-tour: drives the simulated P3DX through a tour in lockstep with the core localizer (no
// drivers) and writes the run outputs (summary.json in "sim" mode, trajectory.csv with the truth,
// map.json, map.svg with the true walls and path, map.pgm/map.yaml, events.log). The simulated
// robot's odometry error and the localizer's settings come from the config (default: sim.toml of
// the config folder).
//   sim-tour --tour NAME|FILE --out DIR [--seed N] [--config FILE]
// Exit codes (firmware_host/common/exit_codes.hpp): 0 the run did what it set out to do; 1 (the
// harness's verdict, outside the table, as grep's "no match") the run ended and wrote every output
// but did not finish the tour / the exploration (a time limit, --stop-at of a tour) or touched a
// wall (summary.json says which: tour_finished / exploration_complete, collisions); 64 usage;
// 65 the world or tour file missing or malformed; 70 internal; 78 the config, or an output that
// cannot be written (as splamd's output folder).
#include <algorithm>
#include <charconv>
#include <chrono>
#include <cstdio>
#include <cstdlib>
#include <exception>
#include <filesystem>
#include <stdexcept>
#include <string>

#include "firmware_host/common/exit_codes.hpp"
#include "firmware_host/common/paths.hpp"
#include "firmware_host/config/config.hpp"
#include "firmware_host/io/map_export.hpp"
#include "firmware_host/io/run_outputs.hpp"
#include "hil_mocks/sim/explore.hpp"
#include "hil_mocks/sim/lockstep.hpp"
#include "hil_mocks/world/free_space.hpp"
#include "hil_mocks/world/tour.hpp"
#include "hil_mocks/world/world.hpp"

namespace fs = std::filesystem;
using namespace splam;

namespace {

using host::kExitConfig;
using host::kExitData;
using host::kExitInternal;
using host::kExitOk;
using host::kExitUsage;
/// The run ended and wrote its outputs, but did not finish (the tour, or exploring) or collided:
/// a result, not an error (summary.json has the same).
constexpr int kExitUnfinished = 1;

/// An output that cannot be written (exit 78, as splamd's output folder).
struct OutputError : std::runtime_error {
  using std::runtime_error::runtime_error;
};

void make_out_dir(const fs::path& out) {
  std::error_code ec;
  fs::create_directories(out, ec);
  if (ec) throw OutputError("cannot create the output folder " + out.string() + ": " + ec.message());
}

/// Prints why a run failed and returns its exit code (the world or tour file 65, the config or an
/// output 78); other exceptions escape to main, which says "internal error" and returns 70.
int report(const char* what, int code) {
  std::fprintf(stderr, "sim-tour: %s\n", what);
  return code;
}

/// A world of the config folder by name, or a file.
fs::path world_file(const std::string& arg) {
  if (fs::exists(arg)) return arg;
  return host::config_path("worlds/" + arg + ".json");
}

/// The contract's files of a simulated run from its samples, the trajectory as the pose graph
/// places it (the online estimate without one): trajectory.csv, map.json, map.svg (the world's
/// walls and `layers`' tree and title added to the paths), map.pgm/map.yaml. Returns the
/// per-scan latencies (summary.json's latency_us). Throws OutputError on a write error.
std::vector<double> write_run_files(const fs::path& out, const std::vector<hil::sim::SimSample>& samples,
                                    const hil::World& world, const core::FeatureMap& map, host::io::SvgLayers layers) {
  std::vector<host::io::TrajectoryRow> rows;
  std::vector<core::Pose2> est;
  std::vector<double> latency;
  for (const auto& smp : samples) {
    host::io::TrajectoryRow row;
    row.t_s = smp.t_s;
    row.est = smp.corrected;
    row.odo = smp.odom;
    row.has_truth = true;
    row.truth = smp.truth;
    row.matched = smp.matched;
    row.quality = smp.quality;
    rows.push_back(row);
    layers.estimated_path.push_back(smp.corrected.translation());
    layers.odometry_path.push_back(smp.odom.translation());
    layers.true_path.push_back(smp.truth.translation());
    est.push_back(smp.corrected);
    latency.push_back(smp.latency_us);
  }
  for (const auto& e : world.elements()) layers.world_walls.push_back(e.outline);
  const auto splines = host::io::export_map(map);
  std::string err;
  if (!host::io::write_trajectory_csv(out / "trajectory.csv", rows, err) ||
      !host::io::write_map_json(out / "map.json", splines, err) ||
      !host::io::write_map_svg(out / "map.svg", splines, layers, err) ||
      !host::io::write_occupancy_map(out / "map", splines, est, {}, err))
    throw OutputError(err);
  return latency;
}

/// sim-tour --explore: the robot explores by itself; the run outputs of the contract.
int run_explore(const std::string& world_arg, const std::string& out_arg, const std::string& config_arg,
                std::uint32_t seed, double stop_at_s, double patrol_until_s, const std::string& explorer,
                bool pure_area, bool verbose, const std::string& skew) {
  try {
    const auto wall0 = std::chrono::steady_clock::now();
    const fs::path world_path = world_file(world_arg);
    const hil::World world = hil::World::load_file(world_path);
    const fs::path config_file = config_arg.empty() ? host::config_path("sim.toml") : fs::path(config_arg);
    const host::SplamConfig config = host::load_config(config_file);
    hil::sim::ExploreParams ep;
    ep.sim = hil::sim::sim_params(config.sim, config.features, config.localization, config.map, seed);
    ep.sim.graph = config.graph;
    ep.planner = host::planner_params(config);
    if (patrol_until_s > 0.0) ep.planner.patrol_until_s = patrol_until_s;
    if (pure_area) ep.planner.localization_aware = false;
    ep.control = config.control;
    ep.explorer = explorer == "frontier" ? hil::sim::ExplorerKind::kFrontier : hil::sim::ExplorerKind::kSrt;
    ep.stop_at_s = stop_at_s;
    ep.verbose_events = verbose;
    ep.motion_skew = skew != "off";
    ep.deskew = skew == "corrected";
    // Exploring ends by itself; the limit only stops a run that cannot finish.
    ep.sim.max_sim_s = std::max(7200.0, ep.planner.patrol_until_s + 1800.0);
    auto loc = hil::sim::make_localizer(ep.sim);
    const hil::sim::ExploreResult x = hil::sim::run_exploration(world, ep, *loc);
    const hil::sim::SimResult& r = x.sim;

    const fs::path out = out_arg;
    make_out_dir(out);
    std::string err;
    host::io::EventLog events;
    if (!events.open(out / "events.log", err)) throw OutputError(err);
    events.event(0.0, "started exploring " + world_path.string() + " with " + config_file.string() + ", seed " +
                          std::to_string(seed) + ", explorer " + explorer + (pure_area ? " (new area alone)" : ""));
    for (const auto& e : x.events) events.event(e.t_s, e.text);
    events.event(x.end_s, x.exploration_complete ? "exploration complete; stopped" : "stopped before exploration completed");

    host::io::SvgLayers layers;
    layers.srt_edges = x.tree_edges;
    layers.title = world.name() + " explored (" + explorer + ", seed " + std::to_string(seed) + ")";
    std::vector<double> latency = write_run_files(out, r.samples, world, loc->map(), layers);

    const double low_quality =
        r.samples.empty() ? 0.0 : static_cast<double>(x.low_quality_scans) / static_cast<double>(r.samples.size());
    host::io::RunSummary sm;
    sm.mode = "sim";
    sm.input = world_path.string();
    sm.scans = r.samples.size();
    sm.distance_m = r.distance_m;
    sm.duration_s = x.end_s;
    sm.features = r.features;
    sm.srt_nodes = x.srt_nodes;
    sm.latency_us = host::io::percentiles(latency);
    sm.allocations_after_init = r.allocations_in_localizer;
    sm.extra["explorer"] = explorer;
    sm.extra["localization_aware"] = ep.planner.localization_aware;
    sm.extra["coverage"] = x.coverage;
    sm.extra["exploration_complete"] = x.exploration_complete;
    sm.extra["collisions"] = x.collisions;
    sm.extra["time_to_95_s"] = x.time_to_95_s;
    sm.extra["path_to_95_m"] = x.path_to_95_m;
    sm.extra["ate_rmse_m"] = r.ate_rmse_m;
    sm.extra["odom_ate_rmse_m"] = r.odom_ate_rmse_m;
    sm.extra["online_ate_rmse_m"] = r.online_ate_rmse_m;
    sm.extra["online_max_heading_err_deg"] = r.online_max_heading_err_deg;
    sm.extra["max_pos_err_m"] = r.max_pos_err_m;
    sm.extra["max_heading_err_deg"] = r.max_heading_err_deg;
    sm.extra["low_quality_fraction"] = low_quality;
    sm.extra["safety_stop_cycles"] = x.safety_stops;
    sm.extra["tree_full"] = x.tree_full;
    sm.extra["plans"] = x.plans;
    sm.extra["commands"] = x.commands;
    sm.extra["command_hash"] = std::to_string(x.command_hash);
    host::io::set_no_kidnaps(sm.extra);
    sm.extra["loop_closures"] = r.loop_edges;
    sm.extra["false_loop_closures"] = 0;
    sm.extra["loop_optimizations"] = r.optimizations;
    sm.extra["prediction_only_scans"] = r.prediction_only;
    sm.extra["seed"] = seed;
    sm.extra["config"] = config_file.string();
    sm.wall_s = std::chrono::duration<double>(std::chrono::steady_clock::now() - wall0).count();
    if (!host::io::write_summary_json(out / "summary.json", sm, err)) throw OutputError(err);
    std::printf("%s: explorer %s seed %u coverage %.4f complete %d collisions %d nodes %d ate_rmse_m %.4f "
                "odom_ate_rmse_m %.3f online_max_heading_err_deg %.2f time_to_95_s %.1f path_to_95_m %.1f "
                "duration_s %.1f distance_m %.1f low_quality %.4f wall_s %.1f\n",
                world.name().c_str(), explorer.c_str(), seed, x.coverage, x.exploration_complete ? 1 : 0,
                x.collisions, x.srt_nodes, r.ate_rmse_m, r.odom_ate_rmse_m, r.online_max_heading_err_deg,
                x.time_to_95_s, x.path_to_95_m, x.end_s, r.distance_m,
                low_quality, sm.wall_s);
    return (x.exploration_complete || stop_at_s > 0.0) && x.collisions == 0 ? kExitOk : kExitUnfinished;
  } catch (const hil::WorldError& e) {
    return report(e.what(), kExitData);
  } catch (const host::ConfigError& e) {
    return report(e.what(), kExitConfig);
  } catch (const OutputError& e) {
    return report(e.what(), kExitConfig);
  }
}

int run(int argc, char** argv) {
  std::string tour_arg, out_arg, config_arg, scan_log_arg, world_arg, explorer_arg = "srt";
  bool explore = false, pure_area = false, verbose = false;
  std::string skew = "corrected";
  double patrol_until_s = 0.0;
  std::uint32_t seed = 1;
  bool map_from_truth = false;
  double stop_at_s = -1.0;
  for (int i = 1; i < argc; ++i) {
    const std::string a = argv[i];
    if (a == "--tour" && i + 1 < argc) {
      tour_arg = argv[++i];
    } else if (a == "--out" && i + 1 < argc) {
      out_arg = argv[++i];
    } else if (a == "--scan-log" && i + 1 < argc) {
      scan_log_arg = argv[++i];
    } else if (a == "--config" && i + 1 < argc) {
      config_arg = argv[++i];
    } else if (a == "--seed" && i + 1 < argc) {
      const std::string v = argv[++i];
      if (std::from_chars(v.data(), v.data() + v.size(), seed).ec != std::errc()) {
        std::fprintf(stderr, "sim-tour: --seed takes a number, not '%s'\n", v.c_str());
        return kExitUsage;
      }
    } else if (a == "--stop-at" && i + 1 < argc) {
      const std::string v = argv[++i];
      char* end = nullptr;
      stop_at_s = std::strtod(v.c_str(), &end);
      if (end == v.c_str() || *end != '\0' || !(stop_at_s > 0.0)) {
        std::fprintf(stderr, "sim-tour: --stop-at takes a positive number of seconds, not '%s'\n", v.c_str());
        return kExitUsage;
      }
    } else if (a == "--explore") {
      explore = true;
    } else if (a == "--world" && i + 1 < argc) {
      world_arg = argv[++i];
    } else if (a == "--explorer" && i + 1 < argc) {
      explorer_arg = argv[++i];
      if (explorer_arg != "srt" && explorer_arg != "frontier") {
        std::fprintf(stderr, "sim-tour: --explorer is srt or frontier, not '%s'\n", explorer_arg.c_str());
        return kExitUsage;
      }
    } else if (a == "--skew" && i + 1 < argc) {
      skew = argv[++i];
      if (skew != "corrected" && skew != "uncorrected" && skew != "off") {
        std::fprintf(stderr, "sim-tour: --skew is corrected, uncorrected or off, not '%s'\n", skew.c_str());
        return kExitUsage;
      }
    } else if (a == "--verbose") {
      verbose = true;
    } else if (a == "--pure-area") {
      pure_area = true;
    } else if (a == "--patrol-until" && i + 1 < argc) {
      const std::string v = argv[++i];
      char* end = nullptr;
      patrol_until_s = std::strtod(v.c_str(), &end);
      if (end == v.c_str() || *end != '\0' || !(patrol_until_s > 0.0)) {
        std::fprintf(stderr, "sim-tour: --patrol-until takes a positive number of seconds, not '%s'\n", v.c_str());
        return kExitUsage;
      }
    } else if (a == "--map-from-truth") {
      map_from_truth = true;
    } else if (a == "--help" || a == "-h") {
      std::puts("usage: sim-tour --tour NAME|FILE --out DIR [--seed N] [--config FILE] [--scan-log FILE]\n"
                "                [--map-from-truth] [--stop-at S]\n"
                "       sim-tour --explore [--world NAME|FILE] --out DIR [--seed N] [--config FILE]\n"
                "                [--patrol-until S] [--explorer srt|frontier] [--pure-area] [--stop-at S] [--verbose]\n"
                "                [--skew corrected|uncorrected|off]\n"
                "  --explore: the robot explores the world by itself (the SRT planner and the controller\n"
                "  of [planner] and [control]) until it is explored, then returns to the start and stops;\n"
                "  --patrol-until S drives between tree nodes until S s; --explorer frontier runs the\n"
                "  nearest-frontier baseline instead; --pure-area scores SRT candidates by new area alone;\n"
                "  --skew: the laser sweeps as the robot moves and the localizer corrects it (the default),\n"
                "  or does not (uncorrected), or every scan is taken from one pose (off); --verbose: every\n"
                "  goal in events.log\n"
                "  NAME is a world of the config folder (default corridors)\n"
                "  NAME is a tour of the config folder (config/tours/NAME.json), e.g. corridors-tour\n"
                "  FILE: the simulated robot's config (default sim.toml of the config folder): odometry\n"
                "  error from [sim.odometry], the localizer from [features], [localization] and [map]\n"
                "  --scan-log FILE: one CSV line per scan with the errors and the localizer's figures\n"
                "  --map-from-truth: first map the tour from the true poses, then localize against that\n"
                "  fixed map (the localizer's error alone, without the drift mapping leaves in the map)\n"
                "  --stop-at S: stop after S s of simulated time and write the outputs as they are then\n"
                "  (the map of a moment of the tour; the run counts as unfinished)\n"
                "exit: 0 done; 1 the outputs are written but the tour or the exploration did not finish\n"
                "  or the robot touched a wall (summary.json: tour_finished, exploration_complete,\n"
                "  collisions); 64 usage; 65 bad world or tour file; 70 internal error; 78 config or\n"
                "  an output that cannot be written");
      return kExitOk;
    } else {
      std::fprintf(stderr, "sim-tour: unknown argument '%s' (see --help)\n", a.c_str());
      return kExitUsage;
    }
  }
  if (explore) {
    if (out_arg.empty()) {
      std::fputs("sim-tour: --explore needs --out (see --help)\n", stderr);
      return kExitUsage;
    }
    return run_explore(world_arg.empty() ? "corridors" : world_arg, out_arg, config_arg, seed, stop_at_s,
                       patrol_until_s, explorer_arg, pure_area, verbose, skew);
  }
  if (tour_arg.empty() || out_arg.empty()) {
    std::fputs("sim-tour: --tour and --out are required (see --help)\n", stderr);
    return kExitUsage;
  }
  try {
    const auto wall0 = std::chrono::steady_clock::now();
    const fs::path tour_path = fs::exists(tour_arg) ? fs::path(tour_arg) : host::config_path("tours/" + tour_arg + ".json");
    const hil::Tour tour = hil::load_tour_file(tour_path);
    const fs::path world_path = host::config_path("worlds/" + tour.world + ".json");
    const hil::World world = hil::World::load_file(world_path);
    const fs::path config_file = config_arg.empty() ? host::config_path("sim.toml") : fs::path(config_arg);
    const host::SplamConfig config = host::load_config(config_file);
    hil::sim::SimParams params = hil::sim::sim_params(config.sim, config.features, config.localization, config.map, seed);
    params.graph = config.graph;
    if (stop_at_s > 0.0) params.max_sim_s = stop_at_s;
    std::unique_ptr<core::Localizer> loc;
    hil::sim::SimResult r;
    if (map_from_truth) {
      r = hil::sim::run_tour_on_truth_map(world, tour, params, loc);
    } else {
      loc = hil::sim::make_localizer(params);
      r = hil::sim::run_tour(world, tour, params, *loc);
    }

    const fs::path out = out_arg;
    make_out_dir(out);
    if (!scan_log_arg.empty()) {
      // Per-scan diagnostics beside the contract's outputs (errors against the truth, the solve).
      std::FILE* f = std::fopen(scan_log_arg.c_str(), "w");
      if (f == nullptr) throw OutputError("cannot write " + scan_log_arg);
      std::fputs("t_s,distance_m,true_x,true_y,true_th,pos_err_m,heading_err_deg,matched,matched_points,"
                 "degenerate_dims,residual_rms_m,quality,status,rot_scale,rot_per_m,trans_scale,observed,added,extended,merged,pruned,reshaped\n", f);
      for (const auto& s : r.samples)
        std::fprintf(f, "%.2f,%.3f,%.3f,%.3f,%.4f,%.4f,%.3f,%d,%d,%d,%.4f,%.3f,%s,%.5f,%.6f,%.5f,%d,%d,%d,%d,%d,%d\n", s.t_s, s.distance_m, s.truth.x_m,
                     s.truth.y_m, s.truth.th_rad, s.pos_err_m, s.heading_err_rad * 180.0 / 3.14159265358979,
                     s.matched, s.matched_points, s.degenerate_dims, s.residual_rms_m, s.quality,
                     core::loc_status_name(s.status), s.rot_scale, s.rot_per_m, s.trans_scale, s.observed, s.added, s.extended,
                     s.merged, s.pruned, s.reshaped);
      std::fclose(f);
    }
    std::string err;
    {
      host::io::EventLog events;
      if (!events.open(out / "events.log", err)) throw OutputError(err);
      events.event(0.0, "started sim tour " + tour_path.string() + " in " + world_path.string() + " with " +
                            config_file.string() + ", seed " + std::to_string(seed) +
                            (map_from_truth ? ", localizing against a map made from the true poses" : ""));
      if (r.collided) events.event(r.samples.empty() ? 0.0 : r.samples.back().t_s, "collision with a wall");
      events.event(r.samples.empty() ? 0.0 : r.samples.back().t_s,
                   r.tour_finished ? "tour finished" : "tour not finished (time limit)");

      hil::FreeSpace free_space = hil::FreeSpace::compute(world);
      hil::CoverageTracker coverage(free_space);
      const auto g = hil::sim::UrgSimulator(world, params.urg, 0).geometry();
      for (const auto& smp : r.samples)
        coverage.add_scan(world, smp.truth, g.angle_min_rad, g.angle_step_rad, params.urg.beams, params.urg.range_max_m);
      host::io::SvgLayers layers;
      layers.title = tour_path.filename().string();
      std::vector<double> latency = write_run_files(out, r.samples, world, loc->map(), layers);

      host::io::RunSummary s;
      s.mode = "sim";
      s.input = world_path.string();
      s.scans = r.samples.size();
      s.distance_m = r.distance_m;
      s.duration_s = r.samples.empty() ? 0.0 : r.samples.back().t_s;
      s.features = r.features;
      s.latency_us = host::io::percentiles(latency);
      s.allocations_after_init = r.allocations_in_localizer;
      s.extra["tour"] = tour_path.string();
      s.extra["coverage"] = coverage.coverage();
      s.extra["ate_rmse_m"] = r.ate_rmse_m;
      s.extra["odom_ate_rmse_m"] = r.odom_ate_rmse_m;
      s.extra["ate_aligned_rmse_m"] = r.ate_aligned_rmse_m;
      s.extra["ate_alignment_deg"] = r.ate_alignment_deg;
      s.extra["online_ate_rmse_m"] = r.online_ate_rmse_m;
      s.extra["online_max_heading_err_deg"] = r.online_max_heading_err_deg;
      s.extra["loop_edges"] = r.loop_edges;
      s.extra["loop_optimizations"] = r.optimizations;
      s.extra["max_pos_err_m"] = r.max_pos_err_m;
      s.extra["max_heading_err_deg"] = r.max_heading_err_deg;
      s.extra["final_pos_err_m"] = r.final_pos_err_m;
      s.extra["collisions"] = r.collided ? 1 : 0;
      s.extra["tour_finished"] = r.tour_finished;
      s.extra["exploration_complete"] = false;
      s.extra["kidnaps"] = 0;
      s.extra["relocalized"] = 0;
      s.extra["relocalization_s"] = nlohmann::json::array();
      s.extra["prediction_only_scans"] = r.prediction_only;
      s.extra["seed"] = seed;
      s.extra["map_from_truth"] = map_from_truth;
      s.extra["config"] = config_file.string();
      s.wall_s = std::chrono::duration<double>(std::chrono::steady_clock::now() - wall0).count();
      if (!host::io::write_summary_json(out / "summary.json", s, err)) throw OutputError(err);
    }
    std::printf("%s: distance_m %.1f scans %zu ate_rmse_m %.4f odom_ate_rmse_m %.3f max_pos_err_m %.3f "
                "max_heading_err_deg %.2f final_pos_err_m %.3f prediction_only %llu features %d odometry_scale %.4f rotation_scale %.4f rotation_per_m %.4f ate_aligned_rmse_m %.4f ate_alignment_deg %.3f online_ate_rmse_m %.4f online_max_heading_err_deg %.2f loop_edges %llu loop_optimizations %llu%s\n",
                tour_path.filename().c_str(), r.distance_m, r.samples.size(), r.ate_rmse_m, r.odom_ate_rmse_m,
                r.max_pos_err_m, r.max_heading_err_deg, r.final_pos_err_m,
                static_cast<unsigned long long>(r.prediction_only), r.features, r.odometry_scale, r.odometry_rotation_scale, r.odometry_rotation_per_m,
                r.ate_aligned_rmse_m, r.ate_alignment_deg, r.online_ate_rmse_m, r.online_max_heading_err_deg,
                static_cast<unsigned long long>(r.loop_edges), static_cast<unsigned long long>(r.optimizations),
                r.collided ? " COLLIDED" : "");
    return r.tour_finished && !r.collided ? kExitOk : kExitUnfinished;
  } catch (const hil::WorldError& e) {
    return report(e.what(), kExitData);
  } catch (const host::ConfigError& e) {
    return report(e.what(), kExitConfig);
  } catch (const OutputError& e) {
    return report(e.what(), kExitConfig);
  }
}

}  // namespace

int main(int argc, char** argv) { return splam::host::guarded_main("sim-tour", run, argc, argv); }
