// Curve candidates (paper section 3): runs of short non-collinear pieces are curves
// (lambda_min = curve_min_run), and so are long pieces that together bend visibly. Here each
// piece is classified and each junction judged; fitting.cpp makes the runs lines or curves.
#include "core/features/extractor_internal.hpp"

namespace splam::core::extraction {

// A parabola in the run's line frame: its sagitta over the run and that sagitta's standard error.
Bend ExtractionPass::run_bend(int b, int e) const {
  const Vec2* pts = pts_;
  Bend out_bend;
  const int m = e - b + 1;
  if (m < 8) return out_bend;
  Vec2 c, d;
  line_of(b, e, &c, &d);
  const Vec2 nrm(-d.y(), d.x());
  double S[5] = {0, 0, 0, 0, 0}, T[3] = {0, 0, 0}, syy = 0.0;
  double xmin = 1e300, xmax = -1e300;
  for (int k = b; k <= e; ++k) {
    const double x = (pts[k] - c).dot(d), y = (pts[k] - c).dot(nrm);
    const double x2 = x * x;
    S[0] += 1; S[1] += x; S[2] += x2; S[3] += x2 * x; S[4] += x2 * x2;
    T[0] += y; T[1] += x * y; T[2] += x2 * y;
    syy += y * y;
    xmin = std::min(xmin, x);
    xmax = std::max(xmax, x);
  }
  // Normal matrix of y = q0 + q1 x + q2 x^2; its inverse by cofactors (3x3, symmetric).
  const double a00 = S[0], a01 = S[1], a02 = S[2], a11 = S[2], a12 = S[3], a22 = S[4];
  const double c00 = a11 * a22 - a12 * a12, c01 = a02 * a12 - a01 * a22, c02 = a01 * a12 - a02 * a11;
  const double c11 = a00 * a22 - a02 * a02, c12 = a01 * a02 - a00 * a12, c22 = a00 * a11 - a01 * a01;
  const double det = a00 * c00 + a01 * c01 + a02 * c02;
  if (!(std::abs(det) > 1e-300)) return out_bend;
  const double q0 = (c00 * T[0] + c01 * T[1] + c02 * T[2]) / det;
  const double q1 = (c01 * T[0] + c11 * T[1] + c12 * T[2]) / det;
  const double q2 = (c02 * T[0] + c12 * T[1] + c22 * T[2]) / det;
  const double sse = std::max(0.0, syy - (q0 * T[0] + q1 * T[1] + q2 * T[2]));
  const double s2 = sse / std::max(1, m - 3);
  const double var_q2 = s2 * c22 / det;
  const double half = 0.5 * (xmax - xmin);
  out_bend.sagitta_m = std::abs(q2) * half * half;
  out_bend.se_m = std::sqrt(std::max(0.0, var_q2)) * half * half;
  return out_bend;
}

bool ExtractionPass::run_curved(int b, int e) const {
  const FeatureParams& P = params_;
  const Bend bd = run_bend(b, e);
  return bd.sagitta_m >= P.curve_min_sagitta_m && bd.sagitta_m >= P.curve_t_min * bd.se_m;
}

bool ExtractionPass::run_bent(int b, int e) const {
  const FeatureParams& P = params_;
  const Bend bd = run_bend(b, e);
  return bd.sagitta_m >= P.curve_min_sagitta_weak_m && bd.sagitta_m >= P.curve_t_weak * bd.se_m;
}

// A long piece known to be straight (small sagitta, well measured) is never part of a curve.
bool ExtractionPass::run_straight(int b, int e) const {
  const FeatureParams& P = params_;
  const Bend bd = run_bend(b, e);
  return bd.sagitta_m < P.curve_min_sagitta_m && bd.se_m < 0.5 * P.curve_min_sagitta_m;
}

void ExtractionPass::classify_pieces(int npieces) {
  Workspace& w = w_;
  const FeatureParams& P = params_;
  const Vec2* pts = pts_;
  for (int i = 0; i < npieces; ++i) {
    Piece& pc = w.pieces[i];
    pc.is_long = (pts[pc.e] - pts[pc.b]).norm() >= P.curve_min_segment_m;
    pc.straight = pc.is_long && run_straight(pc.b, pc.e);
    pc.bent = pc.is_long && !pc.straight && run_bent(pc.b, pc.e);
    if (pc.e > pc.b) {
      line_of(pc.b, pc.e, nullptr, &pc.dir);
      if ((pts[pc.e] - pts[pc.b]).dot(pc.dir) < 0.0) pc.dir = -pc.dir;
    }
  }
}

void ExtractionPass::link_pieces(int npieces) {
  Workspace& w = w_;
  const FeatureParams& P = params_;
  const Vec2* pts = pts_;
  for (int i = 0; i + 1 < npieces; ++i) {
    Piece& a = w.pieces[i];
    const Piece& b = w.pieces[i + 1];
    // A jump: against the noise and against the spacing of the points on either side.
    const double jump = (pts[b.b] - pts[a.e]).norm();
    const double spacing = std::max(a.e > a.b ? (pts[a.e] - pts[a.e - 1]).norm() : 0.0,
                                    b.e > b.b ? (pts[b.b + 1] - pts[b.b]).norm() : 0.0);
    const double jump_max = std::max({P.curve_max_jump_m, P.curve_max_jump_sigmas * sigma_m(range_of(a.e)),
                                      P.curve_max_jump_spacings * spacing});
    const double turn = std::abs(std::atan2(a.dir.x() * b.dir.y() - a.dir.y() * b.dir.x(), a.dir.dot(b.dir)));
    // Short pieces join each other (the paper's rule); a long piece joins only when it bends
    // itself, and two long pieces only at a gentle turn.
    bool link = false;
    if (!a.is_long && !b.is_long) link = true;
    else if (!a.is_long) link = b.bent;
    else if (!b.is_long) link = a.bent;
    else link = !a.straight && !b.straight &&
                ((a.bent && b.bent) ||
                 (turn < P.curve_max_junction_turn_rad && (a.bent || b.bent || run_bent(a.b, b.e))));
    a.link_next = jump <= jump_max && link;
  }
}

}  // namespace splam::core::extraction
