#include "core/localization/odometry_buffer.hpp"

#include <algorithm>

namespace splam::core {

OdometryBuffer::OdometryBuffer(std::size_t capacity, std::int64_t max_extrapolation_ns)
    : samples_(std::max<std::size_t>(capacity, 2)), max_extrapolation_ns_(max_extrapolation_ns) {}

const OdometryBuffer::Sample& OdometryBuffer::at(std::size_t i) const {
  return samples_[(head_ + i) % samples_.size()];
}

std::int64_t OdometryBuffer::oldest_ns() const { return count_ ? at(0).stamp_ns : 0; }
std::int64_t OdometryBuffer::newest_ns() const { return count_ ? at(count_ - 1).stamp_ns : 0; }

OdomStatus OdometryBuffer::push(std::int64_t stamp_ns, const Pose2& T_odom_base) {
  if (count_ > 0) {
    const std::int64_t newest = newest_ns();
    if (stamp_ns < newest) return OdomStatus::kNotMonotonic;
    if (stamp_ns == newest) {
      samples_[(head_ + count_ - 1) % samples_.size()].pose = T_odom_base;
      return OdomStatus::kOk;
    }
  }
  if (count_ == samples_.size()) {  // full: drop the oldest
    samples_[head_] = {stamp_ns, T_odom_base};
    head_ = (head_ + 1) % samples_.size();
  } else {
    samples_[(head_ + count_) % samples_.size()] = {stamp_ns, T_odom_base};
    ++count_;
  }
  return OdomStatus::kOk;
}

OdomStatus OdometryBuffer::lookup(std::int64_t stamp_ns, Pose2& T_odom_base) const {
  if (count_ == 0) return OdomStatus::kEmpty;
  if (stamp_ns < at(0).stamp_ns) return OdomStatus::kTooOld;
  const Sample& newest = at(count_ - 1);
  if (stamp_ns >= newest.stamp_ns) {
    if (stamp_ns == newest.stamp_ns) {
      T_odom_base = newest.pose;
      return OdomStatus::kOk;
    }
    if (stamp_ns - newest.stamp_ns > max_extrapolation_ns_) return OdomStatus::kTooNew;
    T_odom_base = newest.pose;
    return OdomStatus::kExtrapolated;
  }
  // Binary search for the first sample newer than stamp_ns.
  std::size_t lo = 0, hi = count_ - 1;  // at(lo) <= stamp < at(hi)
  while (hi - lo > 1) {
    const std::size_t mid = (lo + hi) / 2;
    if (at(mid).stamp_ns <= stamp_ns) lo = mid; else hi = mid;
  }
  const Sample& a = at(lo);
  const Sample& b = at(hi);
  const double s = static_cast<double>(stamp_ns - a.stamp_ns) / static_cast<double>(b.stamp_ns - a.stamp_ns);
  T_odom_base = interpolate(a.pose, b.pose, s);
  return OdomStatus::kOk;
}

}  // namespace splam::core
