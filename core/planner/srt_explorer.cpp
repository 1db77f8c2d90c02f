#include "core/planner/srt_explorer.hpp"

#include <algorithm>
#include <cmath>
#include <limits>
#include <numbers>

namespace splam::core {

namespace {
constexpr double kPi = std::numbers::pi;
constexpr double kSample_m = 0.1;  // segment checks
constexpr double kOutward = 0.95;       // candidates searched out to this share of the extent ...
constexpr double kOutwardStep_m = 0.2;  // ... in steps of this
constexpr int kCentreSteps = 8;      // a candidate slides up to 0.8 m sideways ...
constexpr double kCentreStep_m = 0.1;  // ... in steps of this
}  // namespace

const char* explorer_state_name(ExplorerState s) {
  switch (s) {
    case ExplorerState::kIdle: return "idle";
    case ExplorerState::kPerceiving: return "perceiving";
    case ExplorerState::kTurning: return "turning";
    case ExplorerState::kPlanning: return "planning";
    case ExplorerState::kMoving: return "moving";
    case ExplorerState::kTraversing: return "traversing";
    case ExplorerState::kReturning: return "returning";
    case ExplorerState::kPatrolling: return "patrolling";
    case ExplorerState::kFinished: return "finished";
    case ExplorerState::kStopped: return "stopped";
  }
  return "?";
}

SrtExplorer::SrtExplorer(const PlannerParams& params)
    : params_(params), tree_(params), loc_(params) {
  const auto cap = static_cast<std::size_t>(std::max(1, params_.capacity));
  cand_.resize(static_cast<std::size_t>(std::max(1, params_.candidates_per_step)));
  cand_utility_.resize(cand_.size());
  arcs_.resize(static_cast<std::size_t>(tree_.bins()));
  hits_.resize(static_cast<std::size_t>(std::max(1, params_.score_beams)));
  path_.resize(cap);
  dist_.resize(cap);
  lca_.resize(cap);
  anc_.resize(cap);
}

double SrtExplorer::uniform() {
  // SplitMix64: the same sequence on every platform (std's distributions are not specified).
  std::uint64_t z = (rng_ += 0x9E3779B97F4A7C15ull);
  z = (z ^ (z >> 30)) * 0xBF58476D1CE4E5B9ull;
  z = (z ^ (z >> 27)) * 0x94D049BB133111EBull;
  z ^= z >> 31;
  return static_cast<double>(z >> 11) * (1.0 / 9007199254740992.0);
}

void SrtExplorer::reset(std::uint64_t seed) {
  tree_.clear();
  rng_ = seed * 0x2545F4914F6CDD1Dull + 0x1234567ull;
  current_ = -1;
  perceiving_ = -1;
  node_scans_ = 0;
  complete_ = tree_full_ = false;
  goal_ = MotionGoal{};
  stats_ = PlanStats{};
  plans_ = 0;
  path_len_ = path_pos_ = 0;
  failures_ = 0;
  state_ = ExplorerState::kPerceiving;
}

void SrtExplorer::set_segment(const Vec2& from, const Vec2& to, int target_node) {
  const std::uint32_t id = goal_.id + 1;
  goal_ = MotionGoal{};
  goal_.kind = MotionGoal::Kind::kSegment;
  goal_.from = from;
  goal_.to = to;
  goal_.target_node = target_node;
  goal_.id = id;
}

void SrtExplorer::set_turn(double heading_rad) {
  const std::uint32_t id = goal_.id + 1;
  goal_ = MotionGoal{};
  goal_.kind = MotionGoal::Kind::kTurn;
  goal_.heading_rad = wrap_angle(heading_rad);
  goal_.id = id;
}

void SrtExplorer::on_scan(const LaserScan& scan, const Pose2& T_map_base, const Pose2& T_base_laser,
                          std::uint64_t scan_index, double t_s, const FeatureMap& map) {
  switch (state_) {
    case ExplorerState::kPerceiving: {
      if (perceiving_ < 0) {
        perceiving_ = tree_.begin_node(T_map_base, current_, scan_index);
        node_scans_ = 0;
        if (perceiving_ < 0) {  // the tree is full: stop growing, say so, go home
          tree_full_ = true;
          go_home();
          return;
        }
      }
      tree_.add_scan(perceiving_, scan, T_map_base * T_base_laser);
      ++node_scans_;
      if (node_scans_ == 1 && unseen_sector_matters(perceiving_)) {
        set_turn(tree_.node(perceiving_).T_map_node.th_rad + params_.turn_rad);
        state_ = ExplorerState::kTurning;
        return;
      }
      tree_.finish_node(perceiving_);
      current_ = perceiving_;
      perceiving_ = -1;
      plan(map, t_s);
      return;
    }
    case ExplorerState::kTurning:
      // Every scan of the turn adds to the LSR (the node's frame is where the turn began).
      tree_.add_scan(perceiving_, scan, T_map_base * T_base_laser);
      ++node_scans_;
      return;
    case ExplorerState::kPlanning:
      plan(map, t_s);
      return;
    case ExplorerState::kPatrolling:
      if (goal_.kind == MotionGoal::Kind::kNone) plan(map, t_s);
      return;
    default:
      return;
  }
}

void SrtExplorer::on_goal_result(bool reached, const Pose2& T_map_base) {
  switch (state_) {
    case ExplorerState::kTurning:
      // Turned (or could not): the next scan completes the node.
      state_ = ExplorerState::kPerceiving;
      goal_.kind = MotionGoal::Kind::kNone;
      // The last scan of the turn joins at the next on_scan; a failed turn keeps what was seen.
      (void)reached;
      return;
    case ExplorerState::kMoving:
      goal_.kind = MotionGoal::Kind::kNone;
      if (reached) {
        failures_ = 0;
        state_ = ExplorerState::kPerceiving;  // the next scan is the new node's
        return;
      }
      // Could not reach the candidate: count a failed draw and go back to the node (the way came
      // along one of its LSR's rays, so it is clear).
      if (current_ >= 0) {
        SrtNode& n = tree_.mutable_node(current_);
        n.failed_draws += params_.max_failed_draws / 4 + 1;
        if (n.failed_draws >= params_.max_failed_draws) n.exhausted = true;
        set_segment(T_map_base.translation(), n.T_map_node.translation(), current_);
        path_len_ = 0;
        path_pos_ = 0;
        state_ = ExplorerState::kTraversing;
      } else {
        state_ = ExplorerState::kPlanning;
      }
      return;
    case ExplorerState::kTraversing:
    case ExplorerState::kReturning:
    case ExplorerState::kPatrolling:
      if (!reached) {
        // A leg that cannot be driven (blocked since the tree was grown): give up on its target
        // and go back to where the leg began (the way the robot came, so clear).
        if (++failures_ > kMaxFailures) {
          goal_.kind = MotionGoal::Kind::kNone;
          state_ = ExplorerState::kFinished;  // stuck: stopped where it is, said by the state
          return;
        }
        if (path_len_ > 0) {
          tree_.mutable_node(path_[static_cast<std::size_t>(path_len_ - 1)]).exhausted = true;
          const int back = path_[static_cast<std::size_t>(path_pos_)];
          set_segment(T_map_base.translation(), tree_.node(back).T_map_node.translation(), back);
          path_len_ = path_pos_ = 0;
          if (state_ == ExplorerState::kPatrolling) state_ = ExplorerState::kTraversing;
          return;
        }
      } else {
        failures_ = 0;
      }
      if (reached && goal_.target_node >= 0) current_ = goal_.target_node;
      if (reached && path_pos_ + 2 < path_len_) {  // legs path_[k] -> path_[k + 1]
        next_leg();
        return;
      }
      goal_.kind = MotionGoal::Kind::kNone;
      if (state_ == ExplorerState::kReturning) {
        state_ = ExplorerState::kFinished;
      } else if (state_ == ExplorerState::kTraversing) {
        state_ = ExplorerState::kPlanning;
      }
      return;
    default:
      return;
  }
}

void SrtExplorer::stop() {
  // A node being perceived (or turned at) is finished on resuming, not lost.
  if (state_ != ExplorerState::kStopped)
    resume_state_ = state_ == ExplorerState::kTurning || state_ == ExplorerState::kPerceiving ? ExplorerState::kPerceiving
                                                                                               : ExplorerState::kPlanning;
  goal_.kind = MotionGoal::Kind::kNone;
  state_ = ExplorerState::kStopped;
}

void SrtExplorer::resume() {
  if (state_ == ExplorerState::kStopped) state_ = resume_state_;
}

void SrtExplorer::go_home() {
  if (current_ < 0 || tree_.size() == 0) {
    state_ = ExplorerState::kFinished;
    goal_.kind = MotionGoal::Kind::kNone;
    return;
  }
  if (current_ == 0 || !start_traverse(0, ExplorerState::kReturning)) {
    state_ = ExplorerState::kFinished;
    goal_.kind = MotionGoal::Kind::kNone;
  }
}

bool SrtExplorer::segment_in_safe_region(const Vec2& a, const Vec2& b, double tol_m) const {
  const Vec2 d = b - a;
  const int n = std::max(1, static_cast<int>(std::ceil(d.norm() / kSample_m)));
  for (int i = 0; i <= n; ++i) {
    const Vec2 p = a + d * (static_cast<double>(i) / n);
    if (tree_.covering_node(p, -1, tol_m) < 0) return false;
  }
  return true;
}

bool SrtExplorer::start_traverse(int target, ExplorerState state) {
  const int n = tree_.path(current_, target, path_);
  if (n < 2) return false;
  // Shortcuts: from each node on the path, the farthest later node reachable by a straight leg
  // inside the Safe Region.
  int out = 1;
  int i = 0;
  while (i < n - 1) {
    int j = n - 1;
    const Vec2 a = tree_.node(path_[static_cast<std::size_t>(i)]).T_map_node.translation();
    while (j > i + 1 &&
           !segment_in_safe_region(a, tree_.node(path_[static_cast<std::size_t>(j)]).T_map_node.translation(),
                                   params_.shortcut_tolerance_m))
      --j;
    path_[static_cast<std::size_t>(out++)] = path_[static_cast<std::size_t>(j)];
    i = j;
  }
  path_len_ = out;
  path_pos_ = 0;
  state_ = state;
  set_segment(tree_.node(path_[0]).T_map_node.translation(), tree_.node(path_[1]).T_map_node.translation(), path_[1]);
  return true;
}

void SrtExplorer::next_leg() {
  ++path_pos_;
  const int a = path_[static_cast<std::size_t>(path_pos_)], b = path_[static_cast<std::size_t>(path_pos_ + 1)];
  set_segment(tree_.node(a).T_map_node.translation(), tree_.node(b).T_map_node.translation(), b);
}

void SrtExplorer::relocate_goal(const Pose2& T_new_old) {
  if (goal_.kind != MotionGoal::Kind::kSegment) return;
  if (goal_.target_node >= 0) {
    goal_.to = tree_.node(goal_.target_node).T_map_node.translation();
  } else {
    goal_.to = T_new_old.transform(goal_.to);
  }
  goal_.from = T_new_old.transform(goal_.from);
}

bool SrtExplorer::unseen_sector_matters(int node) const {
  const SrtNode& nd = tree_.node(node);
  const Vec2 c = nd.T_map_node.translation();
  const double rp = params_.perception_radius_m;
  const int stride = std::max(1, tree_.bins() / 36);  // every 10 degrees
  for (int b = 0; b < tree_.bins(); b += stride) {
    if (tree_.bin_seen(node, b)) continue;
    const double a = tree_.bin_angle_map(node, b);
    const Vec2 d(std::cos(a), std::sin(a));
    // Walk out until no other LSR covers the ray: what the laser did not see here another node
    // saw, up to where that node's LSR ends. An end on a wall is known; an end on a free arc, well
    // short of the perception radius, is unexplored space behind the robot.
    int last = -1;
    double t_exit = rp;
    for (double t = params_.robot_radius_m; t < rp; t += kSample_m) {
      const int cov = tree_.covering_node(c + t * d, node, 0.0);
      if (cov < 0) {
        t_exit = t;
        break;
      }
      last = cov;
    }
    if (last < 0) return true;  // nothing behind is known at all (the root)
    if (t_exit >= rp - params_.unseen_free_m) continue;
    const Vec2 p = c + t_exit * d;
    const Vec2 q = p - tree_.node(last).T_map_node.translation();
    if (tree_.bin_free(last, tree_.bin_of(last, std::atan2(q.y(), q.x())))) return true;
  }
  return false;
}

double SrtExplorer::expected_gain_m2(const Vec2& c, double heading_rad, std::span<const float> hit_range) const {
  // Area the laser will newly pass over from c: samples along the cast beams, up to the expected
  // hit or the perception radius, that no LSR covers yet, each standing for its patch r dphi dr.
  const int nb = static_cast<int>(hit_range.size());
  const double dphi = params_.fov_rad / nb, dr = params_.gain_sample_m;
  double area = 0.0;
  for (int k = 0; k < nb; ++k) {
    const double a = loc_.beam_angle(Pose2{c.x(), c.y(), heading_rad}, k);
    const Vec2 d(std::cos(a), std::sin(a));
    const double r_end = std::min<double>(hit_range[static_cast<std::size_t>(k)], params_.perception_radius_m);
    for (double r = 0.5 * dr; r < r_end; r += dr)
      if (tree_.covering_node(c + r * d, -1, 0.0) < 0) area += r * dphi * dr;
  }
  return area;
}

double SrtExplorer::candidate_utility(const Vec2& from, const Vec2& c, double gain_m2, double& loc) const {
  if (!params_.localization_aware) return gain_m2;
  // The weaker of the target (loc, given) and the middle of the way, facing the direction of travel.
  const Vec2 d = c - from;
  const Vec2 p = from + 0.5 * d;
  loc = std::min(loc, loc_.score(loc_.evaluate(Pose2{p.x(), p.y(), std::atan2(d.y(), d.x())})));
  return gain_m2 * (params_.loc_floor + (1.0 - params_.loc_floor) * loc);
}

double SrtExplorer::clearance_m(int node, const Vec2& q) const {
  // The LSR's boundary lies `clear` inside the returns where a bin met one (not where it is
  // free): the distance to the nearest such boundary point, plus `clear`.
  const SrtNode& nd = tree_.node(node);
  const Vec2 c = nd.T_map_node.translation();
  double best2 = std::numeric_limits<double>::infinity();
  for (int b = 0; b < tree_.bins(); ++b) {
    if (!tree_.bin_seen(node, b) || tree_.bin_free(node, b)) continue;
    const double a = tree_.bin_angle_map(node, b);
    best2 = std::min(best2, (c + tree_.range(node, b) * Vec2(std::cos(a), std::sin(a)) - q).squaredNorm());
  }
  return std::sqrt(best2) + params_.robot_radius_m + params_.safety_margin_m;
}

bool SrtExplorer::ray_in_lsr(int node, const Vec2& q) const {
  const Vec2 c = tree_.node(node).T_map_node.translation();
  const Vec2 d = q - c;
  const int n = std::max(1, static_cast<int>(std::ceil(d.norm() / kSample_m)));
  for (int i = 1; i <= n; ++i)
    if (!tree_.in_lsr(node, c + d * (static_cast<double>(i) / n))) return false;
  return true;
}

Vec2 SrtExplorer::centred(int node, const Vec2& q) const {
  // A candidate drawn near a wall is slid across its direction of travel to where the walls are
  // farthest (the middle of a corridor or a door), as long as the way there stays in the LSR: a
  // node hugging a wall sees little along it and its LSR is narrow there.
  const Vec2 c = tree_.node(node).T_map_node.translation();
  const Vec2 d = (q - c).normalized();
  const Vec2 side(-d.y(), d.x());
  Vec2 best = q;
  double best_clear = clearance_m(node, q);
  for (int k = -kCentreSteps; k <= kCentreSteps; ++k) {
    if (k == 0) continue;
    const Vec2 p = q + (k * kCentreStep_m) * side;
    const double cl = clearance_m(node, p);
    if (cl > best_clear + 1e-9 && tree_.in_lsr(node, p) && ray_in_lsr(node, p)) {
      best_clear = cl;
      best = p;
    }
  }
  return best;
}

int SrtExplorer::plan_candidates(int from, const FeatureMap& map) {
  n_cand_ = 0;
  stats_ = PlanStats{};
  if (from < 0) return -1;
  const SrtNode& nd = tree_.node(from);
  const Vec2 c = nd.T_map_node.translation();
  const int n_arcs = tree_.free_arcs(from, arcs_);
  stats_.free_arc_bins = n_arcs;
  const int bins = tree_.bins();
  const double bin_rad = 2.0 * kPi / bins;
  loc_.gather(map, c, params_.perception_radius_m + LocalizabilityModel::kLaserRange_m);
  int best = -1;
  double best_u = -1.0;
  const int want = std::max(1, params_.candidates_per_step);
  while (stats_.draws < params_.max_failed_draws && n_cand_ < want) {
    ++stats_.draws;
    int b;
    if (n_arcs > 0 && uniform() < params_.free_arc_bias) {
      b = arcs_[static_cast<std::size_t>(std::min(n_arcs - 1, static_cast<int>(uniform() * n_arcs)))];
    } else {
      b = std::min(bins - 1, static_cast<int>(uniform() * bins));
    }
    const double jitter = (uniform() - 0.5) * bin_rad;
    if (!tree_.bin_seen(from, b)) continue;
    const double a = tree_.bin_angle_map(from, b) + jitter;
    const Vec2 dir(std::cos(a), std::sin(a));
    const double extent = tree_.range(from, b);
    const double r0 = params_.step_fraction * extent;
    if (r0 < params_.min_step_m) continue;
    // The candidate at step_fraction of the extent, or where another LSR covers that, the first
    // point farther out along the same ray that none covers (still inside this node's LSR): the
    // near part of a free arc's direction is often inside the parent's LSR.
    Vec2 q;
    bool found = false;
    for (double r = r0; r <= kOutward * extent; r += kOutwardStep_m) {
      q = centred(from, c + r * dir);
      if (tree_.covering_node(q, from, 0.0) < 0) {
        found = true;
        break;
      }
    }
    if (!found) continue;  // explored in that direction
    if (params_.boundary.vertices.size() >= 3 && !params_.boundary.contains(q)) continue;
    bool in_zone = false;
    for (const Polygon2& z : params_.keep_out) in_zone = in_zone || z.contains(q);
    if (in_zone) continue;
    ++stats_.valid;
    const LocalizabilityEval e = loc_.evaluate(Pose2{q.x(), q.y(), a}, hits_);
    const double gain = expected_gain_m2(q, a, hits_);
    double loc = loc_.score(e);
    const double u = candidate_utility(c, q, gain, loc);
    cand_[static_cast<std::size_t>(n_cand_)] = q;
    cand_utility_[static_cast<std::size_t>(n_cand_)] = u;
    if (u > best_u) {
      best_u = u;
      best = n_cand_;
      stats_.best_utility = u;
      stats_.best_gain_m2 = gain;
      stats_.best_loc = loc;
    }
    ++n_cand_;
  }
  return best;
}

int SrtExplorer::nearest_open_node() {
  // Tree-path distance from the current node to every node: mark the current node's ancestors,
  // then each node's meeting point with them follows from its parent's (parents come first).
  const int n = tree_.size();
  std::fill(anc_.begin(), anc_.begin() + n, 0);
  for (int m = current_; m >= 0; m = tree_.node(m).parent) anc_[static_cast<std::size_t>(m)] = 1;
  const double here = tree_.node(current_).path_m;
  for (int i = 0; i < n; ++i) {
    const int p = tree_.node(i).parent;
    lca_[static_cast<std::size_t>(i)] = anc_[static_cast<std::size_t>(i)] ? i : (p >= 0 ? lca_[static_cast<std::size_t>(p)] : 0);
    dist_[static_cast<std::size_t>(i)] =
        here + tree_.node(i).path_m - 2.0 * tree_.node(lca_[static_cast<std::size_t>(i)]).path_m;
  }
  // Nearest first; nodes found without free arcs are exhausted on the way.
  for (;;) {
    int best = -1;
    double bd = std::numeric_limits<double>::infinity();
    for (int i = 0; i < n; ++i) {
      const SrtNode& nd = tree_.node(i);
      if (nd.exhausted || !nd.finished || i == current_) continue;
      if (dist_[static_cast<std::size_t>(i)] < bd) {
        bd = dist_[static_cast<std::size_t>(i)];
        best = i;
      }
    }
    if (best < 0) return -1;
    if (tree_.free_arcs(best, arcs_) > 0) return best;
    tree_.mutable_node(best).exhausted = true;
  }
}

void SrtExplorer::plan(const FeatureMap& map, double t_s) {
  ++plans_;
  goal_.kind = MotionGoal::Kind::kNone;
  if (current_ < 0) {
    state_ = ExplorerState::kFinished;
    return;
  }
  if (complete_) {
    // Patrol: another tree node, drawn, until the time is up; then home.
    if (params_.patrol_until_s > 0.0 && t_s < params_.patrol_until_s && tree_.size() > 1) {
      for (int tries = 0; tries < 8; ++tries) {
        const int target = std::min(tree_.size() - 1, static_cast<int>(uniform() * tree_.size()));
        if (target != current_ && start_traverse(target, ExplorerState::kPatrolling)) return;
      }
    }
    go_home();
    return;
  }
  SrtNode& here = tree_.mutable_node(current_);
  if (!here.exhausted) {
    const int best = plan_candidates(current_, map);
    if (best >= 0) {
      set_segment(here.T_map_node.translation(), cand_[static_cast<std::size_t>(best)], -1);
      state_ = ExplorerState::kMoving;
      return;
    }
    here.exhausted = true;
  }
  const int target = nearest_open_node();
  if (target >= 0 && start_traverse(target, ExplorerState::kTraversing)) return;
  // Nothing valid left anywhere: explored.
  complete_ = true;
  if (params_.patrol_until_s > 0.0 && t_s < params_.patrol_until_s) {
    plan(map, t_s);
    return;
  }
  go_home();
}

}  // namespace splam::core
