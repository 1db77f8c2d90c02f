#include "hil_mocks/sim/frontier_explorer.hpp"

#include <algorithm>
#include <cmath>
#include <functional>
#include <limits>
#include <numbers>
#include <queue>
#include <stdexcept>
#include <utility>

namespace splam::hil::sim {

using core::Pose2;
using core::Vec2;

FrontierExplorer::FrontierExplorer(const Box2& bounds, const FrontierExplorerParams& params) : p_(params) {
  if (!(p_.cell_m > 0.0) || !std::isfinite(p_.cell_m))
    throw std::invalid_argument("FrontierExplorer: cell_m must be > 0");
  const int i0 = static_cast<int>(std::floor(bounds.min.x() / p_.cell_m));
  const int j0 = static_cast<int>(std::floor(bounds.min.y() / p_.cell_m));
  const int i1 = static_cast<int>(std::floor(bounds.max.x() / p_.cell_m));
  const int j1 = static_cast<int>(std::floor(bounds.max.y() / p_.cell_m));
  if (i1 < i0 || j1 < j0) throw std::invalid_argument("FrontierExplorer: empty bounds");
  origin_m_ = {i0 * p_.cell_m, j0 * p_.cell_m};
  nx_ = i1 - i0 + 1;
  ny_ = j1 - j0 + 1;
  const std::size_t n = static_cast<std::size_t>(nx_) * static_cast<std::size_t>(ny_);
  log_odds_.assign(n, 0.0f);
  stamp_.assign(n, 0);
  unknown_count_ = n;

  inflate_m_ = p_.robot_radius_m + p_.margin_m;
  // Only "below the inflation radius" matters; the cap keeps the stencil small.
  clearance_cap_m_ = std::max(inflate_m_, p_.near_clearance_m) + p_.cell_m;
  clearance_m_.assign(n, static_cast<float>(clearance_cap_m_));
  const int r = static_cast<int>(std::ceil(clearance_cap_m_ / p_.cell_m));
  for (int dj = -r; dj <= r; ++dj)
    for (int di = -r; di <= r; ++di) {
      const double d = std::hypot(di, dj) * p_.cell_m;
      if (d < clearance_cap_m_) stencil_.push_back({di, dj, static_cast<float>(d)});
    }
  min_frontier_cells_ = std::max(1, static_cast<int>(std::ceil(p_.min_frontier_m / p_.cell_m - 1e-9)));
}

bool FrontierExplorer::cell_of(const Vec2& p, int& ix, int& iy) const {
  ix = static_cast<int>(std::floor((p.x() - origin_m_.x()) / p_.cell_m));
  iy = static_cast<int>(std::floor((p.y() - origin_m_.y()) / p_.cell_m));
  return ix >= 0 && iy >= 0 && ix < nx_ && iy < ny_;
}

Vec2 FrontierExplorer::cell_center(int ix, int iy) const {
  return {origin_m_.x() + (ix + 0.5) * p_.cell_m, origin_m_.y() + (iy + 0.5) * p_.cell_m};
}

Vec2 FrontierExplorer::center(std::size_t k) const {
  return cell_center(col(k), row(k));
}

FrontierExplorer::Cell FrontierExplorer::state(std::size_t k) const {
  if (stamp_[k] == 0) return Cell::kUnknown;
  return log_odds_[k] > p_.occupied_log_odds ? Cell::kOccupied : Cell::kFree;
}

FrontierExplorer::Cell FrontierExplorer::cell(int ix, int iy) const {
  if (ix < 0 || iy < 0 || ix >= nx_ || iy >= ny_) return Cell::kUnknown;
  return state(index(ix, iy));
}

FrontierExplorer::Cell FrontierExplorer::cell_at(const Vec2& p) const {
  int ix = 0, iy = 0;
  return cell_of(p, ix, iy) ? cell(ix, iy) : Cell::kUnknown;
}

float FrontierExplorer::log_odds(int ix, int iy) const {
  if (ix < 0 || iy < 0 || ix >= nx_ || iy >= ny_) return 0.0f;
  return log_odds_[index(ix, iy)];
}

double FrontierExplorer::clearance_m(int ix, int iy) const {
  if (ix < 0 || iy < 0 || ix >= nx_ || iy >= ny_) return 0.0;
  return clearance_m_[index(ix, iy)];
}

// Grid traversal (Amanatides & Woo): calls fn(ix, iy) for every cell the segment a-b crosses, in
// order from a's cell to b's, until fn returns false. Indices may lie outside the grid.
template <class Fn>
void FrontierExplorer::walk_cells(const Vec2& a, const Vec2& b, Fn&& fn) const {
  const double ax = (a.x() - origin_m_.x()) / p_.cell_m, ay = (a.y() - origin_m_.y()) / p_.cell_m;
  const double bx = (b.x() - origin_m_.x()) / p_.cell_m, by = (b.y() - origin_m_.y()) / p_.cell_m;
  int ix = static_cast<int>(std::floor(ax)), iy = static_cast<int>(std::floor(ay));
  const int ex = static_cast<int>(std::floor(bx)), ey = static_cast<int>(std::floor(by));
  const double dx = bx - ax, dy = by - ay;
  const int sx = dx > 0.0 ? 1 : -1, sy = dy > 0.0 ? 1 : -1;
  constexpr double kInf = std::numeric_limits<double>::infinity();
  const double tdx = dx != 0.0 ? 1.0 / std::abs(dx) : kInf, tdy = dy != 0.0 ? 1.0 / std::abs(dy) : kInf;
  double tx = dx > 0.0 ? (ix + 1 - ax) * tdx : dx < 0.0 ? (ax - ix) * tdx : kInf;
  double ty = dy > 0.0 ? (iy + 1 - ay) * tdy : dy < 0.0 ? (ay - iy) * tdy : kInf;
  const int steps = std::abs(ex - ix) + std::abs(ey - iy);
  for (int s = 0;; ++s) {
    if (!fn(ix, iy)) return;
    if (s == steps) return;
    // Once an axis has reached b's cell, only the other one moves (no overshoot on rounding).
    const bool step_x = iy == ey || (ix != ex && tx < ty);
    if (step_x) {
      tx += tdx;
      ix += sx;
    } else {
      ty += tdy;
      iy += sy;
    }
  }
}

void FrontierExplorer::stamp_clearance(std::size_t k) {
  const int ix = col(k), iy = row(k);
  for (const StencilCell& s : stencil_) {
    const int x = ix + s.di, y = iy + s.dj;
    if (x < 0 || y < 0 || x >= nx_ || y >= ny_) continue;
    float& c = clearance_m_[index(x, y)];
    c = std::min(c, s.distance_m);
  }
}

void FrontierExplorer::rebuild_clearance() {
  std::fill(clearance_m_.begin(), clearance_m_.end(), static_cast<float>(clearance_cap_m_));
  for (std::size_t k = 0; k < clearance_m_.size(); ++k)
    if (state(k) == Cell::kOccupied) stamp_clearance(k);
  clearance_stale_ = false;
}

void FrontierExplorer::update_cell(std::size_t k, float delta) {
  const Cell before = state(k);
  log_odds_[k] = std::clamp(log_odds_[k] + delta, p_.min_log_odds, p_.max_log_odds);
  stamp_[k] = scan_id_;
  const Cell after = state(k);
  if (after == before) return;
  auto count = [this](Cell c) -> std::size_t& {
    return c == Cell::kFree ? free_count_ : c == Cell::kOccupied ? occupied_count_ : unknown_count_;
  };
  --count(before);
  ++count(after);
  // New obstacles only lower the clearance (cheap); a vanished one needs the field rebuilt.
  if (after == Cell::kOccupied)
    stamp_clearance(k);
  else if (before == Cell::kOccupied)
    clearance_stale_ = true;
}

void FrontierExplorer::integrate(const core::LaserScan& scan, const Pose2& T_map_laser) {
  if (++scan_id_ == 0) scan_id_ = 1;  // 0 means never observed
  const Vec2 origin = T_map_laser.translation();
  const std::size_t beams = std::min<std::size_t>(scan.beam_count, core::kMaxBeams);
  auto direction = [&](std::size_t i) {
    const double a = T_map_laser.th_rad + scan.geometry.angle(i);
    return Vec2{std::cos(a), std::sin(a)};
  };
  auto range_ok = [&](std::size_t i) {
    const double r = scan.range_m[i];
    return scan.valid(i) && std::isfinite(r) && r > 0.0;
  };
  // Hits first, and each cell once per scan: a cell some beam ends in is not cleared by another
  // beam of the same scan passing by (thin walls would otherwise fade at grazing incidence).
  for (std::size_t i = 0; i < beams; ++i) {
    if (!range_ok(i)) continue;
    int ix = 0, iy = 0;
    if (!cell_of(origin + static_cast<double>(scan.range_m[i]) * direction(i), ix, iy)) continue;
    const std::size_t k = index(ix, iy);
    if (stamp_[k] != scan_id_) update_cell(k, p_.hit_log_odds);
  }
  for (std::size_t i = 0; i < beams; ++i) {
    double free_m = 0.0;
    if (range_ok(i))
      free_m = scan.range_m[i] - p_.hit_free_stop_m;
    else if (scan.code[i] == core::kBeamNoReturn)
      free_m = p_.free_range_m;
    if (free_m <= 0.0) continue;
    walk_cells(origin, origin + free_m * direction(i), [&](int ix, int iy) {
      if (ix < 0 || iy < 0 || ix >= nx_ || iy >= ny_) return false;
      const std::size_t k = index(ix, iy);
      if (stamp_[k] != scan_id_) update_cell(k, p_.miss_log_odds);
      return true;
    });
  }
  if (clearance_stale_) rebuild_clearance();
}

bool FrontierExplorer::is_frontier(std::size_t k) const {
  if (state(k) != Cell::kFree) return false;
  const int ix = col(k), iy = row(k);
  // Outside the grid is not unknown: nothing can be explored there.
  return (ix > 0 && state(k - 1) == Cell::kUnknown) || (ix + 1 < nx_ && state(k + 1) == Cell::kUnknown) ||
         (iy > 0 && state(k - nx_) == Cell::kUnknown) || (iy + 1 < ny_ && state(k + nx_) == Cell::kUnknown);
}

void FrontierExplorer::label_frontiers(std::vector<int>& label, std::vector<int>& cluster_size) const {
  label.assign(log_odds_.size(), -1);
  cluster_size.clear();
  std::vector<std::size_t> queue;
  for (std::size_t seed = 0; seed < label.size(); ++seed) {
    if (label[seed] >= 0 || !is_frontier(seed)) continue;
    const int id = static_cast<int>(cluster_size.size());
    queue.assign(1, seed);
    label[seed] = id;
    // Breadth first over 8-connected frontier cells, in a fixed neighbour order.
    for (std::size_t head = 0; head < queue.size(); ++head) {
      const std::size_t k = queue[head];
      const int ix = col(k), iy = row(k);
      for (int dy = -1; dy <= 1; ++dy)
        for (int dx = -1; dx <= 1; ++dx) {
          const int x = ix + dx, y = iy + dy;
          if ((dx == 0 && dy == 0) || x < 0 || y < 0 || x >= nx_ || y >= ny_) continue;
          const std::size_t nk = index(x, y);
          if (label[nk] >= 0 || !is_frontier(nk)) continue;
          label[nk] = id;
          queue.push_back(nk);
        }
    }
    cluster_size.push_back(static_cast<int>(queue.size()));
  }
}

std::vector<FrontierExplorer::Frontier> FrontierExplorer::frontiers() const {
  std::vector<int> label, size;
  label_frontiers(label, size);
  std::vector<int> slot(size.size(), -1);
  std::vector<Frontier> out;
  for (std::size_t k = 0; k < label.size(); ++k) {
    const int c = label[k];
    if (c < 0 || size[c] < min_frontier_cells_) continue;
    if (slot[c] < 0) {
      slot[c] = static_cast<int>(out.size());
      out.emplace_back();
    }
    out[slot[c]].cells_m.push_back(center(k));
  }
  for (Frontier& f : out) {
    Vec2 sum = Vec2::Zero();
    for (const Vec2& p : f.cells_m) sum += p;
    f.centroid_m = sum / static_cast<double>(f.cells_m.size());
    f.length_m = static_cast<double>(f.cells_m.size()) * p_.cell_m;
  }
  return out;
}

bool FrontierExplorer::traversable(std::size_t k, const Vec2& robot_m, double min_clearance_m) const {
  const Cell c = state(k);
  if (c == Cell::kOccupied) return false;
  const bool near = (center(k) - robot_m).squaredNorm() <= p_.near_robot_m * p_.near_robot_m;
  if (c == Cell::kUnknown && !near) return false;
  return clearance_m_[k] >= (near ? std::min(p_.near_clearance_m, min_clearance_m) : min_clearance_m);
}

bool FrontierExplorer::segment_clear(const Vec2& a, const Vec2& b, const Vec2& robot_m, double min_clearance_m) const {
  int rx = 0, ry = 0;
  const bool robot_in = cell_of(robot_m, rx, ry);
  bool clear = true;
  walk_cells(a, b, [&](int ix, int iy) {
    if (ix < 0 || iy < 0 || ix >= nx_ || iy >= ny_) return clear = false;
    if (robot_in && ix == rx && iy == ry) return true;  // it stands there already
    return clear = traversable(index(ix, iy), robot_m, min_clearance_m);
  });
  return clear;
}

bool FrontierExplorer::path_clear(const std::vector<Vec2>& path) const {
  if (path.empty()) return false;
  for (std::size_t i = 0; i + 1 < path.size(); ++i)
    if (!segment_clear(path[i], path[i + 1], path.front(), inflate_m_ - p_.recheck_slack_m)) return false;
  return true;
}

bool FrontierExplorer::is_blacklisted(const Vec2& p) const {
  const double r2 = p_.blacklist_radius_m * p_.blacklist_radius_m;
  for (const TargetRecord& t : targets_)
    if (t.attempts >= p_.max_attempts && (t.point_m - p).squaredNorm() < r2) return true;
  return false;
}

std::vector<Vec2> FrontierExplorer::blacklisted() const {
  std::vector<Vec2> out;
  for (const TargetRecord& t : targets_)
    if (t.attempts >= p_.max_attempts) out.push_back(t.point_m);
  return out;
}

bool FrontierExplorer::next_path(const Pose2& T_map_base, std::vector<Vec2>& path) {
  path.clear();
  const Vec2 robot = T_map_base.translation();
  int sx = 0, sy = 0;
  if (!cell_of(robot, sx, sy)) return false;
  const std::size_t start = index(sx, sy);
  label_frontiers(label_, cluster_size_);
  auto is_goal = [&](std::size_t k) {
    const int c = label_[k];
    return c >= 0 && cluster_size_[c] >= min_frontier_cells_ && !is_blacklisted(center(k));
  };

  // Dijkstra from the robot's cell, 8-connected, no corner cutting; the first goal popped is the
  // nearest by path. Ties pop by cell index, so the answer is deterministic.
  const std::size_t n = log_odds_.size();
  constexpr double kInf = std::numeric_limits<double>::infinity();
  cost_m_.assign(n, kInf);
  parent_.assign(n, -1);
  using Entry = std::pair<double, std::size_t>;
  std::priority_queue<Entry, std::vector<Entry>, std::greater<Entry>> open;
  cost_m_[start] = 0.0;
  open.push({0.0, start});
  const double diagonal_m = p_.cell_m * std::numbers::sqrt2;
  std::ptrdiff_t goal = -1, near_goal = -1;
  while (!open.empty()) {
    const auto [cost, k] = open.top();
    open.pop();
    if (cost > cost_m_[k]) continue;
    if (is_goal(k)) {
      if (cost >= p_.min_goal_m) {
        goal = static_cast<std::ptrdiff_t>(k);
        break;
      }
      if (near_goal < 0) near_goal = static_cast<std::ptrdiff_t>(k);
    }
    const int ix = col(k), iy = row(k);
    auto open_at = [&](int x, int y) {
      return x >= 0 && y >= 0 && x < nx_ && y < ny_ && traversable(index(x, y), robot, inflate_m_);
    };
    for (int dy = -1; dy <= 1; ++dy)
      for (int dx = -1; dx <= 1; ++dx) {
        if (dx == 0 && dy == 0) continue;
        if (!open_at(ix + dx, iy + dy)) continue;
        if (dx != 0 && dy != 0 && (!open_at(ix + dx, iy) || !open_at(ix, iy + dy))) continue;
        const std::size_t nk = index(ix + dx, iy + dy);
        const double c = cost + (dx != 0 && dy != 0 ? diagonal_m : p_.cell_m);
        if (c < cost_m_[nk]) {
          cost_m_[nk] = c;
          parent_[nk] = static_cast<int>(k);
          open.push({c, nk});
        }
      }
  }
  if (goal < 0) goal = near_goal;
  if (goal < 0) {
    target_.reset();
    return false;
  }

  // The cell chain back to the robot, then greedy line-of-sight pruning on the same grid.
  std::vector<Vec2> chain;
  for (std::ptrdiff_t k = goal; k >= 0 && static_cast<std::size_t>(k) != start; k = parent_[k])
    chain.push_back(center(static_cast<std::size_t>(k)));
  if (chain.empty()) chain.push_back(center(start));
  chain.push_back(robot);
  std::reverse(chain.begin(), chain.end());
  path.push_back(robot);
  for (std::size_t i = 0; i + 1 < chain.size();) {
    std::size_t j = i + 1;  // neighbours on the chain are always joined
    while (j + 1 < chain.size() && segment_clear(chain[i], chain[j + 1], robot, inflate_m_)) ++j;
    path.push_back(chain[j]);
    i = j;
  }

  const Vec2 g = center(static_cast<std::size_t>(goal));
  target_ = g;
  const double r2 = p_.blacklist_radius_m * p_.blacklist_radius_m;
  auto same = std::find_if(targets_.begin(), targets_.end(),
                           [&](const TargetRecord& t) { return (t.point_m - g).squaredNorm() < r2; });
  if (same != targets_.end())
    ++same->attempts;
  else
    targets_.push_back({g, 1});
  return true;
}

}  // namespace splam::hil::sim
