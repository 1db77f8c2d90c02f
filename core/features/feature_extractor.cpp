#include "core/features/feature_extractor.hpp"

#include "core/features/extractor_internal.hpp"

// Where this departs from the paper's text (section 3), and why:
// - Clustering uses the exact distance |Pa Pb| and C1 from the actual angle between the two
//   beams (invalid beams between them widen it), not the paper's simplification r_ab ~ |ra - rb|,
//   which would join points at equal range far apart across a gap.
// - Split-and-merge thresholds grow with the range noise (sigma(r)); the paper gives no values.
// - "Runs of short non-collinear pieces are curves" is kept (lambda_min = curve_min_run), and a
//   long piece with a significant, visible curvature is a curve too: a circle of 3 m radius
//   splits into pieces longer than any useful D_min, which the paper's rule would call lines.
// - LMedS on lines runs only when the least-squares line shows an outlier (a residual above
//   lmeds_trigger_sigmas * sigma): on clean pieces both give the same line and this saves time.
// - The paper's correction of curves ("move the points with larger residuals, a distance
//   heuristically selected, toward the B-spline") is taken as: residuals beyond
//   curve_lmeds_clamp_sigmas robust sigmas (from the median of squared residuals) are pulled in
//   to that distance, and the fit is repeated (curve_lmeds_iterations times).
// - Points of a cluster that no feature took (refill_leftovers, refill_max_rms_sigmas > 0) are
//   segmented again, optimally rather than at the farthest point: on clutter seen with 1 deg beams
//   the paper's split leaves runs of 1-2 point pieces where 3 or more points do lie on a line.

namespace splam::core {

using extraction::ExtractionPass;

FeatureExtractor::FeatureExtractor(const FeatureParams& params)
    : params_(params), ws_(std::make_unique<Workspace>()) {}
FeatureExtractor::~FeatureExtractor() = default;

double FeatureExtractor::sigma_m(double range_m) const { return extraction::range_sigma(params_, range_m); }

ExtractStatus FeatureExtractor::extract(const LaserScan& scan, FeatureSet& out) {
  return extract(scan, Pose2{}, out);
}

ExtractStatus FeatureExtractor::extract(const LaserScan& scan, const Pose2& motion, FeatureSet& out) {
  return extract(scan, motion, Pose2{}, out);
}

ExtractStatus FeatureExtractor::extract(const LaserScan& scan, const Pose2& motion, const Pose2& odd_sweep,
                                        FeatureSet& out) {
  out.count = 0;
  out.point_count = 0;
  out.dropped = 0;
  out.stamp_ns = scan.stamp_ns;
  const int nb = static_cast<int>(scan.beam_count);
  if (nb <= 0 || nb > static_cast<int>(kMaxBeams) || scan.geometry.angle_step_rad == 0.0 ||
      !std::isfinite(scan.geometry.angle_step_rad) || !std::isfinite(scan.geometry.angle_min_rad))
    return ExtractStatus::kBadGeometry;
  const double r_lo = std::max(params_.min_range_m, scan.geometry.range_min_m);
  const double r_hi = scan.geometry.range_max_m > 0.0 ? std::min(params_.max_range_m, scan.geometry.range_max_m)
                                                      : params_.max_range_m;
  const bool skew = motion.x_m != 0.0 || motion.y_m != 0.0 || motion.th_rad != 0.0;
  // Interlaced sweeps: the frame halfway, H with H * H = odd_sweep (first order); even beams go
  // through inv(H), odd ones through H. Unchanged mean pose, so the scan's time still applies.
  const bool interlaced = odd_sweep.x_m != 0.0 || odd_sweep.y_m != 0.0 || odd_sweep.th_rad != 0.0;
  const Pose2 half = interpolate(Pose2{}, odd_sweep, 0.5);
  const Pose2 half_inv = half.inverse();
  int np = 0;
  Workspace& w = *ws_;
  for (int i = 0; i < nb; ++i) {
    const double r = scan.range_m[i];
    // Free: nothing hit, or a return past the range used (the URG codes one past dmax kBeamOutOfRange).
    w.beam_free[i] = scan.code[i] == kBeamNoReturn ||
                     ((scan.code[i] == kBeamValid || scan.code[i] == kBeamOutOfRange) && r > r_hi);
    if (scan.code[i] != kBeamValid) continue;
    if (!(r >= r_lo && r <= r_hi)) continue;
    const double a = scan.geometry.angle(static_cast<std::size_t>(i));
    Vec2 p(r * std::cos(a), r * std::sin(a));
    if (skew) {
      // The sensor moved while it swept: beam i was taken at the pose interpolated at its time.
      const double s = nb > 1 ? static_cast<double>(i) / (nb - 1) : 0.0;
      p = interpolate(Pose2{}, motion, s).transform(p);
    }
    if (interlaced) p = (i % 2 != 0 ? half : half_inv).transform(p);
    out.points[np] = p;
    out.point_beam[np] = static_cast<std::int16_t>(i);
    out.point_range_m[np] = static_cast<float>(r);
    ++np;
  }
  out.point_count = np;
  w.have_rays = true;
  w.angle_min_rad = scan.geometry.angle_min_rad;
  w.angle_step_rad = scan.geometry.angle_step_rad;
  w.free_range_m = r_hi;
  const ExtractStatus st = extract_from_points(nb, scan.sequence, out);
  w.have_rays = false;
  return st;
}

// The steps of section 3, in order; each is one file (extractor_internal.hpp).
ExtractStatus FeatureExtractor::extract_from_points(int beam_count, std::uint64_t sequence, FeatureSet& out) {
  Workspace& w = *ws_;
  out.count = 0;
  out.dropped = 0;
  const int np = out.point_count;
  if (beam_count <= 0 || beam_count > static_cast<int>(kMaxBeams) || np > beam_count)
    return ExtractStatus::kBadGeometry;
  w.beam_count = beam_count;
  ExtractionPass pass(params_, w, out, beam_count, sequence);
  pass.index_points();
  const int nclusters = pass.find_clusters();  // first segmentation
  for (int c = 0; c < nclusters; ++c) {
    const auto [b, e] = w.clusters[static_cast<std::size_t>(c)];
    pass.begin_cluster(b);
    int npieces = pass.split(b, e);  // second segmentation
    npieces = pass.merge(npieces);
    npieces = pass.absorb_small_pieces(npieces);
    pass.classify_pieces(npieces);  // curve candidates
    pass.link_pieces(npieces);
    pass.emit_runs(npieces);  // lines and curves
    pass.end_cluster(b, e);   // leftovers refilled
  }
  locate_wall_ends(out);
  return pass.status();
}

namespace extraction {

void ExtractionPass::index_points() {
  Workspace& w = w_;
  const int np = out_.point_count;
  const Vec2* pts = pts_;
  std::fill(w.beam_point.begin(), w.beam_point.begin() + beam_count_, -1);
  for (int k = 0; k < np; ++k) w.beam_point[out_.point_beam[k]] = k;
  w.prefix[0] = Moments{};
  for (int k = 0; k < np; ++k) {
    Moments m = w.prefix[k];
    const double x = pts[k].x(), y = pts[k].y();
    const double sg = sigma_m(range_of(k));
    m.n += 1; m.x += x; m.y += y; m.xx += x * x; m.yy += y * y; m.xy += x * y; m.s2 += sg * sg;
    w.prefix[k + 1] = m;
  }
}

}  // namespace extraction

}  // namespace splam::core
