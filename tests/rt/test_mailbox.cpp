#include <atomic>
#include <catch2/catch.hpp>
#include <cstdint>
#include <thread>

#include "rt/mailbox.hpp"

using splam::rt::Mailbox;

namespace {
// 10 words: wider than any atomic, so tearing would be visible. Every field equals `seq`.
struct Wide {
  std::uint64_t seq = 0;
  std::uint64_t copies[8] = {};
  double check = 0.0;
};
Wide make_wide(std::uint64_t s) {
  Wide w;
  w.seq = s;
  for (auto& c : w.copies) c = s;
  w.check = static_cast<double>(s) * 0.5;
  return w;
}
bool consistent(const Wide& w) {
  for (auto c : w.copies)
    if (c != w.seq) return false;
  return w.check == static_cast<double>(w.seq) * 0.5;
}
}  // namespace

TEST_CASE("mailbox: empty until written, then the latest value", "[rt]") {
  Mailbox<Wide> box;
  Wide w;
  CHECK_FALSE(box.read_latest(w));
  CHECK(box.version() == 0);
  box.write(make_wide(1));
  box.write(make_wide(2));
  REQUIRE(box.read_latest(w));
  CHECK(w.seq == 2);
  CHECK(consistent(w));
  CHECK(box.version() == 2);
  std::uint64_t seen = 0;
  CHECK(box.read_if_newer(w, seen));
  CHECK(seen == 2);
  CHECK_FALSE(box.read_if_newer(w, seen));
  box.write(make_wide(3));
  CHECK(box.read_if_newer(w, seen));
  CHECK(w.seq == 3);
}

TEST_CASE("mailbox: readers under contention never see a torn value", "[rt]") {
#if defined(SPLAM_SANITIZED)
  constexpr std::uint64_t kWrites = 200'000;
#else
  constexpr std::uint64_t kWrites = 3'000'000;
#endif
  Mailbox<Wide> box;
  std::atomic<bool> done{false};
  std::atomic<std::uint64_t> torn{0}, backwards{0}, reads{0};
  auto reader = [&] {
    std::uint64_t last = 0;
    Wide w;
    while (!done.load(std::memory_order_acquire)) {
      if (!box.read_latest(w)) continue;
      reads.fetch_add(1, std::memory_order_relaxed);
      if (!consistent(w)) torn.fetch_add(1, std::memory_order_relaxed);
      if (w.seq < last) backwards.fetch_add(1, std::memory_order_relaxed);
      last = w.seq;
    }
  };
  std::thread r1(reader), r2(reader);
  for (std::uint64_t i = 1; i <= kWrites; ++i) box.write(make_wide(i));
  done.store(true, std::memory_order_release);
  r1.join();
  r2.join();
  CHECK(torn.load() == 0);
  CHECK(backwards.load() == 0);
  CHECK(reads.load() > 0);
  Wide w;
  REQUIRE(box.read_latest(w));
  CHECK(w.seq == kWrites);
}

TEST_CASE("mailbox: two writers are serialised, values stay whole", "[rt]") {
  Mailbox<Wide> box;
  constexpr std::uint64_t kEach = 100'000;
  std::thread a([&] { for (std::uint64_t i = 1; i <= kEach; ++i) box.write(make_wide(2 * i)); });
  std::thread b([&] { for (std::uint64_t i = 1; i <= kEach; ++i) box.write(make_wide(2 * i + 1)); });
  std::uint64_t torn = 0;
  Wide w;
  for (int i = 0; i < 100'000; ++i)
    if (box.read_latest(w) && !consistent(w)) ++torn;
  a.join();
  b.join();
  CHECK(torn == 0);
  CHECK(box.version() == 2 * kEach);
}
