// splam-world-demo: loads a world, drives a simulated URG-04LX along a path through it (a tour
// from config/tours, or a wander when the world has none), ray-casting every scan, and draws
// DIR/world.svg with the walls, the path, some of the beams and their hits.
// Exit codes (firmware_host/common/exit_codes.hpp): 0 ok, 64 usage, 65 the world or tour file
// missing or malformed, 70 internal, 78 DIR/world.svg cannot be written (as splamd's output folder).
#include <chrono>
#include <cmath>
#include <cstdio>
#include <cstdlib>
#include <exception>
#include <filesystem>
#include <numbers>
#include <string>
#include <vector>

#include "firmware_host/common/exit_codes.hpp"
#include "firmware_host/common/paths.hpp"
#include "firmware_host/svg/svg_writer.hpp"
#include "hil_mocks/world/free_space.hpp"
#include "hil_mocks/world/tour.hpp"
#include "hil_mocks/world/world.hpp"

namespace {

using splam::core::Pose2;
using splam::core::Vec2;
using splam::hil::World;
using splam::host::kExitConfig;
using splam::host::kExitData;
using splam::host::kExitInternal;
using splam::host::kExitOk;
using splam::host::kExitUsage;
namespace fs = std::filesystem;

constexpr double kPi = std::numbers::pi;
// URG-04LX as the emulator presents it: 682 beams over -119.5..+119.5 deg, 5.6 m.
constexpr int kBeams = 682;
constexpr double kAngleMin_rad = -119.5 * kPi / 180.0;
constexpr double kAngleStep_rad = 239.0 * kPi / 180.0 / (kBeams - 1);
constexpr double kMaxRange_m = 5.6;

void usage() {
  std::fprintf(stderr,
               "usage: splam-world-demo --out DIR [--world FILE] [--tour FILE] [--scan-spacing-m S]\n"
               "  Loads the world (default config/worlds/corridors.json), ray-casts URG-04LX scans\n"
               "  (682 beams, +-119.5 deg, 5.6 m) every S metres (default 0.05: 0.5 m/s at 10 Hz) along\n"
               "  the tour (default config/tours/<world>-tour.json, else a wander), and writes DIR/world.svg.\n");
}

// A path for worlds without a tour: from the start, head each time for the longest free beam.
splam::hil::Tour wander(const World& w, int legs) {
  splam::hil::Tour t{w.name(), {w.start().translation()}};
  Vec2 p = w.start().translation();
  double heading = w.start().th_rad;
  for (int k = 0; k < legs; ++k) {
    double best_len = 0.0, best_a = heading;
    for (int i = 0; i < 72; ++i) {
      const double a = heading + (i - 36) * (2 * kPi / 72);
      if (std::abs(std::remainder(a - heading, 2 * kPi)) > 0.8 * kPi) continue;  // no U-turns
      const auto h = w.ray_cast(p, a, 6.0);
      const double len = h ? h->range_m : 6.0;
      // Favour turning a little, so the wander does not ping-pong along one corridor.
      const double score = len * (1.0 + 0.2 * std::abs(std::sin(a - heading)));
      if (score > best_len) best_len = score, best_a = a;
    }
    double len = std::min(4.0, (w.ray_cast(p, best_a, 6.0) ? w.ray_cast(p, best_a, 6.0)->range_m : 6.0) - 0.7);
    const Vec2 d(std::cos(best_a), std::sin(best_a));
    while (len > 0.2) {  // shorten until the whole leg keeps the disk clear with margin
      bool ok = true;
      for (double s = 0.0; s <= len && ok; s += 0.02) ok = w.clearance_m(p + s * d) > 0.41;
      if (ok) break;
      len -= 0.2;
    }
    if (len <= 0.2) {
      heading += kPi / 2;
      continue;
    }
    p += len * d;
    heading = best_a;
    t.waypoints.push_back(p);
  }
  return t;
}

struct DrawnScan {
  Pose2 pose;
  std::vector<double> range_m;  // < 0: no return
};

int run(int argc, char** argv) {
  fs::path out_dir, world_file, tour_file;
  double spacing_m = 0.05;
  for (int i = 1; i < argc; ++i) {
    const std::string a = argv[i];
    auto value = [&]() -> std::string {
      if (i + 1 >= argc) {
        std::fprintf(stderr, "splam-world-demo: %s needs a value\n", a.c_str());
        std::exit(kExitUsage);
      }
      return argv[++i];
    };
    if (a == "--out") out_dir = value();
    else if (a == "--world") world_file = value();
    else if (a == "--tour") tour_file = value();
    else if (a == "--scan-spacing-m") spacing_m = std::atof(value().c_str());
    else if (a == "-h" || a == "--help") {
      usage();
      return kExitOk;
    } else {
      std::fprintf(stderr, "splam-world-demo: unknown argument %s\n", a.c_str());
      usage();
      return kExitUsage;
    }
  }
  if (out_dir.empty() || !(spacing_m > 0.0)) {
    usage();
    return kExitUsage;
  }
  if (world_file.empty()) world_file = splam::host::config_path("worlds/corridors.json");

  try {
    const auto t_load0 = std::chrono::steady_clock::now();
    const World world = World::load_file(world_file);
    const auto t_load1 = std::chrono::steady_clock::now();
    std::printf("world: %s (%s): %zu elements -> %zu segments, %zu arcs; bounds %.1f x %.1f m; loaded in %.0f ms\n",
                world.name().c_str(), world_file.string().c_str(), world.elements().size(), world.segments().size(),
                world.arcs().size(), world.bounds().width_m(), world.bounds().height_m(),
                std::chrono::duration<double, std::milli>(t_load1 - t_load0).count());

    splam::hil::Tour tour;
    std::string path_what;
    if (tour_file.empty()) {
      const fs::path def = splam::host::config_path("tours/" + world.name() + "-tour.json");
      if (fs::exists(def)) tour_file = def;
    }
    if (!tour_file.empty()) {
      tour = splam::hil::load_tour_file(tour_file);
      path_what = "tour " + tour_file.filename().string();
    } else {
      tour = wander(world, 60);
      path_what = "wander (no tour for this world)";
    }
    const double length_m = tour.length_m();
    const double min_clear = tour.min_clearance_m(world, 0.02);

    const splam::hil::FreeSpace free_space = splam::hil::FreeSpace::compute(world);
    splam::hil::CoverageTracker coverage(free_space);

    const int scans = static_cast<int>(std::floor(length_m / spacing_m)) + 1;
    const int draw_every = std::max(1, scans / 14);
    std::vector<DrawnScan> drawn;
    long hits = 0, misses = 0;
    double range_sum = 0.0, range_min = 1e9;
    const auto t0 = std::chrono::steady_clock::now();
    for (int k = 0; k < scans; ++k) {
      const double s = std::min(length_m, k * spacing_m);
      const Vec2 p = tour.point_at(s);
      const Pose2 pose{p.x(), p.y(), tour.heading_at(s)};
      const bool keep = k % draw_every == draw_every / 2;
      if (keep) drawn.push_back({pose, {}});
      for (int b = 0; b < kBeams; ++b) {
        const auto h = coverage.cast(world, p, pose.th_rad + kAngleMin_rad + b * kAngleStep_rad, kMaxRange_m);
        if (h) {
          ++hits;
          range_sum += h->range_m;
          range_min = std::min(range_min, h->range_m);
        } else {
          ++misses;
        }
        if (keep) drawn.back().range_m.push_back(h ? h->range_m : -1.0);
      }
    }
    const double secs = std::chrono::duration<double>(std::chrono::steady_clock::now() - t0).count();
    const long rays = hits + misses;

    // Pure ray casting rate, without the coverage bookkeeping.
    const auto t2 = std::chrono::steady_clock::now();
    double sink = 0.0;
    long pure = 0;
    for (int k = 0; k < scans; k += 4) {
      const double s = k * spacing_m;
      const Vec2 p = tour.point_at(s);
      const double th = tour.heading_at(s);
      for (int b = 0; b < kBeams; ++b, ++pure)
        if (const auto h = world.ray_cast(p, th + kAngleMin_rad + b * kAngleStep_rad, kMaxRange_m)) sink += h->range_m;
    }
    const double pure_secs = std::chrono::duration<double>(std::chrono::steady_clock::now() - t2).count();

    std::printf("path: %s, %zu waypoints, %.1f m, smallest wall clearance of the robot centre %.2f m\n",
                path_what.c_str(), tour.waypoints.size(), length_m, min_clear);
    std::printf("scans: %d URG-04LX scans every %.2f m (%d beams, -119.5..+119.5 deg, %.1f m): %ld rays, %ld hits "
                "(%.1f%%), mean hit range %.2f m, nearest %.2f m\n",
                scans, spacing_m, kBeams, kMaxRange_m, rays, hits, 100.0 * hits / std::max(1L, rays),
                hits ? range_sum / hits : 0.0, hits ? range_min : 0.0);
    std::printf("speed: %.2f M rays/s with coverage bookkeeping, %.2f M rays/s ray casting alone (%.1f ms per scan)\n",
                rays / secs / 1e6, pure / pure_secs / 1e6, 1e3 * pure_secs / std::max(1L, pure) * kBeams);
    std::printf("coverage: %.1f%% of %.1f m2 reachable free space seen by some beam\n", 100.0 * coverage.coverage(),
                free_space.area_m2());

    // The drawing.
    splam::host::SvgWriter svg(world.bounds().min, world.bounds().max, 1.0, 25.0);
    const splam::host::SvgStyle wall{"black", 0.06, "none", 1.0, ""};
    const splam::host::SvgStyle path_style{"#1f5fbf", 0.07, "none", 0.9, ""};
    const splam::host::SvgStyle beam{"#e08020", 0.015, "none", 0.7, ""};
    const splam::host::SvgStyle miss{"#999999", 0.012, "none", 0.6, "0.1 0.1"};
    const splam::host::SvgStyle hit{"none", 0.0, "#d02020", 1.0, ""};
    const splam::host::SvgStyle laser{"#d02020", 0.05, "white", 1.0, ""};
    const splam::host::SvgStyle start{"#108010", 0.08, "#a0e0a0", 1.0, ""};
    svg.begin_group("walls");
    for (const auto& e : world.elements()) {
      using splam::hil::WallType;
      if (e.type == WallType::kCircle) svg.circle(e.center, e.radius_m, wall);
      else if (e.type == WallType::kArc)
        svg.arc(e.center, e.radius_m, e.start_deg * kPi / 180, e.end_deg * kPi / 180, wall);
      else svg.polyline(e.outline, wall);
    }
    svg.end_group();
    svg.begin_group("path");
    svg.polyline(tour.waypoints, path_style);
    svg.end_group();
    svg.begin_group("beams");
    for (const auto& d : drawn) {
      for (int b = 0; b < kBeams; b += 6) {
        const double a = d.pose.th_rad + kAngleMin_rad + b * kAngleStep_rad;
        const Vec2 u(std::cos(a), std::sin(a));
        const double r = d.range_m[b];
        svg.line(d.pose.translation(), d.pose.translation() + (r < 0 ? kMaxRange_m : r) * u, r < 0 ? miss : beam);
      }
    }
    svg.end_group();
    svg.begin_group("hits");
    for (const auto& d : drawn) {
      for (int b = 0; b < kBeams; b += 2) {
        const double a = d.pose.th_rad + kAngleMin_rad + b * kAngleStep_rad;
        if (d.range_m[b] > 0) svg.circle(d.pose.translation() + d.range_m[b] * Vec2(std::cos(a), std::sin(a)), 0.035, hit);
      }
      svg.pose(d.pose, 0.18, laser);
    }
    svg.end_group();
    svg.pose(world.start(), 0.26, start);
    char title[256];
    std::snprintf(title, sizeof title, "world %s, %s, %.0f m\n%d URG-04LX scans of %d beams, coverage %.0f%% of %.0f m2 reachable",
                  world.name().c_str(), path_what.c_str(), length_m, scans, kBeams, 100.0 * coverage.coverage(),
                  free_space.area_m2());
    svg.title(title);
    svg.scale_bar();
    using Mark = splam::host::SvgWriter::LegendMark;
    svg.legend("walls", wall);
    svg.legend("path", path_style);
    svg.legend("beams (every 6th)", beam);
    svg.legend("no return (5.6 m)", miss);
    svg.legend("hits", hit, Mark::kDot);
    svg.legend("laser poses drawn", laser, Mark::kDot);
    svg.legend("start", start, Mark::kDot);
    const fs::path svg_path = out_dir / "world.svg";
    try {
      fs::create_directories(out_dir);
      svg.save(svg_path);
    } catch (const std::exception& e) {
      std::fprintf(stderr, "splam-world-demo: %s\n", e.what());
      return kExitConfig;
    }
    std::printf("wrote %s (%zu drawn scans)%s\n", svg_path.string().c_str(), drawn.size(), sink < 0 ? "" : "");
    return kExitOk;
  } catch (const splam::hil::WorldError& e) {  // the world or the tour file
    std::fprintf(stderr, "splam-world-demo: %s\n", e.what());
    return kExitData;
  }
}

}  // namespace

int main(int argc, char** argv) { return splam::host::guarded_main("splam-world-demo", run, argc, argv); }
