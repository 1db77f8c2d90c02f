// Pose correction (localizer.hpp, step 5): robust Gauss-Newton, point to curve (and wall end to
// end mark), of the associated features onto their map curves, seeded by the prediction; the
// directions the matches leave unconstrained keep the prediction. Around it: association again
// after a large correction, the heading hypothesis checked, the acceptance bounds, submap matches.
#include <Eigen/Eigenvalues>
#include <algorithm>
#include <cmath>
#include <limits>

#include "core/localization/localizer_internal.hpp"

namespace splam::core {

using localization::perp;

int Localizer::match_from(const FeatureSet& fs, const Pose2& seed, Pose2& T_est, Eigen::Matrix3d& H, double& rms,
                          int& degenerate) {
  prepare_observations(fs, seed, true);
  associate();
  return solve_pose(seed, T_est, H, rms, degenerate);
}

int Localizer::match_submap(std::uint64_t first_lo, std::uint64_t first_hi, const Pose2& seed, Pose2& T_out,
                            Eigen::Matrix3d& information_out, int& degenerate) {
  information_out.setZero();
  T_out = seed;
  degenerate = 3;
  if (current_fs_ == nullptr || !initialized_) return 0;
  // The main solve's state is kept: this is a side computation.
  const Pose2 prior_T = prior_T_;
  const Eigen::Matrix3d prior_info = prior_info_s_, info_s = info_s_, Pc = Pc_;
  const int support = last_support_;
  prior_T_ = seed;
  prior_info_s_.setZero();
  assoc_first_lo_ = first_lo;
  assoc_first_hi_ = first_hi;
  Eigen::Matrix3d H;
  double rms = 0.0;
  int matched = match_from(*current_fs_, seed, T_out, H, rms, degenerate);
  matched = reassociate(*current_fs_, seed, matched, T_out, H, rms, degenerate);
  const double L = params_.rotation_scale_m;
  const Eigen::Matrix3d D = Eigen::Vector3d(1.0, 1.0, L).asDiagonal();
  information_out = D * info_s_ * D;
  assoc_first_lo_ = 0;
  assoc_first_hi_ = ~std::uint64_t{0};
  prior_T_ = prior_T;
  prior_info_s_ = prior_info;
  info_s_ = info_s;
  Pc_ = Pc;
  last_support_ = support;
  if (!acceptable(matched, degenerate, seed, T_out)) {
    information_out.setZero();
    T_out = seed;
    return 0;
  }
  return matched;
}

int Localizer::reassociate(const FeatureSet& fs, Pose2 seed, int matched, Pose2& T_est, Eigen::Matrix3d& H,
                           double& rms, int& degenerate) {
  // A large correction means the association was made far from the truth: associate again at
  // the corrected pose and solve once more from there.
  for (int round = 1; round < params_.association_rounds && matched >= params_.min_matches; ++round) {
    const Pose2 c_last = between(seed, T_est);
    if (std::hypot(c_last.x_m, c_last.y_m) < params_.reassociate_m && std::abs(c_last.th_rad) < params_.reassociate_rad) break;
    seed = T_est;
    matched = match_from(fs, seed, T_est, H, rms, degenerate);
  }
  return matched;
}

bool Localizer::acceptable(int matched, int degenerate, const Pose2& seed, const Pose2& T_est) const {
  const Pose2 corr = between(seed, T_est);
  return matched >= params_.min_matches && degenerate < 3 && std::hypot(corr.x_m, corr.y_m) <= params_.max_correction_m &&
         std::abs(corr.th_rad) <= params_.max_correction_rad;
}

int Localizer::recheck_heading(const FeatureSet& fs, const Pose2& T_pred, int matched_points, Pose2& T_est,
                               Eigen::Matrix3d& H, double& rms, int& degenerate) {
  // A large heading correction is either the odometry's error (real logs turn badly) or a wrong
  // basin (points slid onto neighbouring walls). Both hypotheses are solved and the one that puts
  // more points on the map wins; a tie keeps the smaller correction.
  if (params_.recheck_rotation_rad > 0.0 && matched_points >= params_.min_matches &&
      std::abs(wrap_angle(T_est.th_rad - T_pred.th_rad)) > params_.recheck_rotation_rad) {
    const Pose2 T_a = T_est;
    const int support_a = last_support_;
    Pose2 T_b = T_pred;
    Eigen::Matrix3d H_b;
    double rms_b = 0.0;
    int degenerate_b = 3;
    lock_rotation_ = true;
    int matched_b = match_from(fs, T_pred, T_b, H_b, rms_b, degenerate_b);
    lock_rotation_ = false;
    // Free the heading again from the locked solution (it may still turn a little).
    if (matched_b >= params_.min_matches) matched_b = solve_pose(T_b, T_b, H_b, rms_b, degenerate_b);
    const int support_b = last_support_;
    const bool keep_b = matched_b >= params_.min_matches &&
                        std::abs(wrap_angle(T_b.th_rad - T_pred.th_rad)) < std::abs(wrap_angle(T_a.th_rad - T_pred.th_rad)) &&
                        static_cast<double>(support_b) >= params_.recheck_support_ratio * support_a;
    if (keep_b) {
      T_est = T_b;
      H = H_b;
      rms = rms_b;
      degenerate = degenerate_b;
      matched_points = matched_b;
    } else {
      matched_points = match_from(fs, T_a, T_est, H, rms, degenerate);
    }
  }
  return matched_points;
}

int Localizer::solve_pose(const Pose2& T_pred, Pose2& T_est, Eigen::Matrix3d& H_out, double& rms, int& degenerate) {
  Workspace& w = *ws_;
  const FeatureSet& fs = *current_fs_;
  // Points of the associated observations, thinned evenly to the budget.
  int total = 0;
  for (int oi = 0; oi < w.obs_count; ++oi) {
    const Observation& o = w.obs[static_cast<std::size_t>(oi)];
    if (o.assoc_count == 0) continue;
    const Feature& f = fs.items[static_cast<std::size_t>(o.feature)];
    total += f.last_point - f.first_point + 1;
  }
  const double stride = std::max(1.0, static_cast<double>(total) / params_.max_points);
  w.point_count = 0;
  double next = 0.0;
  int idx = 0;
  for (int oi = 0; oi < w.obs_count; ++oi) {
    const Observation& o = w.obs[static_cast<std::size_t>(oi)];
    if (o.assoc_count == 0) continue;
    const Feature& f = fs.items[static_cast<std::size_t>(o.feature)];
    for (int k = f.first_point; k <= f.last_point; ++k, ++idx) {
      if (idx < next) continue;
      next += stride;
      if (w.point_count >= params_.max_points) break;
      Workspace::SolverPoint& sp = w.points[static_cast<std::size_t>(w.point_count++)];
      sp.p_base = params_.T_base_laser.transform(fs.points[static_cast<std::size_t>(k)]);
      // Beams sample a wall every r * dphi: a point far away stands for more wall (and constrains
      // the heading more) than one nearby; equal weight per beam lets near clutter dominate.
      sp.w_range = params_.range_weight_ref_m > 0.0
                       ? std::clamp(fs.points[static_cast<std::size_t>(k)].norm() / params_.range_weight_ref_m,
                                    params_.range_weight_min, params_.range_weight_max)
                       : 1.0;
      sp.obs = oi;
      sp.seg.fill(-1);
      sp.assoc = -1;
    }
  }

  // Located wall ends of the associated observations (end_weight > 0).
  w.end_count = 0;
  if (params_.end_weight > 0.0) {
    for (int oi = 0; oi < w.obs_count; ++oi) {
      const Observation& o = w.obs[static_cast<std::size_t>(oi)];
      if (o.assoc_count == 0) continue;
      const Feature& f = fs.items[static_cast<std::size_t>(o.feature)];
      for (int side = 0; side < 2; ++side) {
        if (!(f.end_sigma_m[side] > 0.0f)) continue;
        Vec2 q, t_out;
        feature_end(f, side, q, t_out);
        Workspace::SolverEnd& se = w.ends[static_cast<std::size_t>(w.end_count++)];
        se.p_base = params_.T_base_laser.transform(f.end_point[static_cast<std::size_t>(side)]);
        se.out_base = params_.T_base_laser.transform(t_out) - params_.T_base_laser.translation();
        se.var_m2 = static_cast<double>(f.end_sigma_m[side]) * f.end_sigma_m[side];
        se.obs = oi;
      }
    }
  }

  T_est = T_pred;
  double gate = params_.point_gate_m;
  const double L = params_.rotation_scale_m;
  Eigen::Matrix3d H = Eigen::Matrix3d::Zero();
  int matched = 0;
  rms = 0.0;
  degenerate = 0;
  for (int it = 0; it < params_.iterations; ++it) {
    H.setZero();
    Eigen::Matrix3d H_geo = Eigen::Matrix3d::Zero();
    Eigen::Vector3d g = Eigen::Vector3d::Zero();
    double ss = 0.0, wsum = 0.0;
    matched = 0;
    int support = 0;
    const double c = std::cos(T_est.th_rad), s = std::sin(T_est.th_rad);
    const Vec2 t(T_est.x_m, T_est.y_m);
    for (int pi = 0; pi < w.point_count; ++pi) {
      Workspace::SolverPoint& sp = w.points[static_cast<std::size_t>(pi)];
      const Observation& o = w.obs[static_cast<std::size_t>(sp.obs)];
      const Vec2 pm(t.x() + c * sp.p_base.x() - s * sp.p_base.y(), t.y() + s * sp.p_base.x() + c * sp.p_base.y());
      FeatureClosest best;
      best.distance_m = std::numeric_limits<double>::infinity();
      int best_a = -1;
      for (int ai = 0; ai < o.assoc_count; ++ai) {
        const FeatureClosest cl = am_->closest(o.assoc[static_cast<std::size_t>(ai)].slot, pm, sp.seg[static_cast<std::size_t>(ai)]);
        sp.seg[static_cast<std::size_t>(ai)] = cl.segment;
        if (cl.distance_m < best.distance_m) {
          best = cl;
          best_a = ai;
        }
      }
      sp.assoc = -1;
      if (best_a < 0 || best.at_end != 0) continue;  // past the map curve's end: no information
      const double r = best.normal.dot(pm - best.point);
      const double ar = std::abs(r);
      support += ar < params_.support_m ? 1 : 0;
      if (ar > gate) continue;
      sp.assoc = best_a;
      // Established map features anchor the pose; young ones (possibly clutter or placed while
      // drifting) count less.
      const int slot = o.assoc[static_cast<std::size_t>(best_a)].slot;
      const double obs_n = params_.young_by_part ? am_->observations_at(slot, best.segment)
                                                 : static_cast<double>(am_->feature(slot).observations);
      const double conf = obs_n / (obs_n + params_.young_feature_observations);
      const double wgt_geo = (ar <= params_.huber_m ? 1.0 : params_.huber_m / ar) * sp.w_range;
      const double wgt = conf * wgt_geo;
      const Eigen::Vector3d J(best.normal.x(), best.normal.y(), best.normal.dot(perp(pm - t)) / L);
      H.noalias() += wgt * J * J.transpose();
      H_geo.noalias() += wgt_geo * J * J.transpose();
      g.noalias() += wgt * r * J;
      ss += wgt * r * r;
      wsum += wgt;
      ++matched;
    }
    last_support_ = support;
    if (matched < 3) break;
    // Wall ends against the map's marks (information in m^-2, not in points).
    Eigen::Matrix3d H_end = Eigen::Matrix3d::Zero();
    Eigen::Vector3d g_end = Eigen::Vector3d::Zero();
    const double end_gate = std::max(params_.end_gate_min_m, std::min(params_.end_gate_m, gate));
    for (int ei = 0; ei < w.end_count; ++ei) {
      const Workspace::SolverEnd& se = w.ends[static_cast<std::size_t>(ei)];
      const Observation& o = w.obs[static_cast<std::size_t>(se.obs)];
      const Vec2 pm(t.x() + c * se.p_base.x() - s * se.p_base.y(), t.y() + s * se.p_base.x() + c * se.p_base.y());
      const Vec2 out_m(c * se.out_base.x() - s * se.out_base.y(), s * se.out_base.x() + c * se.out_base.y());
      const EndMark* mark = nullptr;
      double best = end_gate;
      for (int ai = 0; ai < o.assoc_count; ++ai) {
        const int slot = o.assoc[static_cast<std::size_t>(ai)].slot;
        const int k = am_->find_mark(slot, pm, out_m, end_gate);
        if (k < 0) continue;
        const EndMark& m = am_->feature(slot).marks[static_cast<std::size_t>(k)];
        const double d = (m.p - pm).norm();
        if (d <= best) {
          best = d;
          mark = &m;
        }
      }
      if (!mark) continue;
      const double r = mark->out.dot(pm - mark->p);
      const double sigma = std::sqrt(se.var_m2 + (params_.end_scatter ? mark->variance_m2() : 1.0 / mark->weight));
      const double k_h = params_.end_huber_sigmas * sigma;
      const double wgt = params_.end_weight / (sigma * sigma) * (std::abs(r) <= k_h ? 1.0 : k_h / std::abs(r));
      const Eigen::Vector3d J(mark->out.x(), mark->out.y(), mark->out.dot(perp(pm - t)) / L);
      H_end.noalias() += wgt * J * J.transpose();
      g_end.noalias() += wgt * r * J;
    }
    rms = std::sqrt(ss / std::max(wsum, 1e-9));
    // Solve in the directions the matches constrain; the others keep the prediction. The
    // prediction also enters as a prior (odometry is precise over one scan): the MAP estimate.
    // Degeneracy is judged on the geometry (robust weights only), not on the feature ages.
    // Points are not independent (map and model errors are shared along a wall): their
    // information is capped at that of independent_points points of point_sigma_m.
    const double info = 1.0 / (params_.point_sigma_m * params_.point_sigma_m *
                               std::max(1.0, wsum / params_.independent_points));
    // The ends in the points' units (what that many points would tell).
    H.noalias() += H_end / info;
    g.noalias() += g_end / info;
    H_geo.noalias() += H_end / info;
    Eigen::SelfAdjointEigenSolver<Eigen::Matrix3d> es(H_geo);
    const Eigen::Vector3d lam = es.eigenvalues();
    const Eigen::Matrix3d V = es.eigenvectors();
    Eigen::Matrix3d Pc = Eigen::Matrix3d::Zero();  // projector on the constrained directions
    degenerate = 0;
    for (int k = 0; k < 3; ++k) {
      if (lam(k) < params_.degenerate_eig) {
        ++degenerate;
        continue;
      }
      Pc += V.col(k) * V.col(k).transpose();
    }
    const Eigen::Matrix3d Hc = Pc * H * Pc;
    const Eigen::Vector3d gc = Pc * g;
    const Eigen::Vector3d e(T_est.x_m - prior_T_.x_m, T_est.y_m - prior_T_.y_m,
                            L * wrap_angle(T_est.th_rad - prior_T_.th_rad));
    Eigen::Matrix3d A = info * Hc + prior_info_s_;
    Eigen::Vector3d b = info * gc + prior_info_s_ * e;
    if (prior_info_s_.isZero()) {  // no prior: plain Gauss-Newton in the constrained subspace
      A = Hc + (Eigen::Matrix3d::Identity() - Pc);
      b = gc;
    }
    if (lock_rotation_) {  // the heading hypothesis of the prediction: translation only
      A.row(2).setZero();
      A.col(2).setZero();
      A(2, 2) = 1.0;
      b(2) = 0.0;
    }
    const Eigen::Vector3d dx = -A.ldlt().solve(b);
    info_s_ = info * Hc + prior_info_s_;
    Pc_ = Pc;
    T_est.x_m += dx(0);
    T_est.y_m += dx(1);
    T_est.th_rad = wrap_angle(T_est.th_rad + dx(2) / L);
    gate = std::max(params_.point_gate_min_m, std::min(gate, 4.0 * rms + 0.02));
    if (std::hypot(dx(0), dx(1)) < params_.converge_m && std::abs(dx(2) / L) < params_.converge_rad && it > 0) break;
  }
  H_out = H;
  // Matched points per association, for the map update.
  for (int oi = 0; oi < w.obs_count; ++oi)
    for (int ai = 0; ai < w.obs[static_cast<std::size_t>(oi)].assoc_count; ++ai)
      w.obs[static_cast<std::size_t>(oi)].assoc[static_cast<std::size_t>(ai)].points = 0;
  for (int pi = 0; pi < w.point_count; ++pi) {
    const Workspace::SolverPoint& sp = w.points[static_cast<std::size_t>(pi)];
    if (sp.assoc >= 0) w.obs[static_cast<std::size_t>(sp.obs)].assoc[static_cast<std::size_t>(sp.assoc)].points++;
  }
  return matched;
}

}  // namespace splam::core
