#include "core/features/line_lmeds.hpp"

#include <algorithm>
#include <cmath>

namespace splam::core {
namespace {

struct Line {
  Vec2 c;
  Vec2 n;  // unit normal
};

// Total least squares over the points flagged in mask (all when mask is empty).
bool tls(std::span<const Vec2> pts, std::span<const std::uint8_t> mask, Line& out, double& rms, int& used) {
  double W = 0.0;
  Vec2 c = Vec2::Zero();
  for (std::size_t k = 0; k < pts.size(); ++k) {
    if (!mask.empty() && !mask[k]) continue;
    W += 1.0;
    c += pts[k];
  }
  if (W < 2.0) return false;
  c /= W;
  double sxx = 0.0, syy = 0.0, sxy = 0.0;
  for (std::size_t k = 0; k < pts.size(); ++k) {
    if (!mask.empty() && !mask[k]) continue;
    const Vec2 d = pts[k] - c;
    sxx += d.x() * d.x();
    syy += d.y() * d.y();
    sxy += d.x() * d.y();
  }
  const double th = 0.5 * std::atan2(2.0 * sxy, sxx - syy);
  const double half = 0.5 * (sxx + syy);
  const double rad = std::sqrt(0.25 * (sxx - syy) * (sxx - syy) + sxy * sxy);
  out.c = c;
  out.n = Vec2(-std::sin(th), std::cos(th));
  rms = std::sqrt(std::max(0.0, half - rad) / W);
  used = static_cast<int>(W);
  return true;
}

double median_sq_residual(std::span<const Vec2> pts, const Line& l, std::span<double> scratch) {
  const std::size_t m = pts.size();
  for (std::size_t k = 0; k < m; ++k) {
    const double r = (pts[k] - l.c).dot(l.n);
    scratch[k] = r * r;
  }
  auto mid = scratch.begin() + static_cast<std::ptrdiff_t>(m / 2);
  std::nth_element(scratch.begin(), mid, scratch.begin() + static_cast<std::ptrdiff_t>(m));
  return *mid;
}

}  // namespace

int lmeds_draw_count(double confidence, double outlier_fraction) {
  const double good = 1.0 - std::clamp(outlier_fraction, 0.0, 0.95);
  const double p = std::clamp(confidence, 0.0, 0.999999);
  const double denom = std::log(1.0 - good * good);
  if (!(denom < 0.0)) return 1;
  return std::max(1, static_cast<int>(std::ceil(std::log(1.0 - p) / denom)));
}

std::uint64_t next_random(std::uint64_t& state) {
  std::uint64_t z = (state += 0x9E3779B97F4A7C15ULL);
  z = (z ^ (z >> 30)) * 0xBF58476D1CE4E5B9ULL;
  z = (z ^ (z >> 27)) * 0x94D049BB133111EBULL;
  return z ^ (z >> 31);
}

LmedsLine fit_line_lmeds(std::span<const Vec2> pts, const FeatureParams& params, std::uint64_t& rng,
                         std::span<double> scratch, std::span<std::uint8_t> inlier, double sigma_floor_m) {
  LmedsLine out;
  const int m = static_cast<int>(pts.size());
  if (m < 3 || static_cast<int>(scratch.size()) < m) return out;
  Line best;
  double best_med = 0.0;
  int used = 0;
  double rms = 0.0;
  // The least-squares line is one candidate (the winner on clean data), then the random pairs.
  if (!tls(pts, {}, best, rms, used)) return out;
  best_med = median_sq_residual(pts, best, scratch);
  const double extent2 = (pts[m - 1] - pts[0]).squaredNorm();
  const int draws = lmeds_draw_count(params.lmeds_confidence, params.lmeds_outlier_fraction);
  for (int d = 0; d < draws; ++d) {
    int i = 0, j = 0;
    // Pairs closer than a tenth of the run give poorly defined directions: draw again (bounded).
    for (int attempt = 0; attempt < 8; ++attempt) {
      i = static_cast<int>(next_random(rng) % static_cast<std::uint64_t>(m));
      j = static_cast<int>(next_random(rng) % static_cast<std::uint64_t>(m));
      if (i != j && (pts[i] - pts[j]).squaredNorm() >= 0.01 * extent2) break;
    }
    if (i == j) continue;
    const Vec2 dir = pts[j] - pts[i];
    const double len = dir.norm();
    if (!(len > 0.0)) continue;
    const Line cand{pts[i], Vec2(-dir.y() / len, dir.x() / len)};
    const double med = median_sq_residual(pts, cand, scratch);
    if (med < best_med) {
      best_med = med;
      best = cand;
    }
  }
  // Robust scale with the small-sample correction (Rousseeuw and Leroy), then two refits.
  const double sigma = std::max(sigma_floor_m, 1.4826 * (1.0 + 5.0 / std::max(1, m - 2)) * std::sqrt(best_med));
  const double band = params.lmeds_inlier_sigmas * sigma;
  std::uint8_t* flag = inlier.size() >= pts.size() ? inlier.data() : nullptr;
  // Without a caller buffer, the scratch doubles as the mask (as bytes it needs m bytes).
  std::span<std::uint8_t> mask(flag ? flag : reinterpret_cast<std::uint8_t*>(scratch.data()), pts.size());
  Line line = best;
  for (int pass = 0; pass < 2; ++pass) {
    int count = 0;
    for (int k = 0; k < m; ++k) {
      const bool in = std::abs((pts[k] - line.c).dot(line.n)) <= band;
      mask[k] = in ? 1 : 0;
      count += in ? 1 : 0;
    }
    if (count < 2) break;
    Line refit;
    if (!tls(pts, mask, refit, rms, used)) break;
    line = refit;
  }
  int count = 0;
  double sum2 = 0.0;
  for (int k = 0; k < m; ++k) {
    const double r = (pts[k] - line.c).dot(line.n);
    const bool in = std::abs(r) <= band;
    mask[k] = in ? 1 : 0;
    if (in) {
      ++count;
      sum2 += r * r;
    }
  }
  out.point = line.c;
  out.direction = Vec2(line.n.y(), -line.n.x());
  // Keep the direction running from the first point towards the last.
  if ((pts[m - 1] - pts[0]).dot(out.direction) < 0.0) out.direction = -out.direction;
  out.sigma_m = sigma;
  out.inliers = count;
  out.rms_m = count > 0 ? std::sqrt(sum2 / count) : 0.0;
  out.ok = count >= 2;
  return out;
}

}  // namespace splam::core
