#pragma once
// Recent true poses with their times, so the emulated laser can ask where the robot was when each
// step was measured (its frames are built after the scan, up to 100 ms later). Thread-safe: the
// robot's loop adds samples, the laser's loop reads them.
#include <cstddef>
#include <deque>
#include <mutex>
#include <utility>

#include "core/geometry/pose2.hpp"
#include "rt/clock.hpp"

namespace splam::hil {

class PoseHistory {
 public:
  explicit PoseHistory(std::size_t capacity = 512) : capacity_(capacity) {}

  /// Samples must come in time order (older ones are ignored).
  void add(rt::TimeNs t_ns, const core::Pose2& pose);
  /// The pose at t_ns, interpolated between the samples around it; clamped to the first/last.
  core::Pose2 at(rt::TimeNs t_ns) const;
  std::size_t size() const;

 private:
  mutable std::mutex mu_;
  std::size_t capacity_;
  std::deque<std::pair<rt::TimeNs, core::Pose2>> samples_;
};

}  // namespace splam::hil
