#include "hil_mocks/world/tour.hpp"

#include <algorithm>
#include <cstdint>
#include <cmath>
#include <fstream>
#include <limits>
#include <sstream>

#include <nlohmann/json.hpp>

namespace splam::hil {

using core::Vec2;

double Tour::length_m() const {
  double L = 0.0;
  for (std::size_t k = 1; k < waypoints.size(); ++k) L += (waypoints[k] - waypoints[k - 1]).norm();
  return L;
}

Vec2 Tour::point_at(double s) const {
  if (waypoints.empty()) return {0.0, 0.0};
  for (std::size_t k = 1; k < waypoints.size(); ++k) {
    const double len = (waypoints[k] - waypoints[k - 1]).norm();
    if (s <= len) return waypoints[k - 1] + (len > 0 ? std::max(0.0, s) / len : 0.0) * (waypoints[k] - waypoints[k - 1]);
    s -= len;
  }
  return waypoints.back();
}

double Tour::heading_at(double s) const {
  for (std::size_t k = 1; k < waypoints.size(); ++k) {
    const Vec2 d = waypoints[k] - waypoints[k - 1];
    const double len = d.norm();
    if (len > 0 && (s <= len || k + 1 == waypoints.size())) return std::atan2(d.y(), d.x());
    s -= len;
  }
  return 0.0;
}

double Tour::min_clearance_m(const World& world, double step_m, int* worst_leg) const {
  double best = std::numeric_limits<double>::infinity();
  for (std::size_t k = 1; k < waypoints.size(); ++k) {
    const Vec2 a = waypoints[k - 1], b = waypoints[k];
    const int n = std::max(1, static_cast<int>(std::ceil((b - a).norm() / step_m)));
    for (int i = 0; i <= n; ++i) {
      const double c = world.clearance_m(a + (b - a) * (static_cast<double>(i) / n));
      if (c < best) {
        best = c;
        if (worst_leg) *worst_leg = static_cast<int>(k - 1);
      }
    }
  }
  return best;
}

double fraction_within(const FreeSpace& fs, const Tour& tour, double dist_m) {
  if (fs.reachable_count() == 0) return 0.0;
  std::vector<std::uint8_t> near(static_cast<std::size_t>(fs.nx()) * fs.ny(), 0);
  std::size_t count = 0;
  for (std::size_t k = 1; k < tour.waypoints.size(); ++k) {
    const Vec2 a = tour.waypoints[k - 1], b = tour.waypoints[k], ab = b - a;
    const Vec2 lo = a.cwiseMin(b).array() - dist_m, hi = a.cwiseMax(b).array() + dist_m;
    for (int j = FreeSpace::cell_of(lo.y()); j <= FreeSpace::cell_of(hi.y()); ++j)
      for (int i = FreeSpace::cell_of(lo.x()); i <= FreeSpace::cell_of(hi.x()); ++i) {
        const std::ptrdiff_t d = fs.dense_index(i, j);
        if (d < 0 || near[d] || !fs.reachable_dense(static_cast<std::size_t>(d))) continue;
        const Vec2 p = FreeSpace::cell_center(i, j);
        const double len2 = ab.squaredNorm();
        const double t = len2 > 0 ? std::clamp((p - a).dot(ab) / len2, 0.0, 1.0) : 0.0;
        if ((a + t * ab - p).norm() <= dist_m) {
          near[d] = 1;
          ++count;
        }
      }
  }
  return static_cast<double>(count) / fs.reachable_count();
}

Tour load_tour_string(std::string_view text, const std::string& file) {
  auto fail = [&](const std::string& what) -> void { throw WorldError(file + ": " + what); };
  nlohmann::json j;
  try {
    j = nlohmann::json::parse(text);
  } catch (const nlohmann::json::parse_error& e) {
    fail(std::string("not valid JSON: ") + e.what());
  }
  if (!j.is_object()) fail("the top level must be a JSON object");
  for (auto it = j.begin(); it != j.end(); ++it)
    if (it.key() != "world" && it.key() != "waypoints" && it.key() != "notes") fail("unknown key \"" + it.key() + "\"");
  if (!j.contains("world") || !j["world"].is_string()) fail("\"world\" must be a string (a world's name)");
  if (!j.contains("waypoints") || !j["waypoints"].is_array()) fail("\"waypoints\" must be an array of [x, y]");
  Tour t;
  t.world = j["world"].get<std::string>();
  const auto& w = j["waypoints"];
  for (std::size_t k = 0; k < w.size(); ++k) {
    if (!w[k].is_array() || w[k].size() != 2 || !w[k][0].is_number() || !w[k][1].is_number())
      fail("waypoints[" + std::to_string(k) + "] must be a point [x, y] of two numbers");
    t.waypoints.emplace_back(w[k][0].get<double>(), w[k][1].get<double>());
  }
  if (t.waypoints.size() < 2) fail("a tour needs at least 2 waypoints");
  return t;
}

Tour load_tour_file(const std::filesystem::path& path) {
  std::ifstream in(path);
  if (!in) throw WorldError(path.string() + ": cannot open the tour file");
  std::stringstream ss;
  ss << in.rdbuf();
  return load_tour_string(ss.str(), path.string());
}

}  // namespace splam::hil
