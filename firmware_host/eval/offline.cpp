#include "firmware_host/eval/offline.hpp"

#include <zlib.h>

#include <algorithm>
#include <chrono>
#include <numbers>
#include <cmath>
#include <cstdio>
#include <cstring>
#include <ctime>
#include <memory>

#include "core/localization/odometry_buffer.hpp"
#include "firmware_host/eval/laser_latency.hpp"
#include "firmware_host/io/map_export.hpp"
#include "firmware_host/io/odometry_repair.hpp"
#include "rt/alloc_counter.hpp"

namespace splam::host::eval {

namespace fs = std::filesystem;
using core::Pose2;

bool looks_gmapping_corrected(const fs::path& log) {
  if (log.filename().string().find("corrected") != std::string::npos) return true;
  gzFile f = gzopen(log.c_str(), "rb");
  if (f == nullptr) return false;
  char buf[8192];
  bool found = false;
  for (int i = 0; i < 20000 && gzgets(f, buf, sizeof buf) != nullptr; ++i) {
    if (std::strncmp(buf, "NEFF ", 5) == 0) {
      found = true;
      break;
    }
  }
  gzclose(f);
  return found;
}

namespace {

double thread_cpu_s() {
  timespec ts{};
  clock_gettime(CLOCK_THREAD_CPUTIME_ID, &ts);
  return static_cast<double>(ts.tv_sec) + 1e-9 * static_cast<double>(ts.tv_nsec);
}

double seconds_since(std::chrono::steady_clock::time_point t0) {
  return std::chrono::duration<double>(std::chrono::steady_clock::now() - t0).count();
}

}  // namespace

bool run_offline(const OfflineOptions& opt, OfflineResult& res) {
  const auto wall0 = std::chrono::steady_clock::now();
  res = OfflineResult{};
  io::CarmenReader reader(opt.carmen);
  auto fail = [&res](OfflineResult::Failure why, std::string error) {
    res.failure = why;
    res.error = std::move(error);
    return false;
  };
  if (!reader.open(opt.log)) return fail(OfflineResult::Failure::kLog, reader.error());
  res.known_poses = opt.known_poses.value_or(looks_gmapping_corrected(opt.log));
  std::error_code ec;
  const std::uintmax_t file_size = fs::file_size(opt.log, ec);

  io::EventLog events;
  if (!opt.out_dir.empty()) {
    fs::create_directories(opt.out_dir, ec);
    if (ec)
      return fail(OfflineResult::Failure::kOutput,
                  "cannot create output folder " + opt.out_dir.string() + ": " + ec.message());
    std::string err;
    if (!events.open(opt.out_dir / "events.log", err)) return fail(OfflineResult::Failure::kOutput, err);
  }
  auto note = [&](double t_s, const std::string& text) {
    res.notes.push_back(text);
    events.event(t_s, text);
  };

  // The localizer is built once the first laser line has told us the laser offset (a PARAM line
  // may come first).
  std::unique_ptr<core::Localizer> loc;
  core::LocalizerParams lp = opt.localizer;

  core::GraphMapperParams gp = opt.graph;
  if (res.known_poses) gp.enabled = false;  // given poses are not corrected
  core::GraphMapper graph(gp);
  std::vector<io::TrajectoryRow> rows;
  std::vector<io::ClfPoseEdit> edits;
  std::vector<int> edit_of_scan;  // index into edits, or -1 (a ROBOTLASER1 line)
  edit_of_scan.reserve(1 << 16);
  std::vector<double> latency_us;
  rows.reserve(1 << 16);
  edits.reserve(1 << 16);
  latency_us.reserve(1 << 16);
  res.estimate.reserve(1 << 16);

  auto rec = std::make_unique<io::CarmenRecord>();
  std::uint64_t scans = 0, allocations = 0;
  double first_t = 0.0, last_t = 0.0, distance_m = 0.0;
  Pose2 last_odo;
  int fallback_run = 0;
  bool map_full_noted = false;
  const bool tty = opt.progress;
  const auto loop0 = std::chrono::steady_clock::now();
  const double cpu0 = thread_cpu_s();

  io::OdometryRepair repair;
  // The (repaired) odometry by time, for looking it up at the scan's measurement time
  // (laser_latency_s), from the ODOM lines and the laser lines.
  core::OdometryBuffer odometry(256, 0);
  LaserLatencyEstimator latency(opt.carmen.laser_latency_max_s, 0.01, 200, opt.carmen.laser_latency_s);
  const bool learn_latency = opt.carmen.laser_latency_max_s > 0.0;
  while (reader.next(*rec)) {
    if (rec->kind == io::CarmenKind::kOdom && !res.known_poses) {
      if (opt.repair_odometry) repair.on_odom(rec->odom, rec->tv_mps);
      odometry.push(rec->ipc_timestamp.ns, opt.repair_odometry ? repair.at(rec->odom) : rec->odom);
      continue;
    }
    if (rec->kind != io::CarmenKind::kFlaser && rec->kind != io::CarmenKind::kRobotLaser) continue;
    const double t = rec->ipc_timestamp.s;
    if (!loc) {
      lp.T_base_laser = {reader.laser_offset_x_m(), 0.0, 0.0};
      res.laser_offset_x_m = reader.laser_offset_x_m();
      res.laser_offset_source = reader.laser_offset_source();
      loc = std::make_unique<core::Localizer>(opt.features, lp, opt.map);
      // The map frame starts at the first pose of the log, as the log's own poses do.
      loc->reset(res.known_poses && rec->kind == io::CarmenKind::kFlaser ? rec->pose : rec->odom);
      first_t = t;
      last_odo = rec->odom;
      char buf[256];
      std::snprintf(buf, sizeof buf, "started offline run over %s (laser offset x %.3f m from %s)",
                    opt.log.string().c_str(), res.laser_offset_x_m, res.laser_offset_source.c_str());
      note(t, buf);
      if (res.known_poses)
        note(t, "GMapping-corrected log (no raw odometry): mapping from the given poses, no localization");
    }
    // FLASER: odometry in the second triple; ROBOTLASER1: robot pose in the second triple.
    // The localizer gets the repaired odometry (odometry_repair.hpp); trajectory.csv keeps the log's.
    const Pose2 odo = rec->odom;
    Pose2 odo_used = opt.repair_odometry ? repair.at(rec->odom) : rec->odom;
    // The log's own odometry at the scan's stamp (interpolated from the ODOM lines around it) is
    // a sample too: the ODOM line before the scan may be older than the stamp minus the latency.
    odometry.push(rec->ipc_timestamp.ns, odo_used);
    const std::int64_t latency_ns = std::llround(latency.latency_s() * 1e9);
    if (latency_ns > 0 && !res.known_poses) {
      Pose2 delayed;
      if (odometry.lookup(rec->ipc_timestamp.ns - latency_ns, delayed) == core::OdomStatus::kOk) odo_used = delayed;
    }
    const std::uint64_t a0 = rt::total_allocations();
    const auto t0 = std::chrono::steady_clock::now();
    // Given poses: FLASER's first triple (CARMEN's corrected-pose slot); ROBOTLASER1's robot pose.
    const Pose2 given = rec->kind == io::CarmenKind::kFlaser ? rec->pose : rec->odom;
    const core::LocalizationResult r =
        res.known_poses ? loc->process_known_pose(rec->scan, given) : loc->process(rec->scan, odo_used);
    const auto t1 = std::chrono::steady_clock::now();
    allocations += rt::total_allocations() - a0;
    const core::GraphStep gs = graph.after_scan(*loc, r);
    if (gs.optimized && gs.correction_m > 0.05) {
      char buf[200];
      std::snprintf(buf, sizeof buf, "loop closed: the pose corrected by %.3f m and %.2f deg, %d features moved, graph chi2 %.1f -> %.1f",
                    gs.correction_m, gs.correction_rad * 180.0 / std::numbers::pi, gs.moved_features, gs.chi2_before, gs.chi2_after);
      note(t, buf);
    }
    if (learn_latency && !res.known_poses)
      latency.add(rec->ipc_timestamp.ns, r.T_map_base.th_rad, r.status == core::LocStatus::kLocalized, odometry);
    latency_us.push_back(std::chrono::duration<double, std::micro>(t1 - t0).count());

    distance_m += (odo.translation() - last_odo.translation()).norm();
    last_odo = odo;
    last_t = t;
    ++scans;

    io::TrajectoryRow row;
    row.set_time_text(rec->ipc_timestamp.text.data());
    row.t_s = t;
    row.est = r.T_map_base;
    row.odo = odo;
    row.matched = r.matched;
    row.quality = r.quality;
    rows.push_back(row);
    res.estimate.push_back({t, r.T_map_base});
    edit_of_scan.push_back(rec->kind == io::CarmenKind::kFlaser ? static_cast<int>(edits.size()) : -1);
    if (rec->kind == io::CarmenKind::kFlaser)
      edits.push_back({rec->line_offset, rec->pose_fields_begin, rec->pose_fields_end, r.T_map_base});

    if (r.status == core::LocStatus::kPredictionOnly) {
      ++res.prediction_only;
      ++fallback_run;
    } else {
      if (fallback_run >= 10) {
        char buf[128];
        std::snprintf(buf, sizeof buf, "back to localized after %d scans on odometry prediction only", fallback_run);
        note(t, buf);
      }
      fallback_run = 0;
    }
    if (fallback_run == 10) note(t, "10 consecutive scans with too few matches: prediction only");
    if (r.map_full && !map_full_noted) {
      map_full_noted = true;
      note(t, "map full: new features refused");
    }
    if (tty && scans % 200 == 0) {
      const double wall = seconds_since(loop0);
      const double pct = file_size > 0 ? 100.0 * static_cast<double>(reader.file_offset()) / file_size : 0.0;
      std::fprintf(stderr, "\r%s: %llu scans  %5.1f%%  %6.0fx real time  %d features   ",
                   opt.log.filename().c_str(), static_cast<unsigned long long>(scans), pct,
                   wall > 0 ? (last_t - first_t) / wall : 0.0, loc->map().size());
      std::fflush(stderr);
    }
    if (opt.max_scans > 0 && scans >= opt.max_scans) break;
  }
  // The trajectory as the pose graph places it at the end (loop closure moves past poses).
  if (gp.enabled) {
    for (std::size_t i = 0; i < rows.size() && i < graph.scan_count(); ++i) {
      const Pose2 T = graph.corrected_pose(i);
      rows[i].est = T;
      res.estimate[i].pose = T;
      if (edit_of_scan[i] >= 0) edits[static_cast<std::size_t>(edit_of_scan[i])].pose = T;
    }
  }
  const double loop_wall = seconds_since(loop0);
  const double loop_cpu = thread_cpu_s() - cpu0;
  if (tty) std::fputc('\n', stderr);
  res.issues = reader.issue_count();
  for (const auto& is : reader.issues()) note(last_t, "malformed line: " + is.to_string());
  if (reader.refused()) {  // events.log says so; no other output of a refused log
    note(last_t, "refused: " + reader.error());
    return fail(OfflineResult::Failure::kLog, reader.error());
  }
  if (scans == 0 || !loc) return fail(OfflineResult::Failure::kLog, opt.log.string() + ": no FLASER or ROBOTLASER1 lines");
  if (learn_latency && !res.known_poses) {
    char buf[160];
    std::snprintf(buf, sizeof buf, "laser latency learnt from %d localized scan pairs: %.2f s", latency.pairs(),
                  latency.latency_s());
    note(last_t, buf);
  }

  io::RunSummary& s = res.summary;
  s.mode = "offline";
  s.input = opt.log.string();
  s.scans = scans;
  s.distance_m = distance_m;
  s.duration_s = last_t - first_t;
  s.features = loc->map().size();
  s.srt_nodes = 0;
  s.latency_us = io::percentiles(latency_us);
  s.allocations_after_init = allocations;
  res.realtime_factor = loop_wall > 0 ? s.duration_s / loop_wall : 0.0;
  res.realtime_factor_cpu = loop_cpu > 0 ? s.duration_s / loop_cpu : 0.0;
  s.extra["known_poses"] = res.known_poses;
  s.extra["laser_offset_x_m"] = res.laser_offset_x_m;
  s.extra["laser_offset_source"] = res.laser_offset_source;
  s.extra["beam_angles"] =
      opt.carmen.angles == io::BeamAngleConvention::kCarmenStep ? "carmen_step" : "even_spread";
  s.extra["no_return_threshold_m"] = opt.carmen.no_return_threshold_m;
  s.extra["laser_latency_s"] = latency.latency_s();  // learnt (laser_latency_max_s > 0) or given
  s.extra["half_degree_interlace_s"] = opt.carmen.half_degree_interlace_s;
  s.extra["prediction_only_scans"] = res.prediction_only;
  s.extra["odometry_steps_reversed"] = repair.reversed_steps();
  res.odometry_steps_reversed = repair.reversed_steps();
  if (repair.reversed_steps() > 0) {
    char buf[200];
    std::snprintf(buf, sizeof buf,
                  "odometry repaired: %llu of %llu ODOM steps advanced while tv < 0 (reversing); their translation was reversed",
                  static_cast<unsigned long long>(repair.reversed_steps()),
                  static_cast<unsigned long long>(repair.odom_steps()));
    note(last_t, buf);
  }
  s.extra["malformed_lines"] = res.issues;
  s.extra["loop_edges"] = graph.loop_edges();
  s.extra["loop_optimizations"] = graph.optimizations();
  s.extra["map_refused"] = loc->map().refused();
  s.extra["realtime_factor"] = res.realtime_factor;
  s.extra["realtime_factor_cpu"] = res.realtime_factor_cpu;
  if (!opt.config_source.empty()) s.extra["config"] = opt.config_source;

  if (!opt.out_dir.empty()) {
    const std::vector<io::MapSpline> splines = io::export_map(loc->map());
    std::string err;
    bool ok = io::write_trajectory_csv(opt.out_dir / "trajectory.csv", rows, err) &&
              io::write_map_json(opt.out_dir / "map.json", splines, err) &&
              io::write_corrected_clf(opt.log, opt.out_dir / "corrected.clf", edits, err);
    if (ok) {
      io::SvgLayers layers;
      std::vector<Pose2> est_poses;
      est_poses.reserve(rows.size());
      for (const auto& row : rows) {
        layers.estimated_path.push_back(row.est.translation());
        // Odometry drawn from the same start as the estimate: its own frame is the map frame here.
        if (!res.known_poses) layers.odometry_path.push_back(row.odo.translation());
        est_poses.push_back(row.est);
      }
      layers.title = opt.log.filename().string() + (res.known_poses ? " (mapped from given poses)" : "");
      ok = io::write_map_svg(opt.out_dir / "map.svg", splines, layers, err) &&
           io::write_occupancy_map(opt.out_dir / "map", splines, est_poses, io::OccupancyParams{}, err);
    }
    if (!ok) return fail(OfflineResult::Failure::kOutput, err);
    s.wall_s = seconds_since(wall0);
    char buf[200];
    std::snprintf(buf, sizeof buf, "finished: %llu scans, %d features, %.0fx real time",
                  static_cast<unsigned long long>(scans), s.features, res.realtime_factor);
    note(last_t, buf);
    if (!io::write_summary_json(opt.out_dir / "summary.json", s, err)) return fail(OfflineResult::Failure::kOutput, err);
  } else {
    s.wall_s = seconds_since(wall0);
  }
  return true;
}

}  // namespace splam::host::eval
