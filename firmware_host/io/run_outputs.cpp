#include "firmware_host/io/run_outputs.hpp"

#include "firmware_host/svg/svg_writer.hpp"

#include <zlib.h>

#include <algorithm>
#include <cerrno>
#include <cmath>
#include <cstring>
#include <fstream>
#include <limits>
#include <numbers>

namespace splam::host::io {

namespace fs = std::filesystem;
using core::Pose2;
using core::Vec2;

namespace {

std::string open_error(const fs::path& p) { return "cannot write " + p.string() + ": " + std::strerror(errno); }

/// de Boor evaluation of a clamped spline at u (clamped to the valid range).
Vec2 de_boor(const MapSpline& s, double u) {
  const int p = s.degree;
  const int n = static_cast<int>(s.control_points.size());
  const auto& k = s.knots;
  u = std::clamp(u, k[static_cast<std::size_t>(p)], k[static_cast<std::size_t>(n)]);
  int span = p;
  while (span < n - 1 && u >= k[static_cast<std::size_t>(span + 1)]) ++span;
  Vec2 d[8];
  for (int j = 0; j <= p; ++j) d[j] = s.control_points[static_cast<std::size_t>(span - p + j)];
  for (int r = 1; r <= p; ++r) {
    for (int j = p; j >= r; --j) {
      const int i = span - p + j;
      const double den = k[static_cast<std::size_t>(i + p - r + 1)] - k[static_cast<std::size_t>(i)];
      const double a = den > 0.0 ? (u - k[static_cast<std::size_t>(i)]) / den : 0.0;
      d[j] = (1.0 - a) * d[j - 1] + a * d[j];
    }
  }
  return d[p];
}

bool spline_ok(const MapSpline& s) {
  const std::size_t n = s.control_points.size();
  return s.degree >= 1 && s.degree <= 7 && n >= static_cast<std::size_t>(s.degree) + 1 &&
         s.knots.size() == n + static_cast<std::size_t>(s.degree) + 1;
}

void fmt_pose(char* buf, std::size_t size, const Pose2& p) {
  std::snprintf(buf, size, "%.6f,%.6f,%.6f", p.x_m, p.y_m, core::wrap_angle(p.th_rad));
}

}  // namespace

std::vector<Vec2> sample_spline(const MapSpline& s, double step_m) {
  std::vector<Vec2> out;
  if ((s.is_line && s.control_points.size() >= 2) || !spline_ok(s)) return s.control_points;
  const double u0 = s.knots[static_cast<std::size_t>(s.degree)];
  const double u1 = s.knots[s.control_points.size()];
  double len = s.length_m;
  if (len <= 0.0) {
    for (std::size_t i = 1; i < s.control_points.size(); ++i) len += (s.control_points[i] - s.control_points[i - 1]).norm();
  }
  const int n = std::clamp(static_cast<int>(std::ceil(len / std::max(step_m, 1e-3))), 1, 4000);
  out.reserve(static_cast<std::size_t>(n) + 1);
  for (int i = 0; i <= n; ++i) out.push_back(de_boor(s, u0 + (u1 - u0) * i / n));
  return out;
}

void TrajectoryRow::set_time_text(const char* text) {
  std::size_t n = std::min(std::strlen(text), t_text.size() - 1);
  std::memcpy(t_text.data(), text, n);
  t_text[n] = '\0';
}

bool write_trajectory_header(std::FILE* f) {
  return std::fputs("t,est_x,est_y,est_th,odo_x,odo_y,odo_th,true_x,true_y,true_th,matched,quality\n", f) >= 0;
}

bool write_trajectory_row(std::FILE* f, const TrajectoryRow& r) {
  char est[96], odo[96], tru[96];
  fmt_pose(est, sizeof est, r.est);
  fmt_pose(odo, sizeof odo, r.odo);
  if (r.has_truth)
    fmt_pose(tru, sizeof tru, r.truth);
  else
    std::strcpy(tru, ",,");
  if (r.t_text[0] != '\0') return std::fprintf(f, "%s,%s,%s,%s,%d,%.4f\n", r.t_text.data(), est, odo, tru, r.matched, r.quality) > 0;
  return std::fprintf(f, "%.6f,%s,%s,%s,%d,%.4f\n", r.t_s, est, odo, tru, r.matched, r.quality) > 0;
}

bool write_trajectory_csv(const fs::path& path, const std::vector<TrajectoryRow>& rows, std::string& error) {
  std::FILE* f = std::fopen(path.c_str(), "w");
  if (f == nullptr) {
    error = open_error(path);
    return false;
  }
  write_trajectory_header(f);
  for (const TrajectoryRow& r : rows) write_trajectory_row(f, r);
  const bool ok = std::ferror(f) == 0;
  if (std::fclose(f) != 0 || !ok) {
    error = open_error(path);
    return false;
  }
  return true;
}

bool write_map_json(const fs::path& path, const std::vector<MapSpline>& splines, std::string& error) {
  nlohmann::json features = nlohmann::json::array();
  for (const MapSpline& s : splines) {
    nlohmann::json cps = nlohmann::json::array();
    for (const Vec2& c : s.control_points) cps.push_back({c.x(), c.y()});
    features.push_back({{"id", s.id},
                        {"kind", s.is_line ? "line" : "curve"},
                        {"degree", s.degree},
                        {"knots", s.knots},
                        {"control_points", cps},
                        {"length_m", s.length_m},
                        {"observations", s.observations}});
  }
  const nlohmann::json doc = {{"format", "splam-map/1"}, {"frame", "map"}, {"features", features}};
  std::ofstream f(path);
  if (!f) {
    error = open_error(path);
    return false;
  }
  f << doc.dump() << '\n';
  if (!f) {
    error = open_error(path);
    return false;
  }
  return true;
}

namespace {

struct Bounds {
  double x0 = std::numeric_limits<double>::infinity(), y0 = x0;
  double x1 = -std::numeric_limits<double>::infinity(), y1 = x1;
  void add(const Vec2& p) {
    if (!std::isfinite(p.x()) || !std::isfinite(p.y())) return;
    x0 = std::min(x0, p.x());
    y0 = std::min(y0, p.y());
    x1 = std::max(x1, p.x());
    y1 = std::max(y1, p.y());
  }
  bool empty() const { return !(x1 >= x0 && y1 >= y0); }
};

}  // namespace

bool write_map_svg(const fs::path& path, const std::vector<MapSpline>& splines, const SvgLayers& layers,
                   std::string& error) {
  std::vector<std::vector<Vec2>> curves;
  curves.reserve(splines.size());
  Bounds b;
  for (const MapSpline& s : splines) {
    curves.push_back(sample_spline(s, 0.05));
    for (const Vec2& p : curves.back()) b.add(p);
  }
  for (const auto* path_pts : {&layers.estimated_path, &layers.odometry_path, &layers.true_path})
    for (const Vec2& p : *path_pts) b.add(p);
  for (const auto& w : layers.world_walls)
    for (const Vec2& p : w) b.add(p);
  for (const auto& e : layers.srt_edges) {
    b.add(e[0]);
    b.add(e[1]);
  }
  if (b.empty()) b = Bounds{-1.0, -1.0, 1.0, 1.0};
  const double extent_m = std::max({b.x1 - b.x0, b.y1 - b.y0, 1.0});
  // Readable: the larger side about 1600 px (4 to 100 px per metre); strokes scale with the extent.
  const double px_per_m = std::clamp(1600.0 / extent_m, 4.0, 100.0);
  const double w = std::max(extent_m / 1200.0, 0.01);
  SvgWriter svg({b.x0, b.y0}, {b.x1, b.y1}, 1.0, px_per_m);
  const SvgStyle kWorld{"#bbbbbb", 3.0 * w, "none", 1.0, ""};
  const SvgStyle kSpline{"black", 1.6 * w, "none", 1.0, ""};
  const SvgStyle kOdo{"#e07020", 1.0 * w, "none", 1.0, std::to_string(6 * w) + " " + std::to_string(4 * w)};
  const SvgStyle kTrue{"#20a040", 1.4 * w, "none", 1.0, ""};
  const SvgStyle kEst{"#2050d0", 1.2 * w, "none", 1.0, ""};
  const SvgStyle kSrt{"#b070c0", 0.7 * w, "none", 1.0, ""};
  // Paths thinned to about a pixel per vertex: files stay small over long logs.
  auto thinned = [&](const std::vector<Vec2>& pts) {
    std::vector<Vec2> out;
    const double step = 1.0 / px_per_m;
    for (std::size_t i = 0; i < pts.size(); ++i)
      if (out.empty() || i + 1 == pts.size() || (pts[i] - out.back()).norm() >= step) out.push_back(pts[i]);
    return out;
  };
  svg.begin_group("world");
  for (const auto& wall : layers.world_walls) svg.polyline(wall, kWorld);
  svg.end_group();
  svg.begin_group("srt");
  for (const auto& e : layers.srt_edges) svg.line(e[0], e[1], kSrt);
  svg.end_group();
  svg.begin_group("splines");
  for (const auto& c : curves) svg.polyline(c, kSpline);
  svg.end_group();
  svg.begin_group("odometry");
  if (layers.odometry_path.size() >= 2) svg.polyline(thinned(layers.odometry_path), kOdo);
  svg.end_group();
  svg.begin_group("truth");
  if (layers.true_path.size() >= 2) svg.polyline(thinned(layers.true_path), kTrue);
  svg.end_group();
  svg.begin_group("estimate");
  if (layers.estimated_path.size() >= 2) svg.polyline(thinned(layers.estimated_path), kEst);
  svg.end_group();
  if (!curves.empty()) svg.legend("map splines", kSpline);
  if (!layers.estimated_path.empty()) svg.legend("estimated path", kEst);
  if (!layers.odometry_path.empty()) svg.legend("odometry path", kOdo);
  if (!layers.true_path.empty()) svg.legend("true path", kTrue);
  if (!layers.world_walls.empty()) svg.legend("true walls", kWorld);
  if (!layers.srt_edges.empty()) svg.legend("SRT tree", kSrt);
  svg.scale_bar();
  if (!layers.title.empty()) svg.title(layers.title);
  try {
    svg.save(path);
  } catch (const std::exception& e) {
    error = e.what();
    return false;
  }
  return true;
}

bool write_occupancy_map(const fs::path& stem, const std::vector<MapSpline>& splines, const std::vector<Pose2>& path,
                         const OccupancyParams& params, std::string& error) {
  std::vector<std::vector<Vec2>> curves;
  Bounds b;
  for (const MapSpline& s : splines) {
    curves.push_back(sample_spline(s, params.resolution_m * 0.5));
    for (const Vec2& p : curves.back()) b.add(p);
  }
  for (const Pose2& p : path) b.add(p.translation());
  if (b.empty()) b = Bounds{-1.0, -1.0, 1.0, 1.0};
  b.x0 -= params.margin_m;
  b.y0 -= params.margin_m;
  b.x1 += params.margin_m;
  b.y1 += params.margin_m;
  double res = params.resolution_m;
  while ((b.x1 - b.x0) / res * (b.y1 - b.y0) / res > params.max_cells) res *= 2.0;
  const int w = std::max(1, static_cast<int>(std::ceil((b.x1 - b.x0) / res)));
  const int h = std::max(1, static_cast<int>(std::ceil((b.y1 - b.y0) / res)));
  constexpr std::uint8_t kUnknown = 205, kFree = 254, kOccupied = 0;
  std::vector<std::uint8_t> grid(static_cast<std::size_t>(w) * static_cast<std::size_t>(h), kUnknown);
  // Row 0 of the image is the top (largest y); origin is the lower-left corner.
  auto cell = [&](double x, double y, int& cx, int& cy) {
    cx = static_cast<int>(std::floor((x - b.x0) / res));
    cy = static_cast<int>(std::floor((y - b.y0) / res));
    return cx >= 0 && cy >= 0 && cx < w && cy < h;
  };
  auto at = [&](int cx, int cy) -> std::uint8_t& {
    return grid[static_cast<std::size_t>(h - 1 - cy) * static_cast<std::size_t>(w) + static_cast<std::size_t>(cx)];
  };
  for (const auto& c : curves) {
    for (std::size_t i = 0; i + 1 < c.size() || i == 0; ++i) {
      const Vec2 a = c[i], e = i + 1 < c.size() ? c[i + 1] : c[i];
      const int steps = std::max(1, static_cast<int>(std::ceil((e - a).norm() / (res * 0.5))));
      for (int k = 0; k <= steps; ++k) {
        const Vec2 p = a + (e - a) * (static_cast<double>(k) / steps);
        int cx, cy;
        if (cell(p.x(), p.y(), cx, cy)) at(cx, cy) = kOccupied;
      }
      if (c.size() < 2) break;
    }
  }
  // Free space: rays from path poses (every path_step_m or 10 deg) to the first occupied cell.
  const Pose2* last = nullptr;
  for (const Pose2& p : path) {
    if (last != nullptr && (p.translation() - last->translation()).norm() < params.path_step_m &&
        std::abs(core::wrap_angle(p.th_rad - last->th_rad)) < 10.0 * std::numbers::pi / 180.0)
      continue;
    last = &p;
    for (int r = 0; r < params.rays; ++r) {
      const double a = 2.0 * std::numbers::pi * r / params.rays;
      const double dx = std::cos(a) * res * 0.5, dy = std::sin(a) * res * 0.5;
      const int steps = static_cast<int>(params.free_ray_range_m / (res * 0.5));
      double x = p.x_m, y = p.y_m;
      for (int k = 0; k < steps; ++k, x += dx, y += dy) {
        int cx, cy;
        if (!cell(x, y, cx, cy)) break;
        std::uint8_t& v = at(cx, cy);
        if (v == kOccupied) break;
        v = kFree;
      }
    }
  }
  const fs::path pgm = fs::path(stem).replace_extension(".pgm");
  const fs::path yaml = fs::path(stem).replace_extension(".yaml");
  std::FILE* f = std::fopen(pgm.c_str(), "wb");
  if (f == nullptr) {
    error = open_error(pgm);
    return false;
  }
  std::fprintf(f, "P5\n# splamd occupancy grid, %.3f m/cell\n%d %d\n255\n", res, w, h);
  std::fwrite(grid.data(), 1, grid.size(), f);
  if (std::fclose(f) != 0) {
    error = open_error(pgm);
    return false;
  }
  f = std::fopen(yaml.c_str(), "w");
  if (f == nullptr) {
    error = open_error(yaml);
    return false;
  }
  std::fprintf(f,
               "image: %s\nmode: trinary\nresolution: %.6f\norigin: [%.6f, %.6f, 0.0]\nnegate: 0\n"
               "occupied_thresh: 0.65\nfree_thresh: 0.196\n",
               pgm.filename().c_str(), res, b.x0, b.y0);
  if (std::fclose(f) != 0) {
    error = open_error(yaml);
    return false;
  }
  return true;
}

Percentiles percentiles(std::vector<double>& v) {
  Percentiles p;
  if (v.empty()) return p;
  std::sort(v.begin(), v.end());
  auto rank = [&](double q) {
    const std::size_t i = static_cast<std::size_t>(std::ceil(q * static_cast<double>(v.size())));
    return v[std::clamp<std::size_t>(i, 1, v.size()) - 1];
  };
  p.p50 = rank(0.50);
  p.p99 = rank(0.99);
  p.max = v.back();
  return p;
}

void set_no_kidnaps(nlohmann::json& extra) {
  extra["kidnaps"] = 0;
  extra["relocalized"] = 0;
  extra["relocalization_s"] = nlohmann::json::array();
  extra["kidnaps_detected"] = 0;
  extra["kidnap_detection_s"] = nlohmann::json::array();
  extra["false_kidnap_detections"] = 0;
}

nlohmann::json percentiles_json(const Percentiles& p) { return {{"p50", p.p50}, {"p99", p.p99}, {"max", p.max}}; }

nlohmann::json summary_json(const RunSummary& s) {
  nlohmann::json j = s.extra.is_object() ? s.extra : nlohmann::json::object();
  j["mode"] = s.mode;
  j["input"] = s.input;
  j["scans"] = s.scans;
  j["distance_m"] = s.distance_m;
  j["duration_s"] = s.duration_s;
  j["wall_s"] = s.wall_s;
  j["features"] = s.features;
  j["srt_nodes"] = s.srt_nodes;
  j["latency_us"] = percentiles_json(s.latency_us);
  j["allocations_after_init"] = s.allocations_after_init;
  return j;
}

bool write_summary_json(const fs::path& path, const RunSummary& s, std::string& error) {
  std::ofstream f(path);
  if (!f) {
    error = open_error(path);
    return false;
  }
  f << summary_json(s).dump(2) << '\n';
  if (!f) {
    error = open_error(path);
    return false;
  }
  return true;
}

EventLog::~EventLog() { close(); }

bool EventLog::open(const fs::path& path, std::string& error) {
  close();
  f_ = std::fopen(path.c_str(), "w");
  if (f_ == nullptr) {
    error = open_error(path);
    return false;
  }
  return true;
}

void EventLog::event(double t_s, const std::string& text) {
  ++count_;
  if (f_ == nullptr) return;
  std::fprintf(f_, "%.6f %s\n", t_s, text.c_str());
  std::fflush(f_);
}

void EventLog::close() {
  if (f_ != nullptr) std::fclose(f_);
  f_ = nullptr;
}

bool write_corrected_clf(const fs::path& input, const fs::path& output, const std::vector<ClfPoseEdit>& edits,
                         std::string& error) {
  gzFile in = gzopen(input.c_str(), "rb");
  if (in == nullptr) {
    error = "cannot open " + input.string() + ": " + std::strerror(errno);
    return false;
  }
  std::FILE* out = std::fopen(output.c_str(), "wb");
  if (out == nullptr) {
    error = open_error(output);
    gzclose(in);
    return false;
  }
  std::vector<char> buf(1 << 18);
  std::uint64_t pos = 0;      // stream offset of buf[0]
  std::size_t have = 0, at = 0;
  bool eof = false;
  auto fill = [&]() {
    if (at < have || eof) return at < have;
    pos += have;
    at = 0;
    const int n = gzread(in, buf.data(), static_cast<unsigned>(buf.size()));
    have = n > 0 ? static_cast<std::size_t>(n) : 0;
    eof = n <= 0;
    return have > 0;
  };
  // Copies (or skips) bytes up to stream offset `to`.
  auto advance = [&](std::uint64_t to, bool copy) {
    while (pos + at < to && fill()) {
      const std::size_t n = static_cast<std::size_t>(std::min<std::uint64_t>(have - at, to - (pos + at)));
      if (copy) std::fwrite(buf.data() + at, 1, n, out);
      at += n;
    }
    return pos + at == to;
  };
  bool ok = true;
  std::uint64_t last_end = 0;
  char text[160];
  for (const ClfPoseEdit& e : edits) {
    const std::uint64_t b = e.line_offset + e.pose_fields_begin, end = e.line_offset + e.pose_fields_end;
    if (b < last_end || end < b) {
      error = "corrected.clf: pose edits out of order or overlapping at offset " + std::to_string(b);
      ok = false;
      break;
    }
    if (!advance(b, true) || !advance(end, false)) {
      error = input.string() + ": ended before offset " + std::to_string(end) + " (log changed?)";
      ok = false;
      break;
    }
    const double th = core::wrap_angle(e.pose.th_rad);
    const int n = std::snprintf(text, sizeof text, "%.6f %.6f %.6f %.6f %.6f %.6f", e.pose.x_m, e.pose.y_m, th,
                                e.pose.x_m, e.pose.y_m, th);
    std::fwrite(text, 1, static_cast<std::size_t>(n), out);
    last_end = end;
  }
  if (ok) advance(std::numeric_limits<std::uint64_t>::max(), true);
  int zerr = 0;
  gzerror(in, &zerr);
  if (ok && zerr != Z_OK && zerr != Z_STREAM_END) {
    error = input.string() + ": read error";
    ok = false;
  }
  gzclose(in);
  if (std::fclose(out) != 0 && ok) {
    error = open_error(output);
    ok = false;
  }
  return ok;
}

}  // namespace splam::host::io
