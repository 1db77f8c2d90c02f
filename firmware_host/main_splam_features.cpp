// splam-features: runs the feature extractor on one scan from a file and shows what it found.
//   splam-features --scan FILE [--index N] [--svg OUT] [--json OUT] [--config FILE]
// FILE is told by its content, gzip or not: a raw SCIP 2.0 reply (as the URG-04LX sent it) or a
// CARMEN log (--index N picks the N-th laser line, from 0). --svg draws the points and features;
// --json writes the features in the feature format of map.json (splam-map/1) in the sensor frame.
// The extractor's settings are the [features] of config/splamd.toml for a SCIP reply (the robot's
// URG-04LX) and of config/carmen.toml for a CARMEN log (the logs' SICK lasers; its [carmen] reads
// the log), as splam-offline uses them; --config FILE takes them from FILE instead.
// Exit codes (firmware_host/common/exit_codes.hpp): 0 ok, 64 usage, 65 the scan file (missing,
// unreadable, malformed, no such index, a bad geometry), 70 internal, 78 the config, or an output
// (--svg, --json) that cannot be written (as splamd's output folder).
#include <chrono>
#include <cstdio>
#include <cstdlib>
#include <exception>
#include <fstream>
#include <memory>
#include <string>
#include <vector>

#include <nlohmann/json.hpp>

#include "core/features/feature_extractor.hpp"
#include "firmware_host/common/exit_codes.hpp"
#include "firmware_host/common/paths.hpp"
#include "firmware_host/config/config.hpp"
#include "firmware_host/features/scan_source.hpp"
#include "firmware_host/svg/svg_writer.hpp"

