#include "core/localization/graph_mapper.hpp"

#include <algorithm>
#include <cmath>
#include <limits>

namespace splam::core {

namespace {
constexpr std::size_t kMaxMatchedSlots = 1024;
constexpr std::size_t kMaxSubmapsPerScan = 64;

// An information on a pose in the map frame (x, y, th) becomes one on an edge's error (in the
// frame of the node at heading th_rad) as M^T I M.
Eigen::Matrix3d edge_frame(double th_rad) {
  Eigen::Matrix3d M = Eigen::Matrix3d::Identity();
  const double c = std::cos(th_rad), s = std::sin(th_rad);
  M(0, 0) = c;
  M(0, 1) = -s;
  M(1, 0) = s;
  M(1, 1) = c;
  return M;
}
}  // namespace

GraphMapper::GraphMapper(const GraphMapperParams& params)
    : params_(params), graph_(params.node_capacity, params.edge_capacity), work_(params.node_capacity, params.edge_capacity) {
  submaps_.reserve(static_cast<std::size_t>(std::max(params_.submap_capacity, 1)));
  trajectory_.reserve(static_cast<std::size_t>(std::max(params_.trajectory_capacity, 0)));
  before_.reserve(static_cast<std::size_t>(std::max(params_.node_capacity, 1)));
  correction_.reserve(static_cast<std::size_t>(std::max(params_.node_capacity, 1)));
  node_scan_.reserve(static_cast<std::size_t>(std::max(params_.node_capacity, 1)));
  node_before_.reserve(static_cast<std::size_t>(std::max(params_.node_capacity, 1)));
  node_after_.reserve(static_cast<std::size_t>(std::max(params_.node_capacity, 1)));
  slots_.resize(kMaxMatchedSlots);
  points_.resize(kMaxMatchedSlots);
  submap_points_.resize(kMaxSubmapsPerScan);
  submap_ids_.resize(kMaxSubmapsPerScan);
}

void GraphMapper::reset() {
  graph_.clear();
  submaps_.clear();
  node_scan_.clear();
  node_before_.clear();
  node_after_.clear();
  trajectory_.clear();
  loop_edges_ = optimizations_ = refused_ = 0;
  in_flight_ = pending_ = false;
  work_last_ = -1;
}

Pose2 GraphMapper::corrected_pose(std::size_t i) const {
  const ScanPose& s = trajectory_[i];
  if (graph_.node_count() == 0) return s.T_online;
  const int n = s.node;
  const std::size_t un = static_cast<std::size_t>(n);
  if (s.scan == node_scan_[un]) return graph_.pose(n);
  Pose2 C = graph_.pose(n) * node_after_[un].inverse();
  if (n + 1 < graph_.node_count()) {
    const Pose2 C_next = graph_.pose(n + 1) * node_before_[un + 1].inverse();
    const double f = static_cast<double>(s.scan - node_scan_[un]) / static_cast<double>(node_scan_[un + 1] - node_scan_[un]);
    C = interpolate(C, C_next, std::clamp(f, 0.0, 1.0));
  }
  return C * s.T_online;
}

int GraphMapper::node_of_scan(std::uint64_t scan) const {
  const auto it = std::upper_bound(node_scan_.begin(), node_scan_.end(), scan);
  return std::max(0, static_cast<int>(it - node_scan_.begin()) - 1);
}

int GraphMapper::submap_of(std::uint64_t first_scan) const {
  const auto it = std::upper_bound(submaps_.begin(), submaps_.end(), first_scan,
                                   [](std::uint64_t s, const Submap& m) { return s < m.first_scan; });
  return std::max(0, static_cast<int>(it - submaps_.begin()) - 1);
}

Eigen::Matrix3d GraphMapper::motion_information(const Pose2& d) const {
  const double dist = std::hypot(d.x_m, d.y_m);
  const double st = params_.motion_sigma_floor_m + params_.motion_sigma_m_per_sqrt_m * std::sqrt(dist);
  const double sr = params_.motion_sigma_floor_rad + params_.motion_sigma_rad_per_sqrt_m * std::sqrt(dist) +
                    params_.motion_sigma_rad_per_rad * std::abs(d.th_rad);
  return Eigen::Vector3d(1.0 / (st * st), 1.0 / (st * st), 1.0 / (sr * sr)).asDiagonal();
}

GraphStep GraphMapper::after_scan(Localizer& loc, const LocalizationResult& r) {
  GraphStep step = record(loc, r);
  if (!wants_optimization()) return step;
  begin_optimization();
  solve();
  const GraphStep applied = apply_optimization(loc);
  step.optimized = applied.optimized;
  step.correction_m = applied.correction_m;
  step.correction_rad = applied.correction_rad;
  step.moved_features = applied.moved_features;
  step.chi2_before = applied.chi2_before;
  step.chi2_after = applied.chi2_after;
  return step;
}

GraphStep GraphMapper::record(Localizer& loc, const LocalizationResult& r) {
  GraphStep step;
  last_scan_ = loc.scans();
  const Pose2 T = r.T_map_base;
  const auto keep = [&](int node) {
    if (trajectory_.size() < trajectory_.capacity()) trajectory_.push_back({node, loc.scans(), T});
    else ++refused_;
  };
  if (!params_.enabled) {
    keep(0);  // no graph: the pose as estimated
    return step;
  }
  if (graph_.node_count() == 0) {
    const int n0 = graph_.add_node(T);
    node_scan_.push_back(loc.scans());
    node_before_.push_back(T);
    node_after_.push_back(T);
    submaps_.push_back({n0, 0});
    keep(n0);
    step.node = n0;
    return step;
  }
  const int last = graph_.node_count() - 1;
  const Pose2 d = between(graph_.pose(last), T);
  if (std::hypot(d.x_m, d.y_m) < params_.node_spacing_m && std::abs(d.th_rad) < params_.node_spacing_rad) {
    keep(last);
    return step;
  }
  const int k = graph_.add_node(T);
  if (k < 0) {
    keep(last);
    return step;
  }
  step.node = k;
  node_scan_.push_back(loc.scans());
  node_before_.push_back(T);
  node_after_.push_back(T);
  Eigen::Matrix3d W_motion = motion_information(d);
  if (params_.motion_from_covariance) {
    const Eigen::Matrix3d F = Eigen::Vector3d(params_.covariance_floor_m * params_.covariance_floor_m,
                                              params_.covariance_floor_m * params_.covariance_floor_m,
                                              params_.covariance_floor_rad * params_.covariance_floor_rad)
                                  .asDiagonal();
    const Eigen::Matrix3d M = edge_frame(T.th_rad);
    const Eigen::Matrix3d P = r.covariance + F;
    W_motion += M.transpose() * P.inverse() * M;
  }
  graph_.add_edge(last, k, d, W_motion);
  if (k - submaps_.back().anchor >= params_.submap_nodes) {
    if (submaps_.size() < submaps_.capacity()) submaps_.push_back({k, loc.scans()});
    else ++refused_;
  }
  keep(k);

  // The submaps this scan was matched to, by points.
  const int n = loc.matched_slots(slots_, points_);
  int ns = 0;
  for (int i = 0; i < n; ++i) {
    const MapFeature& f = loc.map().feature(slots_[static_cast<std::size_t>(i)]);
    if (!f.alive) continue;
    const int s = submap_of(f.first_scan);
    int j = 0;
    while (j < ns && submap_ids_[static_cast<std::size_t>(j)] != s) ++j;
    if (j == ns) {
      if (ns >= static_cast<int>(kMaxSubmapsPerScan)) continue;
      submap_ids_[static_cast<std::size_t>(ns)] = s;
      submap_points_[static_cast<std::size_t>(ns)] = 0;
      ++ns;
    }
    submap_points_[static_cast<std::size_t>(j)] += points_[static_cast<std::size_t>(i)];
  }
  const int current = static_cast<int>(submaps_.size()) - 1;
  bool loop_disagrees = false;
  for (int e = 0; e < params_.max_submap_edges && ns > 0; ++e) {
    int best = 0;
    for (int j = 1; j < ns; ++j)
      if (submap_points_[static_cast<std::size_t>(j)] > submap_points_[static_cast<std::size_t>(best)]) best = j;
    const int s = submap_ids_[static_cast<std::size_t>(best)];
    submap_ids_[static_cast<std::size_t>(best)] = submap_ids_[static_cast<std::size_t>(ns - 1)];
    submap_points_[static_cast<std::size_t>(best)] = submap_points_[static_cast<std::size_t>(ns - 1)];
    --ns;
    const Submap& sm = submaps_[static_cast<std::size_t>(s)];
    if (sm.anchor == k) continue;
    const std::uint64_t hi =
        s + 1 < static_cast<int>(submaps_.size()) ? submaps_[static_cast<std::size_t>(s) + 1].first_scan - 1 : ~std::uint64_t{0};
    Pose2 T_s;
    Eigen::Matrix3d info;
    int degenerate = 3;
    if (loc.match_submap(sm.first_scan, hi, T, T_s, info, degenerate) == 0) continue;
    const Pose2 moved = between(T, T_s);
    if (std::hypot(moved.x_m, moved.y_m) > params_.max_match_correction_m ||
        std::abs(moved.th_rad) > params_.max_match_correction_rad)
      continue;
    // The scan's information is on the pose in the map frame; the edge's error is in the
    // measurement's frame (turned by the node's heading).
    const Eigen::Matrix3d M = edge_frame(T_s.th_rad);
    const Eigen::Matrix3d I_scan = params_.submap_information_scale * (M.transpose() * info * M);
    // (I^-1 + S)^-1 written so that a singular I (an unconstrained direction) stays singular.
    const Eigen::Matrix3d S = Eigen::Vector3d(params_.submap_sigma_m * params_.submap_sigma_m,
                                              params_.submap_sigma_m * params_.submap_sigma_m,
                                              params_.submap_sigma_rad * params_.submap_sigma_rad)
                                  .asDiagonal();
    Eigen::Matrix3d W = I_scan * (Eigen::Matrix3d::Identity() + S * I_scan).inverse();
    W = 0.5 * (W + W.transpose());
    // The edge hangs from the submap's node nearest to the match: the one that saw that part of
    // the submap (a submap is not rigid over its length).
    const int end = s + 1 < static_cast<int>(submaps_.size()) ? submaps_[static_cast<std::size_t>(s) + 1].anchor : k;
    int from = sm.anchor;
    double best_d2 = std::numeric_limits<double>::infinity();
    for (int j = sm.anchor; j < end; ++j) {
      const double d2 = (graph_.pose(j).translation() - T_s.translation()).squaredNorm();
      if (d2 < best_d2) {
        best_d2 = d2;
        from = j;
      }
    }
    if (!graph_.add_edge(from, k, between(graph_.pose(from), T_s), W)) continue;
    ++step.edges;
    if (s <= current - params_.loop_submap_gap) {
      ++step.loop_edges;
      ++loop_edges_;
      if (std::hypot(moved.x_m, moved.y_m) > params_.loop_trigger_m || std::abs(moved.th_rad) > params_.loop_trigger_rad)
        loop_disagrees = true;
    }
  }
  if (loop_disagrees) pending_ = true;
  return step;
}

bool GraphMapper::begin_optimization() {
  if (in_flight_ || graph_.node_count() == 0) return false;
  work_ = graph_;
  work_last_ = graph_.node_count() - 1;
  work_scan_ = last_scan_;
  work_stats_ = {};
  in_flight_ = true;
  pending_ = false;
  return true;
}

void GraphMapper::solve() {
  if (work_last_ >= 0) work_stats_ = work_.optimize(params_.iterations);
}

GraphStep GraphMapper::apply_optimization(Localizer& loc) {
  GraphStep step;
  if (!in_flight_) return step;
  in_flight_ = false;
  const PoseGraphStats st = work_stats_;
  if (!st.solved) return step;
  ++optimizations_;
  step.optimized = true;
  step.chi2_before = st.chi2_before;
  step.chi2_after = st.chi2_after;
  const int node = graph_.node_count() - 1;  // the newest node: the pose's
  before_.clear();
  for (int i = 0; i < graph_.node_count(); ++i) before_.push_back(graph_.pose(i));
  // The solved nodes take their place; those made while it was solved move with the newest of
  // them (their chain to it is the estimate's own, as the pose's is).
  const std::size_t wl = static_cast<std::size_t>(work_last_);
  const Pose2 C_new = work_.pose(work_last_) * before_[wl].inverse();
  for (int i = 0; i < graph_.node_count(); ++i)
    graph_.set_pose(i, i <= work_last_ ? work_.pose(i) : C_new * before_[static_cast<std::size_t>(i)]);
  correction_.clear();
  for (int i = 0; i < graph_.node_count(); ++i)
    correction_.push_back(graph_.pose(i) * before_[static_cast<std::size_t>(i)].inverse());
  // Every part of a feature moves with the node nearest to it among those that made or saw the
  // feature (its first to its last scan): the node its part was placed from.
  FeatureMap& map = loc.mutable_map();
  const auto deform_map = [&](int from_node, bool count) {
    for (int slot = 0; slot < map.slot_count(); ++slot) {
      const MapFeature& f = map.feature(slot);
      if (!f.alive) continue;
      const int lo = node_of_scan(f.first_scan), hi = node_of_scan(f.last_scan);
      if (hi < from_node) continue;
      bool moves = false;
      for (int n = std::max(lo, from_node); n <= hi && !moves; ++n) {
        const Pose2& D = correction_[static_cast<std::size_t>(n)];
        moves = std::hypot(D.x_m, D.y_m) > 1e-5 || std::abs(D.th_rad) > 1e-6;
      }
      if (!moves) continue;
      map.deform(slot, [&](const Vec2& p) -> Pose2 {
        int best = lo;
        double best_d2 = std::numeric_limits<double>::infinity();
        for (int n = lo; n <= hi; ++n) {
          const double d2 = (before_[static_cast<std::size_t>(n)].translation() - p).squaredNorm();
          if (d2 < best_d2) {
            best_d2 = d2;
            best = n;
          }
        }
        return best >= from_node ? correction_[static_cast<std::size_t>(best)] : Pose2{};
      });
      if (count) ++step.moved_features;
    }
  };
  deform_map(0, true);
  const Pose2 D = between(before_[static_cast<std::size_t>(node)], graph_.pose(node));
  step.correction_m = std::hypot(D.x_m, D.y_m);
  step.correction_rad = std::abs(D.th_rad);
  const std::size_t un = static_cast<std::size_t>(node);
  const Pose2 pose_before = loc.pose();
  loc.set_pose(graph_.pose(node) * between(before_[un], pose_before));
  const bool deferred = loc.scans() != work_scan_;
  Pose2 D_pose;  // the pose's own correction (deferred applies)
  if (deferred) {
    Pose2 T_s;
    Eigen::Matrix3d info;
    int degenerate = 3;
    if (loc.match_submap(0, ~std::uint64_t{0}, loc.pose(), T_s, info, degenerate) > 0) loc.set_pose(T_s);
    D_pose = loc.pose() * pose_before.inverse();
    // The nodes made since it began, and what they placed, go with the pose: if the localizer
    // had moved itself part of the way meanwhile, the newest solved node's correction is too much.
    const Pose2 E = D_pose * C_new.inverse();
    if (node > work_last_ && (std::hypot(E.x_m, E.y_m) > 1e-4 || std::abs(E.th_rad) > 1e-5)) {
      for (int i = work_last_ + 1; i < graph_.node_count(); ++i) {
        graph_.set_pose(i, E * graph_.pose(i));
        correction_[static_cast<std::size_t>(i)] = E;  // on top of the first pass's
      }
      deform_map(work_last_ + 1, false);
      for (int i = work_last_ + 1; i < graph_.node_count(); ++i)
        correction_[static_cast<std::size_t>(i)] = graph_.pose(i) * before_[static_cast<std::size_t>(i)].inverse();
    }
  }
  // The newest node's scans so far were estimated in the frame before the correction, those to
  // come in the one after: its reference frame and its scans' estimates move to the latter.
  if (node_scan_[un] == loc.scans()) {
    node_after_[un] = loc.pose();  // made at this scan (after_scan)
  } else {
    node_after_[un] = graph_.pose(node) * between(before_[un], node_after_[un]);
    for (auto it = trajectory_.rbegin(); it != trajectory_.rend() && it->node == node; ++it)
      it->T_online = deferred ? D_pose * it->T_online : graph_.pose(node) * between(before_[un], it->T_online);
  }
  return step;
}

}  // namespace splam::core
