#pragma once
// Stamped odometry ring: the live daemon pushes every odometry packet and asks for the robot's
// odometry pose at each scan's timestamp (scans and odometry come from two devices at different
// rates). Fixed capacity, allocated at construction; push and lookup never allocate.
#include <cstddef>
#include <cstdint>
#include <vector>

#include "core/geometry/pose2.hpp"

namespace splam::core {

enum class OdomStatus : std::uint8_t {
  kOk,            // interpolated between two samples (or exactly on one)
  kExtrapolated,  // past the newest sample, within max_extrapolation_ns: the newest pose held
  kTooOld,        // before the oldest sample still held
  kTooNew,        // past the newest sample by more than max_extrapolation_ns
  kEmpty,         // nothing pushed yet
  kNotMonotonic,  // push: stamp older than the newest sample, refused
};

class OdometryBuffer {
 public:
  /// capacity: samples kept (e.g. 2 s at 50 Hz = 100). max_extrapolation_ns: how far past the
  /// newest sample a lookup may hold the newest pose (odometry arrives a little after the scan).
  explicit OdometryBuffer(std::size_t capacity = 256, std::int64_t max_extrapolation_ns = 100'000'000);

  /// [rt] Appends a sample; a stamp older than the newest is refused (kNotMonotonic). An equal
  /// stamp replaces the newest sample.
  OdomStatus push(std::int64_t stamp_ns, const Pose2& T_odom_base);
  /// [rt] The odometry pose at stamp_ns, interpolated linearly (heading on the shorter arc).
  OdomStatus lookup(std::int64_t stamp_ns, Pose2& T_odom_base) const;

  std::size_t size() const { return count_; }
  std::size_t capacity() const { return samples_.size(); }
  void clear() { count_ = 0; head_ = 0; }
  std::int64_t oldest_ns() const;
  std::int64_t newest_ns() const;

 private:
  struct Sample {
    std::int64_t stamp_ns;
    Pose2 pose;
  };
  const Sample& at(std::size_t i) const;  // i = 0 oldest .. count_-1 newest

  std::vector<Sample> samples_;
  std::size_t head_ = 0;   // index of the oldest sample
  std::size_t count_ = 0;
  std::int64_t max_extrapolation_ns_;
};

}  // namespace splam::core
