#pragma once
// Fixed-size latency histogram (no allocation): 1 us bins up to 1 ms, 100 us bins up to 100 ms,
// one overflow bin, plus the exact maximum. One thread records; any thread may read (relaxed
// atomics: a reading taken while recording is approximate but never torn).
#include <array>
#include <atomic>
#include <cstdint>

#include "rt/clock.hpp"

namespace splam::rt {

class JitterHistogram {
 public:
  static constexpr TimeNs kFineBinNs = 1'000;       // 1 us
  static constexpr int kFineBins = 1000;            // [0, 1 ms)
  static constexpr TimeNs kCoarseBinNs = 100'000;   // 100 us
  static constexpr int kCoarseBins = 990;           // [1 ms, 100 ms)
  static constexpr int kBins = kFineBins + kCoarseBins + 1;  // + overflow

  /// Records one non-negative duration (negative values count as 0). Single writer. [rt]
  void record(TimeNs value_ns) noexcept {
    if (value_ns < 0) value_ns = 0;
    const int b = bin_of(value_ns);
    bins_[b].store(bins_[b].load(std::memory_order_relaxed) + 1, std::memory_order_relaxed);
    count_.store(count_.load(std::memory_order_relaxed) + 1, std::memory_order_relaxed);
    if (value_ns > max_ns_.load(std::memory_order_relaxed))
      max_ns_.store(value_ns, std::memory_order_relaxed);
  }

  std::uint64_t count() const noexcept { return count_.load(std::memory_order_relaxed); }
  TimeNs max_ns() const noexcept { return max_ns_.load(std::memory_order_relaxed); }

  /// Upper edge of the bin holding the p-quantile (p in [0, 1]), capped at max_ns(); 0 if empty.
  TimeNs quantile_ns(double p) const noexcept {
    const std::uint64_t n = count();
    if (n == 0) return 0;
    if (p < 0) p = 0;
    if (p > 1) p = 1;
    auto rank = static_cast<std::uint64_t>(p * static_cast<double>(n) + 0.5);
    if (rank < 1) rank = 1;
    std::uint64_t seen = 0;
    for (int b = 0; b < kBins; ++b) {
      seen += bins_[b].load(std::memory_order_relaxed);
      if (seen >= rank) {
        const TimeNs edge = upper_edge_ns(b);
        return edge < max_ns() ? edge : max_ns();
      }
    }
    return max_ns();
  }

  /// Only while nobody records.
  void reset() noexcept {
    for (auto& b : bins_) b.store(0, std::memory_order_relaxed);
    count_.store(0, std::memory_order_relaxed);
    max_ns_.store(0, std::memory_order_relaxed);
  }

 private:
  static int bin_of(TimeNs v) noexcept {
    if (v < kFineBins * kFineBinNs) return static_cast<int>(v / kFineBinNs);
    const TimeNs c = (v - kFineBins * kFineBinNs) / kCoarseBinNs;
    return c < kCoarseBins ? kFineBins + static_cast<int>(c) : kBins - 1;
  }
  static TimeNs upper_edge_ns(int b) noexcept {
    if (b < kFineBins) return (b + 1) * kFineBinNs;
    if (b < kFineBins + kCoarseBins) return kFineBins * kFineBinNs + (b - kFineBins + 1) * kCoarseBinNs;
    return INT64_MAX;
  }

  std::array<std::atomic<std::uint64_t>, kBins> bins_{};
  std::atomic<std::uint64_t> count_{0};
  std::atomic<TimeNs> max_ns_{0};
};

}  // namespace splam::rt
