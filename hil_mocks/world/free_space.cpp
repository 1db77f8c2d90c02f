#include "hil_mocks/world/free_space.hpp"

#include <algorithm>
#include <limits>

namespace splam::hil {

using core::Vec2;

FreeSpace FreeSpace::flood(const World& world, double robot_radius_m, std::optional<Vec2>* leak) {
  FreeSpace fs;
  const Box2& b = world.bounds();
  fs.i0_ = cell_of(b.min.x() - kMargin_m);
  fs.j0_ = cell_of(b.min.y() - kMargin_m);
  fs.nx_ = cell_of(b.max.x() + kMargin_m) - fs.i0_ + 1;
  fs.ny_ = cell_of(b.max.y() + kMargin_m) - fs.j0_ + 1;
  fs.state_.assign(static_cast<std::size_t>(fs.nx_) * fs.ny_, kUnknown);
  if (leak) leak->reset();

  std::vector<std::ptrdiff_t> stack;
  auto try_push = [&](int i, int j) {
    const std::ptrdiff_t k = fs.dense_index(i, j);
    if (k < 0 || fs.state_[k] != kUnknown) return;
    if (world.disk_collides(cell_center(i, j), robot_radius_m)) {
      fs.state_[k] = kBlocked;
      return;
    }
    fs.state_[k] = kReachable;
    ++fs.reachable_count_;
    stack.push_back(k);
  };
  // Seed: the start's cell, or (when its centre is just too close to a wall) a neighbour.
  const int si = cell_of(world.start().x_m), sj = cell_of(world.start().y_m);
  try_push(si, sj);
  for (int dj = -1; dj <= 1 && stack.empty(); ++dj)
    for (int di = -1; di <= 1 && stack.empty(); ++di) try_push(si + di, sj + dj);
  while (!stack.empty()) {
    const std::ptrdiff_t k = stack.back();
    stack.pop_back();
    const int x = static_cast<int>(k % fs.nx_), y = static_cast<int>(k / fs.nx_);
    if (x == 0 || y == 0 || x == fs.nx_ - 1 || y == fs.ny_ - 1) {
      // The margin lies outside every wall: reaching its edge means free space is unbounded.
      if (leak) {
        *leak = cell_center(x + fs.i0_, y + fs.j0_);
        return fs;
      }
      continue;
    }
    for (int dy = -1; dy <= 1; ++dy)
      for (int dx = -1; dx <= 1; ++dx)
        if (dx || dy) try_push(x + dx + fs.i0_, y + dy + fs.j0_);
  }
  return fs;
}

FreeSpace FreeSpace::compute(const World& world, double robot_radius_m) {
  return flood(world, robot_radius_m, nullptr);
}

std::optional<Vec2> FreeSpace::find_leak(const World& world, double robot_radius_m) {
  std::optional<Vec2> leak;
  flood(world, robot_radius_m, &leak);
  return leak;
}

CoverageTracker::CoverageTracker(const FreeSpace& fs)
    : fs_(&fs), seen_(static_cast<std::size_t>(fs.nx()) * fs.ny(), 0) {}

void CoverageTracker::reset() {
  std::fill(seen_.begin(), seen_.end(), 0);
  covered_count_ = 0;
}

double CoverageTracker::coverage() const {
  return fs_->reachable_count() ? static_cast<double>(covered_count_) / fs_->reachable_count() : 0.0;
}

bool CoverageTracker::covered(int i, int j) const {
  const std::ptrdiff_t k = fs_->dense_index(i, j);
  return k >= 0 && seen_[k];
}

void CoverageTracker::add_beam(Vec2 origin, double angle_rad, double length_m) {
  constexpr double c = FreeSpace::kCell_m;
  const double dx = std::cos(angle_rad), dy = std::sin(angle_rad);
  const int i = FreeSpace::cell_of(origin.x()), j = FreeSpace::cell_of(origin.y());
  const int si = dx > 0 ? 1 : -1, sj = dy > 0 ? 1 : -1;
  const double inf = std::numeric_limits<double>::infinity();
  const double ddx = std::abs(dx) > 1e-15 ? c / std::abs(dx) : inf;
  const double ddy = std::abs(dy) > 1e-15 ? c / std::abs(dy) : inf;
  double tx = std::abs(dx) > 1e-15 ? ((i + (si > 0)) * c - origin.x()) / dx : inf;
  double ty = std::abs(dy) > 1e-15 ? ((j + (sj > 0)) * c - origin.y()) / dy : inf;
  if (!std::isfinite(length_m)) return;
  // Window coordinates; once the beam has left the window heading away it cannot come back.
  const int nx = fs_->nx(), ny = fs_->ny();
  int x = i - fs_->i0(), y = j - fs_->j0();
  double t = 0.0;
  while (t <= length_m) {
    if (x >= 0 && y >= 0 && x < nx && y < ny) {
      const std::size_t k = static_cast<std::size_t>(y) * nx + x;
      if (!seen_[k] && fs_->reachable_dense(k)) {
        seen_[k] = 1;
        ++covered_count_;
      }
    } else if ((x < 0 && si < 0) || (x >= nx && si > 0) || (y < 0 && sj < 0) || (y >= ny && sj > 0)) {
      return;
    }
    if (tx < ty) {
      t = tx;
      tx += ddx;
      x += si;
    } else {
      t = ty;
      ty += ddy;
      y += sj;
    }
  }
}


std::optional<RayHit> CoverageTracker::cast(const World& world, Vec2 origin, double angle_rad, double max_range_m) {
  const auto hit = world.ray_cast(origin, angle_rad, max_range_m);
  add_beam(origin, angle_rad, hit ? hit->range_m : max_range_m);
  return hit;
}

void CoverageTracker::add_scan(const World& world, const core::Pose2& T_world_laser, double angle_min_rad,
                               double angle_step_rad, int beam_count, double max_range_m) {
  const Vec2 o = T_world_laser.translation();
  for (int k = 0; k < beam_count; ++k)
    cast(world, o, T_world_laser.th_rad + angle_min_rad + k * angle_step_rad, max_range_m);
}

}  // namespace splam::hil
