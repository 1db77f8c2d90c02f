#include "core/features/feature_extractor.hpp"

#include <algorithm>
#include <cmath>

namespace splam::core {

struct FeatureExtractor::Workspace {};

FeatureExtractor::FeatureExtractor(const FeatureParams& params)
    : params_(params), ws_(std::make_unique<Workspace>()) {}
FeatureExtractor::~FeatureExtractor() = default;

double FeatureExtractor::sigma_m(double range_m) const {
  return std::max(params_.range_noise_min_m, params_.range_noise_fraction * range_m);
}

ExtractStatus FeatureExtractor::extract(const LaserScan& scan, FeatureSet& out) {
  return extract(scan, Pose2{}, out);
}

ExtractStatus FeatureExtractor::extract(const LaserScan& scan, const Pose2& motion, FeatureSet& out) {
  (void)motion;
  out.count = 0;
  out.point_count = 0;
  out.dropped = 0;
  out.stamp_ns = scan.stamp_ns;
  return ExtractStatus::kOk;
}

ExtractStatus FeatureExtractor::extract_from_points(int, std::uint64_t, FeatureSet& out) {
  out.count = 0;
  return ExtractStatus::kOk;
}

}  // namespace splam::core