namespace {

using splam::core::Vec2;
using splam::host::kExitConfig;
using splam::host::kExitData;
using splam::host::kExitInternal;
using splam::host::kExitUsage;

const char* kind_name(splam::core::FeatureKind k) { return k == splam::core::FeatureKind::kLine ? "line" : "curve"; }
const char* end_name(splam::core::EndKind k) {
  switch (k) {
    case splam::core::EndKind::kWallEnd: return "wall_end";
    case splam::core::EndKind::kOcclusion: return "occlusion";
    case splam::core::EndKind::kFieldOfView: return "field_of_view";
  }
  return "?";
}

int usage(const char* why) {
  if (why) std::fprintf(stderr, "splam-features: %s\n", why);
  std::fprintf(stderr, "usage: splam-features --scan FILE [--index N] [--svg OUT] [--json OUT] [--config FILE]\n");
  return kExitUsage;
}

std::vector<Vec2> samples_of(const splam::core::BSpline2& c, double step_m) {
  std::vector<Vec2> out(4096);
  out.resize(static_cast<std::size_t>(c.sample_equal_arclength(step_m, out)));
  return out;
}

int run(int argc, char** argv) {
  std::string scan_path, svg_path, json_path, config_arg;
  int index = 0;
  for (int i = 1; i < argc; ++i) {
    const std::string a = argv[i];
    auto value = [&](const char* name) -> const char* {
      if (i + 1 >= argc) {
        std::fprintf(stderr, "splam-features: %s needs a value\n", name);
        std::exit(kExitUsage);
      }
      return argv[++i];
    };
    if (a == "--scan") scan_path = value("--scan");
    else if (a == "--index") {
      char* end = nullptr;
      const char* v = value("--index");
      index = static_cast<int>(std::strtol(v, &end, 10));
      if (!end || *end != '\0' || index < 0) return usage("--index wants a whole number >= 0");
    } else if (a == "--svg") svg_path = value("--svg");
    else if (a == "--json") json_path = value("--json");
    else if (a == "--config") config_arg = value("--config");
    else if (a == "-h" || a == "--help") return usage(nullptr), 0;
    else return usage(("unknown argument " + a).c_str());
  }
  if (scan_path.empty()) return usage("--scan FILE is required");

  namespace sf = splam::host::features;
  std::string error;
  sf::ScanFileKind kind = sf::ScanFileKind::kScip;
  if (!sf::scan_file_kind(scan_path, kind, error)) {
    std::fprintf(stderr, "splam-features: %s\n", error.c_str());
    return kExitData;
  }
  // The config for the laser the file comes from, found as the other executables find theirs.
  const std::filesystem::path config_file =
      !config_arg.empty()                 ? std::filesystem::path(config_arg)
      : kind == sf::ScanFileKind::kCarmen ? splam::host::config_path("carmen.toml")
                                          : splam::host::config_path("splamd.toml");
  splam::host::SplamConfig cfg;
  std::string config_used = "built-in defaults";
  if (!config_arg.empty() || std::filesystem::exists(config_file)) {
    try {
      cfg = splam::host::load_config(config_file);
      config_used = config_file.string();
    } catch (const splam::host::ConfigError& e) {
      std::fprintf(stderr, "splam-features: %s\n", e.what());
      return kExitConfig;
    }
  } else {
    std::fprintf(stderr, "splam-features: %s not found: built-in defaults apply\n", config_file.string().c_str());
  }

  auto scan = std::make_unique<splam::core::LaserScan>();
  sf::ScanFileInfo info;
  if (!sf::load_scan_file(scan_path, index, *scan, info, error, cfg.carmen)) {
    std::fprintf(stderr, "splam-features: %s\n", error.c_str());
    return kExitData;
  }
  splam::core::FeatureExtractor fx(cfg.features);
  auto fs = std::make_unique<splam::core::FeatureSet>();
  const auto t0 = std::chrono::steady_clock::now();
  const auto status = fx.extract(*scan, *fs);
  const auto t1 = std::chrono::steady_clock::now();
  if (status == splam::core::ExtractStatus::kBadGeometry) {
    std::fprintf(stderr, "splam-features: %s: scan %d has a bad geometry (%u beams, step %g rad)\n",
                 scan_path.c_str(), index, scan->beam_count, scan->geometry.angle_step_rad);
    return kExitData;
  }
  int valid = 0, covered = 0;
  {
    std::vector<char> in(scan->beam_count, 0);
    for (const auto& f : fs->features())
      for (int b = f.first_beam; b <= f.last_beam; ++b) in[b] = 1;
    for (std::uint32_t b = 0; b < scan->beam_count; ++b) {
      if (scan->code[b] != splam::core::kBeamValid || scan->range_m[b] > 8.0f) continue;
      ++valid;
      covered += in[b];
    }
  }
  std::printf("%s: scan %d (%s, %s)\nconfig: %s\n", scan_path.c_str(), index,
              info.kind == sf::ScanFileKind::kScip ? "SCIP" : "CARMEN", info.geometry.c_str(), config_used.c_str());
  std::printf("%u beams, %d points, %d features in %.1f us; %d of %d valid beams (<= 8 m) in a feature (%.1f%%)\n",
              scan->beam_count, fs->point_count, fs->count,
              std::chrono::duration<double, std::micro>(t1 - t0).count(), covered, valid,
              valid ? 100.0 * covered / valid : 0.0);
  for (int i = 0; i < fs->count; ++i) {
    const auto& f = fs->items[i];
    std::printf("  %3d %-5s beams %3d..%3d points %3d ctrl %2d length %.2f m rms %.1f mm ends %s/%s\n", i,
                kind_name(f.kind), f.first_beam, f.last_beam, f.point_count, f.curve.control_count(), f.length_m,
                f.residual_rms_m * 1e3, end_name(f.end_kind[0]), end_name(f.end_kind[1]));
  }

  if (!json_path.empty()) {
    nlohmann::json features = nlohmann::json::array();
    for (int i = 0; i < fs->count; ++i) {
      const auto& f = fs->items[i];
      nlohmann::json cps = nlohmann::json::array();
      for (const Vec2& p : f.curve.control_points()) cps.push_back({p.x(), p.y()});
      features.push_back({{"id", i},
                          {"kind", kind_name(f.kind)},
                          {"degree", f.curve.degree()},
                          {"knots", std::vector<double>(f.curve.knots().begin(), f.curve.knots().end())},
                          {"control_points", cps},
                          {"length_m", f.length_m},
                          {"observations", 1},
                          {"first_beam", f.first_beam},
                          {"last_beam", f.last_beam},
                          {"point_count", f.point_count},
                          {"residual_rms_m", f.residual_rms_m},
                          {"end_kinds", {end_name(f.end_kind[0]), end_name(f.end_kind[1])}}});
    }
    const nlohmann::json doc = {{"format", "splam-map/1"}, {"frame", "sensor"}, {"source", scan_path},
                                {"index", index}, {"config", config_used}, {"features", features}};
    std::ofstream out(json_path);
    out << doc.dump(1) << "\n";
    if (!out) {
      std::fprintf(stderr, "splam-features: %s: cannot write\n", json_path.c_str());
      return kExitConfig;
    }
  }

  if (!svg_path.empty()) {
    Vec2 lo(-0.5, -0.5), hi(0.5, 0.5);
    for (int k = 0; k < fs->point_count; ++k) {
      lo = lo.cwiseMin(fs->points[k]);
      hi = hi.cwiseMax(fs->points[k]);
    }
    splam::host::SvgWriter svg(lo, hi, 0.5, 100.0);
    const double dot_m = std::max(0.01, 0.004 * (hi - lo).maxCoeff());
    splam::host::SvgStyle pts_style{"none", 0.0, "#888888", 1.0, ""};
    splam::host::SvgStyle line_style{"#1f5fd0", dot_m, "none", 0.9, ""};
    splam::host::SvgStyle curve_style{"#d03a1f", dot_m, "none", 0.9, ""};
    splam::host::SvgStyle ctrl_style{"#d03a1f", 0.3 * dot_m, "none", 0.6, "0.05 0.03"};
    svg.begin_group("points");
    for (int k = 0; k < fs->point_count; ++k) svg.circle(fs->points[k], 0.5 * dot_m, pts_style);
    svg.end_group();
    svg.begin_group("features");
    for (int i = 0; i < fs->count; ++i) {
      const auto& f = fs->items[i];
      const bool line = f.kind == splam::core::FeatureKind::kLine;
      svg.polyline(samples_of(f.curve, 0.01), line ? line_style : curve_style);
      if (!line) {
        std::vector<Vec2> poly(f.curve.control_points().begin(), f.curve.control_points().end());
        svg.polyline(poly, ctrl_style);
      }
    }
    svg.end_group();
    svg.pose(splam::core::Pose2{}, 0.1, splam::host::SvgStyle{"black", 0.3 * dot_m, "none", 1.0, ""});
    svg.legend("points", pts_style, splam::host::SvgWriter::LegendMark::kDot);
    svg.legend("lines", line_style);
    svg.legend("curves (cubic B-splines)", curve_style);
    svg.legend("control polygons", ctrl_style);
    svg.scale_bar();
    svg.title(scan_path + " scan " + std::to_string(index) + ": " + std::to_string(fs->count) + " features, sensor frame");
    try {
      svg.save(svg_path);
    } catch (const std::exception& e) {
      std::fprintf(stderr, "splam-features: %s\n", e.what());
      return kExitConfig;
    }
  }
  return 0;
}

}  // namespace

int main(int argc, char** argv) { return splam::host::guarded_main("splam-features", run, argc, argv); }
