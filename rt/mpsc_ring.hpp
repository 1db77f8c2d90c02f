#pragma once
// Bounded multi-producer single-consumer queue (per-slot sequence numbers, after D. Vyukov's
// bounded queue design). Producers never block: a full queue refuses the push and counts it.
// Capacity is a power of two chosen at construction (the only allocation).
#include <atomic>
#include <cstddef>
#include <cstdint>
#include <memory>
#include <stdexcept>
#include <string>
#include <type_traits>

#include "rt/spsc_ring.hpp"  // kCacheLineBytes

namespace splam::rt {

template <typename T>
class MpscRing {
  static_assert(std::is_trivially_copyable_v<T>, "slots are copied while producers race");

 public:
  explicit MpscRing(std::size_t capacity) : mask_(capacity - 1), cells_(new Cell[capacity]) {
    if (capacity < 2 || (capacity & (capacity - 1)) != 0)
      throw std::invalid_argument("MpscRing: capacity must be a power of two >= 2, got " +
                                  std::to_string(capacity));
    for (std::size_t i = 0; i < capacity; ++i) cells_[i].seq.store(i, std::memory_order_relaxed);
  }
  MpscRing(const MpscRing&) = delete;
  MpscRing& operator=(const MpscRing&) = delete;

  std::size_t capacity() const noexcept { return mask_ + 1; }

  /// Any thread. False (counted in dropped()) when full. [rt]
  bool try_push(const T& v) noexcept {
    std::size_t pos = enqueue_pos_.load(std::memory_order_relaxed);
    Cell* cell;
    for (;;) {
      cell = &cells_[pos & mask_];
      const std::size_t seq = cell->seq.load(std::memory_order_acquire);
      const auto diff = static_cast<std::ptrdiff_t>(seq) - static_cast<std::ptrdiff_t>(pos);
      if (diff == 0) {
        if (enqueue_pos_.compare_exchange_weak(pos, pos + 1, std::memory_order_relaxed)) break;
      } else if (diff < 0) {
        dropped_.fetch_add(1, std::memory_order_relaxed);
        return false;
      } else {
        pos = enqueue_pos_.load(std::memory_order_relaxed);
      }
    }
    cell->value = v;
    cell->seq.store(pos + 1, std::memory_order_release);
    return true;
  }

  /// The one consumer. False when empty (or the oldest slot is still being written).
  bool try_pop(T& out) noexcept {
    Cell& cell = cells_[dequeue_pos_ & mask_];
    const std::size_t seq = cell.seq.load(std::memory_order_acquire);
    if (seq != dequeue_pos_ + 1) return false;
    out = cell.value;
    cell.seq.store(dequeue_pos_ + mask_ + 1, std::memory_order_release);
    ++dequeue_pos_;
    return true;
  }

  std::uint64_t dropped() const noexcept { return dropped_.load(std::memory_order_relaxed); }

 private:
  struct Cell {
    std::atomic<std::size_t> seq{0};
    T value{};
  };
  const std::size_t mask_;
  std::unique_ptr<Cell[]> cells_;
  alignas(kCacheLineBytes) std::atomic<std::size_t> enqueue_pos_{0};
  std::atomic<std::uint64_t> dropped_{0};
  alignas(kCacheLineBytes) std::size_t dequeue_pos_ = 0;
};

}  // namespace splam::rt
