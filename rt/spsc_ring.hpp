#pragma once
// Lock-free single-producer single-consumer ring of fixed capacity N. try_push/try_pop never block
// and never allocate; a push into a full ring is dropped and counted. Producer and consumer
// indices sit on separate cache lines (no false sharing), each side caches the other's index so
// the common case touches only its own line.
#include <array>
#include <atomic>
#include <cstddef>
#include <cstdint>
#include <type_traits>
#include <utility>

namespace splam::rt {

/// Destructive-interference size. A constant rather than std::hardware_destructive_interference_size,
/// which g++ warns is ABI-unstable in headers; 64 bytes is right for x86-64 and Cortex-A.
inline constexpr std::size_t kCacheLineBytes = 64;

template <typename T, std::size_t N>
class SpscRing {
  static_assert(N >= 1, "SpscRing needs a capacity of at least 1");
  static_assert(std::is_default_constructible_v<T>, "slots are pre-constructed");
  static_assert(std::is_nothrow_move_assignable_v<T> || std::is_nothrow_copy_assignable_v<T>,
                "push/pop must not throw");

 public:
  SpscRing() = default;
  SpscRing(const SpscRing&) = delete;
  SpscRing& operator=(const SpscRing&) = delete;

  static constexpr std::size_t capacity() { return N; }

  /// Producer only. False (and counted in dropped()) when full. [rt]
  bool try_push(const T& v) noexcept { return emplace_with([&](T& slot) { slot = v; }); }
  bool try_push(T&& v) noexcept { return emplace_with([&](T& slot) { slot = std::move(v); }); }

  /// Consumer only. False when empty. [rt]
  bool try_pop(T& out) noexcept {
    const std::uint64_t r = read_idx_.load(std::memory_order_relaxed);
    if (r == cached_write_idx_) {
      cached_write_idx_ = write_idx_.load(std::memory_order_acquire);
      if (r == cached_write_idx_) return false;
    }
    out = std::move(slots_[r % N]);
    read_idx_.store(r + 1, std::memory_order_release);
    return true;
  }

  /// Items in the ring; exact only when called by one side while the other is idle.
  std::size_t size_approx() const noexcept {
    const std::uint64_t w = write_idx_.load(std::memory_order_acquire);
    const std::uint64_t r = read_idx_.load(std::memory_order_acquire);
    return w > r ? static_cast<std::size_t>(w - r) : 0;
  }
  bool empty_approx() const noexcept { return size_approx() == 0; }
  /// Pushes refused because the ring was full (any thread may read it).
  std::uint64_t dropped() const noexcept { return dropped_.load(std::memory_order_relaxed); }
  /// Pushes accepted so far.
  std::uint64_t pushed() const noexcept { return write_idx_.load(std::memory_order_relaxed); }

 private:
  template <typename Fill>
  bool emplace_with(Fill&& fill) noexcept {
    const std::uint64_t w = write_idx_.load(std::memory_order_relaxed);
    if (w - cached_read_idx_ >= N) {
      cached_read_idx_ = read_idx_.load(std::memory_order_acquire);
      if (w - cached_read_idx_ >= N) {
        // Only the producer writes dropped_: a relaxed load+store is enough and cheaper than RMW.
        dropped_.store(dropped_.load(std::memory_order_relaxed) + 1, std::memory_order_relaxed);
        return false;
      }
    }
    fill(slots_[w % N]);
    write_idx_.store(w + 1, std::memory_order_release);
    return true;
  }

  // Producer's line: its index, its view of the consumer, its drop count.
  alignas(kCacheLineBytes) std::atomic<std::uint64_t> write_idx_{0};
  std::uint64_t cached_read_idx_ = 0;
  std::atomic<std::uint64_t> dropped_{0};
  // Consumer's line.
  alignas(kCacheLineBytes) std::atomic<std::uint64_t> read_idx_{0};
  std::uint64_t cached_write_idx_ = 0;
  alignas(kCacheLineBytes) std::array<T, N> slots_{};
};

}  // namespace splam::rt
