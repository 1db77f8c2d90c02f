#pragma once
// Latest-value hand-over between threads without a lock (a seqlock): poses, commands, states.
// The writer never waits for readers; a reader retries while a write is in progress and so never
// sees a torn value. The payload is held as atomic words, which keeps the seqlock free of
// data races in the C++ memory model (and clean under ThreadSanitizer).
//
// One writer is the intended use; concurrent writers are serialised by a CAS on the sequence.
#include <array>
#include <atomic>
#include <cstdint>
#include <cstring>
#include <type_traits>

namespace splam::rt {

template <typename T>
class Mailbox {
  static_assert(std::is_trivially_copyable_v<T>, "Mailbox<T> copies T as raw words");
  static_assert(std::is_default_constructible_v<T>, "read_latest needs a T to fill");
  static constexpr std::size_t kWords = (sizeof(T) + sizeof(std::uint64_t) - 1) / sizeof(std::uint64_t);

 public:
  Mailbox() = default;
  Mailbox(const Mailbox&) = delete;
  Mailbox& operator=(const Mailbox&) = delete;

  /// Publishes v as the latest value. [rt]
  void write(const T& v) noexcept {
    std::array<std::uint64_t, kWords> words{};
    std::memcpy(words.data(), &v, sizeof(T));
    std::uint64_t s = seq_.load(std::memory_order_relaxed);
    for (;;) {  // take the odd "write in progress" state; only contended by another writer
      if ((s & 1u) == 0 &&
          seq_.compare_exchange_weak(s, s + 1, std::memory_order_acquire, std::memory_order_relaxed))
        break;
      s = seq_.load(std::memory_order_relaxed);
    }
    // Release stores: a reader that sees any of these words also sees the odd sequence above
    // (and retries). No standalone fences: ThreadSanitizer cannot model them.
    for (std::size_t i = 0; i < kWords; ++i) data_[i].store(words[i], std::memory_order_release);
    seq_.store(s + 2, std::memory_order_release);
  }

  /// Copies the latest value into out; false (out untouched) if nothing was ever written. [rt]
  bool read_latest(T& out) const noexcept {
    std::uint64_t version = 0;
    return read(out, version);
  }

  /// Copies the latest value only if it is newer than last_version (which it then updates). [rt]
  bool read_if_newer(T& out, std::uint64_t& last_version) const noexcept {
    if (seq_.load(std::memory_order_acquire) / 2 <= last_version) return false;
    T tmp{};
    std::uint64_t v = 0;
    if (!read(tmp, v) || v <= last_version) return false;
    out = tmp;
    last_version = v;
    return true;
  }

  /// Number of writes so far (0: never written).
  std::uint64_t version() const noexcept { return seq_.load(std::memory_order_acquire) / 2; }

 private:
  bool read(T& out, std::uint64_t& version) const noexcept {
    std::array<std::uint64_t, kWords> words{};
    for (;;) {
      const std::uint64_t s1 = seq_.load(std::memory_order_acquire);
      if (s1 == 0) return false;
      if (s1 & 1u) continue;  // a write is in progress
      // Acquire loads keep the second sequence read below after them.
      for (std::size_t i = 0; i < kWords; ++i) words[i] = data_[i].load(std::memory_order_acquire);
      if (seq_.load(std::memory_order_relaxed) == s1) {
        std::memcpy(static_cast<void*>(&out), words.data(), sizeof(T));
        version = s1 / 2;
        return true;
      }
    }
  }

  alignas(64) std::atomic<std::uint64_t> seq_{0};  // odd while a write is in progress
  std::array<std::atomic<std::uint64_t>, kWords> data_{};
};

}  // namespace splam::rt
