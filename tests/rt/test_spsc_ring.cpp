#include <catch2/catch.hpp>
#include <cstdint>
#include <thread>

#include "rt/alloc_counter.hpp"
#include "rt/spsc_ring.hpp"

using splam::rt::SpscRing;

TEST_CASE("spsc ring: fifo order, capacity, drops counted", "[rt]") {
  SpscRing<int, 4> ring;
  int out = -1;
  CHECK_FALSE(ring.try_pop(out));
  CHECK(ring.capacity() == 4);
  for (int i = 0; i < 4; ++i) CHECK(ring.try_push(i));
  CHECK(ring.size_approx() == 4);
  CHECK_FALSE(ring.try_push(99));  // full: dropped, not overwritten
  CHECK_FALSE(ring.try_push(100));
  CHECK(ring.dropped() == 2);
  for (int i = 0; i < 4; ++i) {
    REQUIRE(ring.try_pop(out));
    CHECK(out == i);
  }
  CHECK_FALSE(ring.try_pop(out));
  // Wraps around many times with a non-power-of-two capacity.
  SpscRing<int, 3> odd;
  for (int i = 0; i < 100; ++i) {
    REQUIRE(odd.try_push(i));
    REQUIRE(odd.try_push(i + 1000));
    REQUIRE(odd.try_pop(out));
    CHECK(out == i);
    REQUIRE(odd.try_pop(out));
    CHECK(out == i + 1000);
  }
  CHECK(odd.dropped() == 0);
}

TEST_CASE("spsc ring: indices live on separate cache lines", "[rt]") {
  // The ring object is at least three cache lines (producer, consumer, slots) and cache aligned.
  CHECK(alignof(SpscRing<int, 4>) >= splam::rt::kCacheLineBytes);
  CHECK(sizeof(SpscRing<int, 4>) >= 3 * splam::rt::kCacheLineBytes);
}

TEST_CASE("spsc ring: push and pop do not allocate", "[rt]") {
  REQUIRE(splam::rt::alloc_hook_installed());
  static SpscRing<std::uint64_t, 1024> ring;
  splam::rt::AllocationScope scope;
  std::uint64_t out = 0;
  for (std::uint64_t i = 0; i < 5000; ++i) {
    ring.try_push(i);
    if (i % 3 == 0) ring.try_pop(out);
  }
  CHECK(scope.count() == 0);
}

TEST_CASE("spsc ring: two-thread stress keeps order and count", "[rt]") {
  // 10 million in every build, ThreadSanitizer included (a few seconds there).
  constexpr std::uint64_t kItems = 10'000'000;
  static SpscRing<std::uint64_t, 1024> ring;
  std::uint64_t producer_drops = 0;
  std::thread producer([&] {
    for (std::uint64_t i = 0; i < kItems;) {
      if (ring.try_push(i))
        ++i;
      else {
        ++producer_drops;  // full: retry the same value, so every value arrives once
        std::this_thread::yield();  // CI cores are shared: let the consumer run
      }
    }
  });
  std::uint64_t expected = 0;
  std::uint64_t misordered = 0;
  std::uint64_t v = 0;
  while (expected < kItems) {
    if (ring.try_pop(v)) {
      if (v != expected) ++misordered;
      expected = v + 1;
    } else {
      std::this_thread::yield();
    }
  }
  producer.join();
  CHECK(misordered == 0);
  CHECK(expected == kItems);
  CHECK_FALSE(ring.try_pop(v));
  CHECK(ring.pushed() == kItems);
  CHECK(ring.dropped() == producer_drops);  // every refused push was counted
}
