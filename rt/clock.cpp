#include "rt/clock.hpp"

#include <time.h>

namespace splam::rt {

TimeNs monotonic_now_ns() {
  timespec ts{};
  ::clock_gettime(CLOCK_MONOTONIC, &ts);
  return static_cast<TimeNs>(ts.tv_sec) * kNsPerS + ts.tv_nsec;
}

TimeNs MonotonicClock::now_ns() const { return monotonic_now_ns(); }

}  // namespace splam::rt
