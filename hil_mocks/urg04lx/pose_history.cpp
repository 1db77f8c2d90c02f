#include "hil_mocks/urg04lx/pose_history.hpp"

#include <algorithm>

namespace splam::hil {

void PoseHistory::add(rt::TimeNs t_ns, const core::Pose2& pose) {
  std::lock_guard<std::mutex> lock(mu_);
  if (!samples_.empty() && t_ns <= samples_.back().first) return;
  samples_.emplace_back(t_ns, pose);
  while (samples_.size() > capacity_) samples_.pop_front();
}

core::Pose2 PoseHistory::at(rt::TimeNs t_ns) const {
  std::lock_guard<std::mutex> lock(mu_);
  if (samples_.empty()) return {};
  if (t_ns <= samples_.front().first) return samples_.front().second;
  if (t_ns >= samples_.back().first) return samples_.back().second;
  const auto it = std::lower_bound(samples_.begin(), samples_.end(), t_ns,
                                   [](const auto& s, rt::TimeNs t) { return s.first < t; });
  const auto& b = *it;
  const auto& a = *(it - 1);
  const double s = static_cast<double>(t_ns - a.first) / static_cast<double>(b.first - a.first);
  return core::interpolate(a.second, b.second, s);
}

std::size_t PoseHistory::size() const {
  std::lock_guard<std::mutex> lock(mu_);
  return samples_.size();
}

}  // namespace splam::hil
