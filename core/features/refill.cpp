// Leftovers (not in the paper): points of a cluster that no feature took (pieces too small,
// over the cap or without enough LMedS inliers) covered anew by lines. Split-and-merge splits at
// the farthest point, which on clutter (1 deg beams over furniture) leaves runs of 1-2 point
// pieces although some 3 or more consecutive points lie on a line.
#include "core/features/extractor_internal.hpp"

namespace splam::core::extraction {

// Lines of min_points or more, each within RMS min(cap, refill_max_rms_sigmas * sigma), found by
// dynamic programming over the run b..e: the most points covered, then the fewest lines. Lines
// are up to refill_max_points long (the cost is linear in that); the leftover points of a
// cluster are few.
void ExtractionPass::refill_leftovers(int b, int e, int lo, int hi) {
  Workspace& w = w_;
  const FeatureParams& P = params_;
  if (P.refill_max_rms_sigmas <= 0.0 || e < b) return;
  // Lines may take up to min_points - 1 points of the features beside the run (lo..b-1 and
  // e+1..hi; a corner beam lies on both walls) but gain only the run's points.
  lo = std::max(lo, b - (P.min_points - 1));
  hi = std::min(hi, e + (P.min_points - 1));
  const int n = hi - lo + 1;
  if (n < P.min_points) return;
  Refill* best = w.refill.data();
  for (int k = 0; k <= n; ++k) best[k] = Refill{0, 0, -1};
  auto relax = [](Refill& to, int covered, int lines, int from) {
    if (covered > to.covered || (covered == to.covered && lines < to.lines)) to = Refill{covered, lines, from};
  };
  const int len_cap = std::max(P.min_points, P.refill_max_points);
  for (int k = 0; k < n; ++k) {  // best[k] is final here: every way into it starts before k
    relax(best[k + 1], best[k].covered, best[k].lines, -1);  // point k left out
    const int qb = lo + k;
    for (int len = P.min_points; len <= std::min(n - k, len_cap); ++len) {
      const int qe = qb + len - 1;
      const int gain = std::min(qe, e) - std::max(qb, b) + 1;
      if (gain <= 0) continue;
      const double sig = mean_sigma(qb, qe);
      if (line_of(qb, qe, nullptr, nullptr) <= std::min(max_rms(sig), P.refill_max_rms_sigmas * sig))
        relax(best[k + len], best[k].covered + gain, best[k].lines + 1, k);
    }
  }
  int nseg = 0;
  for (int k = n; k > 0;) {
    if (best[k].from < 0) {
      --k;
      continue;
    }
    w.refill_lines[nseg++] = {lo + best[k].from, lo + k - 1};
    k = best[k].from;
  }
  Feature f;
  for (int i = nseg - 1; i >= 0; --i)
    if (make_line(w.refill_lines[i][0], w.refill_lines[i][1], f)) push_feature(f);
}

}  // namespace splam::core::extraction
