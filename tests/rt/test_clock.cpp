#include <catch2/catch.hpp>
#include <thread>

#include "rt/clock.hpp"

using namespace splam::rt;

TEST_CASE("clock: monotonic clock moves forward", "[rt]") {
  MonotonicClock c;
  const Clock& base = c;
  const TimeNs a = base.now_ns();
  std::this_thread::sleep_for(std::chrono::milliseconds(2));
  const TimeNs b = base.now_ns();
  CHECK(b - a >= 2 * kNsPerMs);
  CHECK(b - a < 5 * kNsPerS);
}

TEST_CASE("clock: sim clock only moves when told", "[rt]") {
  SimClock c(1000);
  CHECK(c.now_ns() == 1000);
  std::this_thread::sleep_for(std::chrono::milliseconds(1));
  CHECK(c.now_ns() == 1000);
  c.advance_ns(500);
  CHECK(c.now_ns() == 1500);
  c.set_ns(42);
  CHECK(c.now_ns() == 42);
}

TEST_CASE("clock: sim clock advanced from several threads loses no step", "[rt]") {
  SimClock c;
  auto work = [&] {
    for (int i = 0; i < 10000; ++i) c.advance_ns(3);
  };
  std::thread a(work), b(work);
  a.join();
  b.join();
  CHECK(c.now_ns() == 60000);
}

TEST_CASE("clock: replay clock follows stamps and refuses to go back", "[rt]") {
  ReplayClock c(100);
  CHECK(c.on_stamp(200));
  CHECK(c.now_ns() == 200);
  CHECK(c.on_stamp(200));
  CHECK_FALSE(c.on_stamp(150));
  CHECK(c.now_ns() == 200);
  CHECK(c.backwards_stamps() == 1);
  CHECK(c.on_stamp(1'000'000'000'000));
  CHECK(c.now_ns() == 1'000'000'000'000);
}
