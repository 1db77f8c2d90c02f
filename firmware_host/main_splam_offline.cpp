// splam-offline: runs the core localizer over a CARMEN log and writes the run outputs.
//   splam-offline --carmen LOG[.gz] --out DIR [--config FILE] [options]
// See --help. Defaults work on every log in ../shared/data/carmen/ (no per-log tuning).
// Exit codes (firmware_host/common/exit_codes.hpp): 0 ok, 64 usage, 65 the log (missing, unreadable,
// refused for its share of malformed lines, no laser line) or the relations file, 70 internal,
// 78 the config, or an output folder that cannot be written (as splamd's).
#include <unistd.h>

#include <charconv>
#include <cmath>
#include <filesystem>
#include <optional>
#include <cstdio>
#include <cstdlib>
#include <exception>
#include <string>
#include <vector>

#include "firmware_host/common/exit_codes.hpp"
#include "firmware_host/common/paths.hpp"
#include "firmware_host/config/config.hpp"
#include "firmware_host/eval/offline.hpp"
#include "firmware_host/eval/relations.hpp"

namespace {

void usage(std::FILE* f) {
  std::fputs(
      "usage: splam-offline --carmen LOG[.gz] --out DIR [--config FILE] [options]\n"
      "  Runs the localizer over a CARMEN log (FLASER/ROBOTLASER1 with their odometry) and writes\n"
      "  corrected.clf, trajectory.csv, map.json, map.svg, map.pgm/map.yaml, summary.json, events.log.\n"
      "options:\n"
      "  --beam-angles carmen|even   n = 180/360 beams: 180/n deg steps from -90 (default, CARMEN and\n"
      "                              GMapping) or spread evenly over -90..+90 (CSM)\n"
      "  --no-return M               ranges >= M metres are no return (default 50)\n"
      "  --laser-offset M            laser ahead of the robot centre along x (default: PARAM\n"
      "                              robot_frontlaser_offset, else from the file name: FR079 -0.04,\n"
      "                              FR clinic 0.22, others 0)\n"
      "  --known-poses | --odometry  map from the log's poses (GMapping-corrected logs; detected by\n"
      "                              default) or localize from its odometry\n"
      "  --relations FILE            score the run against a relations file and print the figures\n"
      "  --max-scans N               stop after N scans\n"
      "  --no-progress               no progress line even on a terminal\n"
      "exit: 0 ok, 64 usage, 65 bad log or relations file (a log is refused past [carmen]\n"
      "  max_bad_line_share of malformed lines), 70 internal error, 78 config or output folder\n",
      f);
}

bool parse_double(const std::string& s, double& v) {
  const auto [p, ec] = std::from_chars(s.data(), s.data() + s.size(), v);
  return ec == std::errc() && p == s.data() + s.size();
}

int run(int argc, char** argv) {
  using namespace splam::host;
  eval::OfflineOptions opt;
  std::string relations;
  std::optional<io::BeamAngleConvention> flag_angles;
  std::optional<double> flag_no_return, flag_offset;
  bool progress = true;
  std::vector<std::string> args(argv + 1, argv + argc);
  auto value = [&](std::size_t& i, const char* name) -> const std::string* {
    if (i + 1 >= args.size()) {
      std::fprintf(stderr, "splam-offline: %s needs a value\n", name);
      return nullptr;
    }
    return &args[++i];
  };
  for (std::size_t i = 0; i < args.size(); ++i) {
    const std::string& a = args[i];
    const std::string* v = nullptr;
    double d = 0.0;
    if (a == "--help" || a == "-h") {
      usage(stdout);
      return 0;
    } else if (a == "--carmen") {
      if (!(v = value(i, "--carmen"))) return kExitUsage;
      opt.log = *v;
    } else if (a == "--out") {
      if (!(v = value(i, "--out"))) return kExitUsage;
      opt.out_dir = *v;
    } else if (a == "--config") {
      if (!(v = value(i, "--config"))) return kExitUsage;
      opt.config_source = *v;
    } else if (a == "--beam-angles") {
      if (!(v = value(i, "--beam-angles"))) return kExitUsage;
      if (*v == "carmen")
        flag_angles = io::BeamAngleConvention::kCarmenStep;
      else if (*v == "even")
        flag_angles = io::BeamAngleConvention::kEvenSpread;
      else {
        std::fprintf(stderr, "splam-offline: --beam-angles takes carmen or even, not '%s'\n", v->c_str());
        return kExitUsage;
      }
    } else if (a == "--no-return") {
      if (!(v = value(i, "--no-return"))) return kExitUsage;
      if (!parse_double(*v, d) || d <= 0) {
        std::fprintf(stderr, "splam-offline: --no-return needs a positive number of metres, not '%s'\n", v->c_str());
        return kExitUsage;
      }
      flag_no_return = d;
    } else if (a == "--laser-offset") {
      if (!(v = value(i, "--laser-offset"))) return kExitUsage;
      if (!parse_double(*v, d) || std::abs(d) > 2.0) {
        std::fprintf(stderr, "splam-offline: --laser-offset needs metres in [-2, 2], not '%s'\n", v->c_str());
        return kExitUsage;
      }
      flag_offset = d;
    } else if (a == "--known-poses") {
      opt.known_poses = true;
    } else if (a == "--odometry") {
      opt.known_poses = false;
    } else if (a == "--relations") {
      if (!(v = value(i, "--relations"))) return kExitUsage;
      relations = *v;
    } else if (a == "--max-scans") {
      if (!(v = value(i, "--max-scans"))) return kExitUsage;
      if (!parse_double(*v, d) || d < 1) {
        std::fprintf(stderr, "splam-offline: --max-scans needs a positive count, not '%s'\n", v->c_str());
        return kExitUsage;
      }
      opt.max_scans = static_cast<std::uint64_t>(d);
    } else if (a == "--no-progress") {
      progress = false;
    } else {
      std::fprintf(stderr, "splam-offline: unknown argument '%s'\n", a.c_str());
      usage(stderr);
      return kExitUsage;
    }
  }
  if (opt.log.empty() || opt.out_dir.empty()) {
    std::fputs("splam-offline: --carmen LOG and --out DIR are required\n", stderr);
    usage(stderr);
    return kExitUsage;
  }
  opt.progress = progress && ::isatty(STDERR_FILENO);

  // Config: the given file, else the default carmen.toml (the logs' SICK lasers, not the robot's
  // URG-04LX of splamd.toml) where installed; flags override it.
  const std::filesystem::path config_file =
      opt.config_source.empty() ? config_path("carmen.toml") : std::filesystem::path(opt.config_source);
  if (!opt.config_source.empty() || std::filesystem::exists(config_file)) {
    try {
      const SplamConfig cfg = load_config(config_file);
      opt.carmen = cfg.carmen;
      // One parameter set for every log: the config's. The laser mounting comes from the log
      // (offset of [carmen] / PARAM / file name), not from [localization] (the URG on the P3DX).
      opt.features = cfg.features;
      opt.localizer = cfg.localization;
      opt.map = cfg.map;
      opt.graph = cfg.graph;
      opt.config_source = config_file.string();
    } catch (const ConfigError& e) {
      std::fprintf(stderr, "splam-offline: %s\n", e.what());
      return kExitConfig;
    }
  }
  if (flag_angles) opt.carmen.angles = *flag_angles;
  if (flag_no_return) opt.carmen.no_return_threshold_m = *flag_no_return;
  if (flag_offset) opt.carmen.laser_offset_x_m = *flag_offset;

  eval::OfflineResult res;
  if (!eval::run_offline(opt, res)) {
    std::fprintf(stderr, "splam-offline: %s\n", res.error.c_str());
    return res.failure == eval::OfflineResult::Failure::kOutput ? kExitConfig : kExitData;
  }
  const auto& s = res.summary;
  if (res.known_poses) std::puts("mapping from the log's given poses (GMapping-corrected log: no raw odometry)");
  std::printf("scans %llu features %d distance_m %.1f duration_s %.1f wall_s %.2f realtime_x %.0f (cpu %.0f)\n",
              static_cast<unsigned long long>(s.scans), s.features, s.distance_m, s.duration_s, s.wall_s,
              res.realtime_factor, res.realtime_factor_cpu);
  std::printf("latency_us p50 %.1f p99 %.1f max %.1f allocations_after_init %llu prediction_only %llu\n",
              s.latency_us.p50, s.latency_us.p99, s.latency_us.max,
              static_cast<unsigned long long>(s.allocations_after_init),
              static_cast<unsigned long long>(res.prediction_only));
  if (res.issues > 0)
    std::printf("malformed lines skipped: %llu (see events.log)\n", static_cast<unsigned long long>(res.issues));
  std::printf("outputs in %s\n", opt.out_dir.c_str());
  if (!relations.empty()) {
    std::vector<eval::Relation> rel;
    std::string error;
    if (!eval::load_relations(relations, rel, error)) {
      std::fprintf(stderr, "splam-offline: %s\n", error.c_str());
      return kExitData;
    }
    std::fputs(eval::format_relations(eval::evaluate_relations(res.estimate, rel)).c_str(), stdout);
  }
  return 0;
}

}  // namespace

int main(int argc, char** argv) { return splam::host::guarded_main("splam-offline", run, argc, argv); }
