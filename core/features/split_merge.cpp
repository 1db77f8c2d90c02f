// Second segmentation (paper section 3): split-and-merge (Pavlidis and Horowitz) of one cluster
// into pieces, each close to a line; then pieces too small to be a feature joined to a neighbour.
#include "core/features/extractor_internal.hpp"

namespace splam::core::extraction {

// Split at the farthest point from the chord while it lies beyond the threshold (explicit stack,
// pieces come out in order).
int ExtractionPass::split(int cluster_b, int ce) {
  Workspace& w = w_;
  const FeatureParams& P = params_;
  const Vec2* pts = pts_;
  int npieces = 0, top = 0;
  w.stack[top++] = {cluster_b, ce};
  while (top > 0) {
    const auto [b, e] = w.stack[--top];
    int split_at = -1;
    if (e - b >= 3) {
      const Vec2 a = pts[b];
      const Vec2 ch = pts[e] - a;
      const double len = ch.norm();
      double worst = 0.0;
      for (int j = b + 1; j < e; ++j) {
        const Vec2 r = pts[j] - a;
        const double dist = len > 0.0 ? std::abs(ch.x() * r.y() - ch.y() * r.x()) / len : r.norm();
        const double excess = dist - (P.split_threshold_m + P.split_noise_sigmas * sigma_m(range_of(j)));
        if (excess > worst) {
          worst = excess;
          split_at = j;
        }
      }
    }
    if (split_at > 0 && top + 2 <= kMaxPieces) {
      // The split point starts the second piece; right half pushed first so the left pops first.
      w.stack[top++] = {split_at, e};
      w.stack[top++] = {b, split_at - 1};
    } else {
      w.pieces[npieces++] = Piece{b, e, false, false};
    }
  }
  return npieces;
}

// Adjacent nearly collinear pieces merge (the union's line fits at noise level).
int ExtractionPass::merge(int npieces) {
  Workspace& w = w_;
  const FeatureParams& P = params_;
  int merged = 0;
  for (int i = 0; i < npieces; ++i) {
    if (merged > 0) {
      Piece& prev = w.pieces[merged - 1];
      const Piece& cur = w.pieces[i];
      const double rms = line_of(prev.b, cur.e, nullptr, nullptr);
      const double mid_range = 0.5 * (range_of(prev.b) + range_of(cur.e));
      if (rms <= P.merge_threshold_m + P.merge_noise_sigmas * sigma_m(mid_range)) {
        prev.e = cur.e;
        continue;
      }
    }
    w.pieces[merged++] = w.pieces[i];
  }
  return merged;
}

// A piece too small to be a feature (a beam at a corner or between two splits, common with
// 1 deg beams) joins the neighbour whose union's line fits best, when it fits within
// small_piece_max_rms_sigmas * sigma and the feature cap. Not in the paper, whose dense scans
// rarely leave such pieces; off (0) by default.
int ExtractionPass::absorb_small_pieces(int npieces) {
  Workspace& w = w_;
  const FeatureParams& P = params_;
  if (P.small_piece_max_rms_sigmas > 0.0) {
    bool changed = true;
    while (changed && npieces > 1) {
      changed = false;
      for (int i = 0; i < npieces; ++i) {
        const Piece& cur = w.pieces[i];
        if (cur.e - cur.b + 1 >= P.min_points) continue;
        double best = 1e300;
        int with = -1;
        for (int q : {i - 1, i + 1}) {
          if (q < 0 || q >= npieces) continue;
          const int b = std::min(cur.b, w.pieces[q].b), e = std::max(cur.e, w.pieces[q].e);
          const double rms = line_of(b, e, nullptr, nullptr);
          const double sig = mean_sigma(b, e);
          if (rms <= std::min(max_rms(sig), P.small_piece_max_rms_sigmas * sig) && rms < best) {
            best = rms;
            with = q;
          }
        }
        if (with < 0) continue;
        Piece& tgt = w.pieces[with];
        tgt.b = std::min(tgt.b, cur.b);
        tgt.e = std::max(tgt.e, cur.e);
        for (int q = i; q + 1 < npieces; ++q) w.pieces[q] = w.pieces[q + 1];
        --npieces;
        changed = true;
        break;
      }
    }
  }
  return npieces;
}

}  // namespace splam::core::extraction
