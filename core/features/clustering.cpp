// First segmentation (paper section 3): Dietmayer clustering of the scan's points in beam order.
#include "core/features/extractor_internal.hpp"

namespace splam::core::extraction {

// A cluster ends where |p_a p_b| > C0 + C1 * min(r_a, r_b), or after too many beams without a
// point; clusters of fewer than min_points points are dropped.
int ExtractionPass::find_clusters() {
  Workspace& w = w_;
  const FeatureParams& P = params_;
  const FeatureSet& out = out_;
  const Vec2* pts = pts_;
  const int np = out.point_count;
  int nclusters = 0;
  int cb = 0;
  for (int k = 1; k <= np; ++k) {
    bool cut = k == np;
    if (!cut) {
      const Vec2& a = pts[k - 1];
      const Vec2& bpt = pts[k];
      // C1 from the actual angle between the two points (invalid beams between them widen it).
      const double cos_dphi = std::clamp(a.dot(bpt) / (a.norm() * bpt.norm()), -1.0, 1.0);
      const double c1 = std::sqrt(2.0 * (1.0 - cos_dphi));
      cut = (bpt - a).norm() > P.cluster_c0_m + c1 * std::min(range_of(k - 1), range_of(k)) ||
            out.point_beam[k] - out.point_beam[k - 1] > P.cluster_max_gap_beams + 1;
    }
    if (!cut) continue;
    const int ce = k - 1;
    const int cluster_b = cb;
    cb = k;
    if (ce - cluster_b + 1 < P.min_points) continue;
    w.clusters[static_cast<std::size_t>(nclusters++)] = {cluster_b, ce};
  }
  return nclusters;
}

}  // namespace splam::core::extraction
