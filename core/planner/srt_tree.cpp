#include "core/planner/srt_tree.hpp"

#include <algorithm>
#include <cmath>
#include <limits>
#include <numbers>

namespace splam::core {

namespace {
constexpr double kPi = std::numbers::pi;
constexpr std::uint32_t kBuckets = 4096;  // power of two
constexpr double kUnseenStep_m = 0.05;     // the walk along an unseen direction
}  // namespace

const char* lsr_shape_name(LsrShape s) { return s == LsrShape::kBall ? "ball" : "star"; }

bool Polygon2::contains(const Vec2& p) const {
  const std::size_t n = vertices.size();
  if (n < 3) return false;
  bool in = false;
  for (std::size_t i = 0, j = n - 1; i < n; j = i++) {
    const Vec2& a = vertices[i];
    const Vec2& b = vertices[j];
    if ((a.y() > p.y()) != (b.y() > p.y()) &&
        p.x() < (b.x() - a.x()) * (p.y() - a.y()) / (b.y() - a.y()) + a.x())
      in = !in;
  }
  return in;
}

double Polygon2::ray_exit(const Vec2& p, const Vec2& d, double max_t) const {
  const std::size_t n = vertices.size();
  double best = max_t;
  if (n < 2) return best;
  for (std::size_t i = 0, j = n - 1; i < n; j = i++) {
    const Vec2 a = vertices[j], e = vertices[i] - vertices[j];
    const double den = d.x() * e.y() - d.y() * e.x();
    if (std::abs(den) < 1e-12) continue;
    const Vec2 w = a - p;
    const double t = (w.x() * e.y() - w.y() * e.x()) / den;
    const double u = (w.x() * d.y() - w.y() * d.x()) / den;
    if (t >= 0.0 && t < best && u >= 0.0 && u <= 1.0) best = t;
  }
  return best;
}

SrtTree::SrtTree(const PlannerParams& params) : params_(params) {
  bins_ = std::max(8, params_.lsr_bins);
  bin_rad_ = 2.0 * kPi / bins_;
  const auto cap = static_cast<std::size_t>(std::max(1, params_.capacity));
  nodes_.resize(cap);
  ranges_.assign(cap * static_cast<std::size_t>(bins_), 0.0f);
  raw_min_.assign(cap * static_cast<std::size_t>(bins_), 0.0f);
  flags_.assign(cap * static_cast<std::size_t>(bins_), 0);
  head_.assign(kBuckets, -1);
  next_.assign(cap, -1);
  node_cx_.assign(cap, 0);
  node_cy_.assign(cap, 0);
  mark_.assign(cap, 0);
  jump_.assign(static_cast<std::size_t>(bins_), 0);
  cell_m_ = std::max(0.5, params_.perception_radius_m);
}

void SrtTree::clear() {
  count_ = 0;
  std::fill(head_.begin(), head_.end(), -1);
}

double SrtTree::bin_angle_map(int node, int b) const {
  return wrap_angle(nodes_[static_cast<std::size_t>(node)].T_map_node.th_rad - kPi + (b + 0.5) * bin_rad_);
}

int SrtTree::bin_of(int node, double angle_map_rad) const {
  const double rel = wrap_angle(angle_map_rad - nodes_[static_cast<std::size_t>(node)].T_map_node.th_rad) + kPi;
  int b = static_cast<int>(rel / bin_rad_);
  if (b >= bins_) b -= bins_;
  if (b < 0) b += bins_;
  return b;
}

int SrtTree::begin_node(const Pose2& T_map_node, int parent, std::uint64_t scan) {
  if (full()) return -1;
  const int n = count_++;
  SrtNode& nd = nodes_[static_cast<std::size_t>(n)];
  nd = SrtNode{};
  nd.T_map_node = T_map_node;
  nd.parent = parent;
  nd.scan = scan;
  if (parent >= 0) {
    const SrtNode& pn = nodes_[static_cast<std::size_t>(parent)];
    nd.path_m = pn.path_m + (T_map_node.translation() - pn.T_map_node.translation()).norm();
  }
  // The disk constraint starts at the perception radius less the clearance; unseen bins stay 0.
  const float reach = static_cast<float>(std::max(0.0, params_.perception_radius_m - params_.robot_radius_m -
                                                          params_.safety_margin_m));
  for (int b = 0; b < bins_; ++b) {
    ranges_[idx(n, b)] = reach;
    raw_min_[idx(n, b)] = std::numeric_limits<float>::infinity();
    flags_[idx(n, b)] = 0;
  }
  return n;
}

void SrtTree::add_scan(int node, const LaserScan& scan, const Pose2& T_map_laser) {
  if (node < 0 || node >= count_) return;
  const SrtNode& nd = nodes_[static_cast<std::size_t>(node)];
  // The laser's pose in the node's frame (the robot has only turned in place since, nearly).
  const Pose2 T_node_laser = between(nd.T_map_node, T_map_laser);
  const int nb = static_cast<int>(std::min<std::uint32_t>(scan.beam_count, static_cast<std::uint32_t>(kMaxBeams)));
  if (nb <= 0) return;
  // Seen: the directions within the scan's field of view (from the node's centre).
  const double a0 = scan.geometry.angle(0), a1 = scan.geometry.angle(static_cast<std::size_t>(nb - 1));
  const double lo = std::min(a0, a1), hi = std::max(a0, a1);
  for (int b = 0; b < bins_; ++b) {
    const double a_node = -kPi + (b + 0.5) * bin_rad_;
    const double a_laser = wrap_angle(a_node - T_node_laser.th_rad);
    if (a_laser >= lo && a_laser <= hi) flags_[idx(node, b)] |= kSeen;
  }
  for (int i = 0; i < nb; ++i) {
    const std::uint8_t code = scan.code[static_cast<std::size_t>(i)];
    const double a = scan.geometry.angle(static_cast<std::size_t>(i));
    if (code == kBeamNoReturn) continue;  // nothing within the sensor's range: free, no constraint
    if (code != kBeamValid) continue;     // an error code: no distance to go by
    const double r = scan.range_m[static_cast<std::size_t>(i)];
    const Vec2 p = T_node_laser.transform(Vec2(r * std::cos(a), r * std::sin(a)));
    const double rho = p.norm();
    const double phi = std::atan2(p.y(), p.x());
    // The nearest return in the beam's own bin (the frontier test).
    {
      int b = static_cast<int>((phi + kPi) / bin_rad_);
      b = std::clamp(b, 0, bins_ - 1);
      float& m = raw_min_[idx(node, b)];
      m = std::min(m, static_cast<float>(rho));
    }
    constrain(node, rho, phi);
  }
}

void SrtTree::constrain(int node, double rho, double phi) {
  const double clear = params_.robot_radius_m + params_.safety_margin_m;
  if (rho > params_.perception_radius_m + clear) return;  // cannot touch a disk within the perception radius
  // The disk travelling out along direction psi touches p once it is within `clear` of p:
  // a bin's range is at most rho cos(d) - sqrt(clear^2 - rho^2 sin^2(d)) for every obstacle at
  // angular offset d with rho |sin d| < clear (and 0 for one within clear of the centre).
  const double half = rho <= clear ? kPi / 2.0 : std::asin(clear / rho);
  const int b_lo = static_cast<int>(std::floor((phi - half + kPi) / bin_rad_));
  const int b_hi = static_cast<int>(std::floor((phi + half + kPi) / bin_rad_));
  for (int bb = b_lo; bb <= b_hi; ++bb) {
    const int b = ((bb % bins_) + bins_) % bins_;
    const double d = wrap_angle(-kPi + (b + 0.5) * bin_rad_ - phi);
    const double s = rho * std::sin(d);
    double lim = 0.0;
    if (rho > clear && std::abs(d) < kPi / 2.0 && std::abs(s) < clear)
      lim = std::max(0.0, rho * std::cos(d) - std::sqrt(clear * clear - s * s));
    else if (rho > clear)
      continue;  // the bin's centre line passes the obstacle with room (a bin's edge is within `half`)
    float& r_b = ranges_[idx(node, b)];
    r_b = std::min(r_b, static_cast<float>(lim));
  }
}

void SrtTree::constrain_by_unseen(int node) {
  // What the laser did not see here is unknown beyond what other LSRs cover: along each unseen
  // direction, the first point no other LSR covers (past the robot's own disk) stands for an
  // obstacle, so that a seen direction beside the unseen sector does not sweep the disk into it.
  const Vec2 c = nodes_[static_cast<std::size_t>(node)].T_map_node.translation();
  const double th = nodes_[static_cast<std::size_t>(node)].T_map_node.th_rad;
  const double rp = params_.perception_radius_m;
  const double clear = params_.robot_radius_m + params_.safety_margin_m;
  for (int b = 0; b < bins_; ++b) {
    if ((flags_[idx(node, b)] & kSeen) != 0) continue;
    for (const double edge : {0.0, 0.5, 1.0}) {  // the bin's two edges and its centre
      const double phi = -kPi + (b + edge) * bin_rad_;
      const Vec2 d(std::cos(th + phi), std::sin(th + phi));
      double t = params_.robot_radius_m;
      while (t < rp + clear && covering_node(c + t * d, node, 0.0) >= 0) t += kUnseenStep_m;
      constrain(node, t, phi);
    }
  }
}

void SrtTree::finish_node(int node) {
  if (node < 0 || node >= count_) return;
  SrtNode& nd = nodes_[static_cast<std::size_t>(node)];
  const double rp = params_.perception_radius_m;
  const double clear = params_.robot_radius_m + params_.safety_margin_m;
  const Vec2 c = nd.T_map_node.translation();
  constrain_by_unseen(node);
  float ball = std::numeric_limits<float>::infinity();
  for (int b = 0; b < bins_; ++b) {
    const std::size_t k = idx(node, b);
    if ((flags_[k] & kSeen) == 0) {
      ranges_[k] = 0.0f;
      continue;
    }
    if (raw_min_[k] > rp) flags_[k] |= kFree;
    // Keep-out zones and the boundary: the centre stays `clear` off a zone, inside the boundary.
    const double a = bin_angle_map(node, b);
    const Vec2 d(std::cos(a), std::sin(a));
    double lim = ranges_[k];
    for (const Polygon2& z : params_.keep_out) {
      const double t = z.ray_exit(c, d, lim + clear);
      if (t < lim + clear) {
        lim = std::max(0.0, t - clear);
        flags_[k] &= static_cast<std::uint8_t>(~kFree);  // not a frontier: the zone is not to be explored
      }
    }
    if (params_.boundary.vertices.size() >= 3) {
      const double t = params_.boundary.ray_exit(c, d, lim);
      if (t < lim) {
        lim = t;
        flags_[k] &= static_cast<std::uint8_t>(~kFree);
      }
    }
    ranges_[k] = static_cast<float>(lim);
    ball = std::min(ball, ranges_[k]);
  }
  if (!std::isfinite(ball)) ball = 0.0f;
  // Occlusion edges: where the nearest return jumps back by more than jump_free_m from one bin to
  // the next (a door seen from the side, the far side of a column), the space behind the nearer
  // return is unseen: the farther bin's boundary is a frontier too.
  if (params_.jump_free_m > 0.0) {
    for (int b = 0; b < bins_; ++b) {
      const int c = (b + 1) % bins_;
      const std::size_t kb = idx(node, b), kc = idx(node, c);
      if ((flags_[kb] & kSeen) == 0 || (flags_[kc] & kSeen) == 0) continue;
      const double rb = std::min<double>(raw_min_[kb], rp), rc = std::min<double>(raw_min_[kc], rp);
      if (rc > rb + params_.jump_free_m && ranges_[kc] > params_.min_step_m) jump_[static_cast<std::size_t>(c)] = 1;
      if (rb > rc + params_.jump_free_m && ranges_[kb] > params_.min_step_m) jump_[static_cast<std::size_t>(b)] = 1;
    }
    for (int b = 0; b < bins_; ++b) {
      if (jump_[static_cast<std::size_t>(b)] != 0) flags_[idx(node, b)] |= kFree;
      jump_[static_cast<std::size_t>(b)] = 0;
    }
  }
  nd.ball_m = ball;
  float reach = 0.0f;
  if (params_.lsr == LsrShape::kBall) {
    // SRT-Ball: the disk of the smallest range; a bin is free where its returns lie well beyond it.
    for (int b = 0; b < bins_; ++b) {
      const std::size_t k = idx(node, b);
      ranges_[k] = ball;
      if ((flags_[k] & kSeen) != 0 && raw_min_[k] > ball + clear + 0.3) flags_[k] |= kFree;
    }
    reach = ball;
  } else {
    for (int b = 0; b < bins_; ++b) reach = std::max(reach, ranges_[idx(node, b)]);
  }
  nd.reach_m = reach;
  nd.finished = true;
  index_insert(node);
}

bool SrtTree::in_lsr(int node, const Vec2& p, double tol_m) const {
  const SrtNode& nd = nodes_[static_cast<std::size_t>(node)];
  const Vec2 d = p - nd.T_map_node.translation();
  const double r = d.norm();
  if (r >= nd.reach_m - tol_m) return false;
  const int b = bin_of(node, std::atan2(d.y(), d.x()));
  return r < ranges_[idx(node, b)] - tol_m;
}

std::int64_t SrtTree::cell(double v) const { return static_cast<std::int64_t>(std::floor(v / cell_m_)); }

std::uint32_t SrtTree::bucket(std::int64_t cx, std::int64_t cy) const {
  const std::uint64_t h = static_cast<std::uint64_t>(cx) * 0x9E3779B97F4A7C15ull ^
                          (static_cast<std::uint64_t>(cy) + 0x632BE59BD9B4E019ull) * 0xC2B2AE3D27D4EB4Full;
  return static_cast<std::uint32_t>((h ^ (h >> 29)) & (kBuckets - 1));
}

void SrtTree::index_insert(int node) {
  const Vec2 c = nodes_[static_cast<std::size_t>(node)].T_map_node.translation();
  const std::int64_t cx = cell(c.x()), cy = cell(c.y());
  node_cx_[static_cast<std::size_t>(node)] = cx;
  node_cy_[static_cast<std::size_t>(node)] = cy;
  const std::uint32_t h = bucket(cx, cy);
  next_[static_cast<std::size_t>(node)] = head_[h];
  head_[h] = node;
}

void SrtTree::rebuild_index() {
  std::fill(head_.begin(), head_.end(), -1);
  for (int i = 0; i < count_; ++i)
    if (nodes_[static_cast<std::size_t>(i)].finished) index_insert(i);
}

int SrtTree::covering_node(const Vec2& p, int except, double tol_m) const {
  // An LSR reaches at most perception_radius_m from its node: only the 3 x 3 cells round p.
  const std::int64_t cx = cell(p.x()), cy = cell(p.y());
  for (std::int64_t dy = -1; dy <= 1; ++dy) {
    for (std::int64_t dx = -1; dx <= 1; ++dx) {
      for (int n = head_[bucket(cx + dx, cy + dy)]; n >= 0; n = next_[static_cast<std::size_t>(n)]) {
        if (node_cx_[static_cast<std::size_t>(n)] != cx + dx || node_cy_[static_cast<std::size_t>(n)] != cy + dy) continue;
        ++probes_;
        if (n != except && in_lsr(n, p, tol_m)) return n;
      }
    }
  }
  return -1;
}

int SrtTree::free_arcs(int node, std::span<int> out) const {
  const SrtNode& nd = nodes_[static_cast<std::size_t>(node)];
  const Vec2 c = nd.T_map_node.translation();
  const int min_run = std::max(1, static_cast<int>(std::ceil(params_.min_free_arc_rad / bin_rad_)));
  // Start the circular scan at a bin that is not open, so that runs do not wrap.
  auto open = [&](int b) {
    if (!bin_free(node, b)) return false;
    const double a = bin_angle_map(node, b);
    const Vec2 p = c + range(node, b) * Vec2(std::cos(a), std::sin(a));
    return covering_node(p, node, params_.covered_tolerance_m) < 0;
  };
  int start = -1;
  for (int b = 0; b < bins_; ++b)
    if (!open(b)) {
      start = b;
      break;
    }
  int n = 0;
  if (start < 0) {  // open all round (a lone node in a wide space)
    for (int b = 0; b < bins_ && n < static_cast<int>(out.size()); ++b) out[static_cast<std::size_t>(n++)] = b;
    return n;
  }
  int run_begin = -1;
  for (int k = 1; k <= bins_; ++k) {
    const int b = (start + k) % bins_;
    const bool o = k < bins_ && open(b);
    if (o && run_begin < 0) run_begin = k;
    if (!o && run_begin >= 0) {
      if (k - run_begin >= min_run)
        for (int j = run_begin; j < k && n < static_cast<int>(out.size()); ++j)
          out[static_cast<std::size_t>(n++)] = (start + j) % bins_;
      run_begin = -1;
    }
  }
  return n;
}

int SrtTree::path(int a, int b, std::span<int> out) const {
  if (a < 0 || b < 0 || a >= count_ || b >= count_) return 0;
  if (++mark_stamp_ == 0) {
    std::fill(mark_.begin(), mark_.end(), 0);
    mark_stamp_ = 1;
  }
  for (int n = a; n >= 0; n = nodes_[static_cast<std::size_t>(n)].parent) mark_[static_cast<std::size_t>(n)] = mark_stamp_;
  // Climb from b to the first ancestor of a: b's side is written backwards at the end of out.
  int tail = static_cast<int>(out.size());
  int lca = b;
  while (lca >= 0 && mark_[static_cast<std::size_t>(lca)] != mark_stamp_) {
    if (--tail < 0) return 0;
    out[static_cast<std::size_t>(tail)] = lca;
    lca = nodes_[static_cast<std::size_t>(lca)].parent;
  }
  if (lca < 0) return 0;
  int n = 0;
  for (int m = a;; m = nodes_[static_cast<std::size_t>(m)].parent) {
    if (n >= tail) return 0;
    out[static_cast<std::size_t>(n++)] = m;
    if (m == lca) break;
  }
  for (int k = tail; k < static_cast<int>(out.size()); ++k) out[static_cast<std::size_t>(n++)] = out[static_cast<std::size_t>(k)];
  return n;
}

}  // namespace splam::core
