#include <atomic>
#include <catch2/catch.hpp>
#include <mutex>
#include <string>
#include <thread>
#include <vector>

#include <spdlog/sinks/ostream_sink.h>
#include <spdlog/spdlog.h>
#include <sstream>

#include "rt/alloc_counter.hpp"
#include "rt/log_ring.hpp"
#include "rt/mpsc_ring.hpp"

using namespace splam::rt;

TEST_CASE("mpsc ring: capacity must be a power of two", "[rt]") {
  CHECK_THROWS_AS(MpscRing<int>(3), std::invalid_argument);
  MpscRing<int> r(4);
  int v = 0;
  for (int i = 0; i < 4; ++i) CHECK(r.try_push(i));
  CHECK_FALSE(r.try_push(9));
  CHECK(r.dropped() == 1);
  for (int i = 0; i < 4; ++i) {
    REQUIRE(r.try_pop(v));
    CHECK(v == i);
  }
  CHECK_FALSE(r.try_pop(v));
}

TEST_CASE("mpsc ring: four producers, per-producer order and total count", "[rt]") {
#if defined(SPLAM_SANITIZED)
  constexpr std::uint32_t kEach = 50'000;
#else
  constexpr std::uint32_t kEach = 500'000;
#endif
  constexpr int kProducers = 4;
  MpscRing<std::uint64_t> ring(1024);
  std::vector<std::thread> producers;
  std::atomic<std::uint64_t> refused{0};
  for (int p = 0; p < kProducers; ++p)
    producers.emplace_back([&, p] {
      for (std::uint32_t i = 0; i < kEach;) {
        if (ring.try_push((static_cast<std::uint64_t>(p) << 32) | i)) {
          ++i;
        } else {
          refused.fetch_add(1, std::memory_order_relaxed);
          std::this_thread::yield();
        }
      }
    });
  std::vector<std::int64_t> next(kProducers, 0);
  std::uint64_t got = 0, misordered = 0, v = 0;
  while (got < std::uint64_t{kEach} * kProducers) {
    if (!ring.try_pop(v)) {
      std::this_thread::yield();
      continue;
    }
    const auto p = static_cast<std::size_t>(v >> 32);
    const auto i = static_cast<std::int64_t>(v & 0xFFFFFFFFu);
    if (p >= next.size() || i != next[p]) ++misordered;
    if (p < next.size()) next[p] = i + 1;
    ++got;
  }
  for (auto& t : producers) t.join();
  CHECK(misordered == 0);
  CHECK(ring.dropped() == refused.load());
  CHECK_FALSE(ring.try_pop(v));
}

TEST_CASE("log ring: push copies, truncates and stamps, no allocation", "[rt]") {
  SimClock clock(123'000'000'000);
  LogRing ring(clock, 8);
  REQUIRE(alloc_hook_installed());
  {
    AllocationScope scope;
    CHECK(ring.push(LogLevel::kWarn, 7, "arcos", "checksum mismatch", {1.5, 2.0}));
    CHECK(ring.push(LogLevel::kError, 0, "a-very-long-source-name-indeed",
                    std::string_view("x-------------------------------------------------------------y"),
                    {1, 2, 3, 4, 5, 6}));
    CHECK(scope.count() == 0);
  }
  LogEvent e;
  REQUIRE(ring.try_pop(e));
  CHECK(e.stamp_ns == 123'000'000'000);
  CHECK(e.level == LogLevel::kWarn);
  CHECK(e.code == 7);
  CHECK(std::string(e.source) == "arcos");
  CHECK(std::string(e.text) == "checksum mismatch");
  REQUIRE(e.n_values == 2);
  CHECK(e.values[1] == 2.0);
  CHECK(format_log_event(e) == "t=123.000000 arcos: checksum mismatch (code 7) [1.5, 2]");
  REQUIRE(ring.try_pop(e));
  CHECK(std::string(e.source).size() == LogEvent::kSourceChars);
  CHECK(std::string(e.text).size() == LogEvent::kTextChars);
  CHECK(e.n_values == LogEvent::kMaxValues);
}

TEST_CASE("log ring: a full ring drops, counts, and the pump reports it", "[rt]") {
  SimClock clock(5 * kNsPerS);
  LogRing ring(clock, 4);
  for (int i = 0; i < 10; ++i) ring.push(LogLevel::kInfo, static_cast<std::uint16_t>(i), "t", "m");
  CHECK(ring.dropped() == 6);
  std::vector<LogEvent> seen;
  LogPump pump(ring, [&](const LogEvent& e) { seen.push_back(e); });
  CHECK(pump.drain_once() == 4);
  REQUIRE(seen.size() == 5);
  for (int i = 0; i < 4; ++i) CHECK(seen[i].code == i);
  CHECK(seen[4].level == LogLevel::kWarn);
  CHECK(seen[4].code == LogPump::kDroppedCode);
  CHECK(seen[4].values[0] == 6.0);
  CHECK(seen[4].stamp_ns == 5 * kNsPerS);
  // Reported once, not again on the next round.
  CHECK(pump.drain_once() == 0);
  CHECK(seen.size() == 5);
}

TEST_CASE("log ring: pump thread delivers every event from several threads into spdlog", "[rt]") {
  MonotonicClock clock;
  LogRing ring(clock, 1 << 14);
  std::ostringstream out;
  auto os_sink = std::make_shared<spdlog::sinks::ostream_sink_mt>(out);
  auto logger = std::make_shared<spdlog::logger>("test", os_sink);
  logger->set_pattern("%l %v");
  logger->set_level(spdlog::level::trace);
  std::atomic<int> count{0};
  auto spd = make_spdlog_sink(logger);
  LogPump pump(ring, [&](const LogEvent& e) {
    spd(e);
    ++count;
  });
  pump.start(kNsPerMs);
  constexpr int kEach = 2000;
  std::vector<std::thread> producers;
  for (int p = 0; p < 3; ++p)
    producers.emplace_back([&, p] {
      for (int i = 0; i < kEach; ++i)
        while (!ring.push(LogLevel::kInfo, static_cast<std::uint16_t>(p), "prod", "tick", {double(i)}))
          std::this_thread::yield();
    });
  for (auto& t : producers) t.join();
  ring.push(LogLevel::kError, 99, "scip", "last one");
  pump.stop();
  CHECK(count.load() == 3 * kEach + 1);
  CHECK(pump.delivered() == 3 * kEach + 1);
  CHECK(ring.dropped() == 0);
  const std::string text = out.str();
  CHECK(text.find("error ") != std::string::npos);
  CHECK(text.find("scip: last one (code 99)") != std::string::npos);
}
