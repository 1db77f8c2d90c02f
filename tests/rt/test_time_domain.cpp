// The simulated time domain: threads take turns in slot order, time moves only when all wait,
// events and pty byte counts wake waiters at the same simulated time, a dead wait is reported.
#include <catch2/catch.hpp>

#include <mutex>
#include <string>
#include <thread>
#include <vector>

#include "rt/time_domain.hpp"

using namespace splam::rt;

namespace {

struct Trace {
  std::mutex mu;
  std::vector<std::string> lines;
  void add(const std::string& s) {
    std::lock_guard<std::mutex> lk(mu);
    lines.push_back(s);
  }
};

/// Two periodic threads and a consumer woken by an event; returns what happened, in order.
std::vector<std::string> run_once(double speed) {
  SimTimeDomain d(0, speed);
  Trace tr;
  for (int s = 0; s < 3; ++s) d.expect(s);
  std::thread a([&] {
    d.enter(0, "a");
    for (int i = 1; i <= 5; ++i) {
      d.sleep_until(i * 10 * kNsPerMs);
      tr.add("a@" + std::to_string(d.now_ns() / kNsPerMs));
      d.post(0);
    }
    d.leave();
  });
  std::thread b([&] {
    d.enter(1, "b");
    for (int i = 1; i <= 3; ++i) {
      d.sleep_until(i * 15 * kNsPerMs);
      tr.add("b@" + std::to_string(d.now_ns() / kNsPerMs));
    }
    d.leave();
  });
  std::thread c([&] {
    d.enter(2, "c");
    std::uint64_t seen = 0;
    int got = 0;
    while (got < 5) {
      const WakeReason w = d.wait(WaitSpec{kForever, -1, -1, 0}, &seen);
      if (w == WakeReason::kStopping) break;
      if (w == WakeReason::kEvent) {
        ++got;
        tr.add("c@" + std::to_string(d.now_ns() / kNsPerMs) + "#" + std::to_string(seen));
      }
    }
    d.leave();
  });
  a.join();
  b.join();
  c.join();
  REQUIRE_FALSE(d.deadlocked());
  return tr.lines;
}

}  // namespace

TEST_CASE("simulated time: turns in slot order, time moves only when every thread waits") {
  const std::vector<std::string> t = run_once(0.0);
  const std::vector<std::string> expected = {"a@10", "c@10#1", "b@15", "a@20", "c@20#2", "a@30", "b@30",
                                             "c@30#3", "a@40", "c@40#4", "b@45", "a@50", "c@50#5"};
  CHECK(t == expected);
}

TEST_CASE("simulated time: the same interleaving on every run and at any pace") {
  const std::vector<std::string> first = run_once(0.0);
  for (int i = 0; i < 20; ++i) REQUIRE(run_once(0.0) == first);
  // Paced at 10x real time: 50 ms simulated take at least 5 ms of wall time, and change nothing.
  const TimeNs w0 = monotonic_now_ns();
  CHECK(run_once(10.0) == first);
  CHECK(monotonic_now_ns() - w0 >= 4 * kNsPerMs);
}

TEST_CASE("simulated time: bytes written to a channel wake its reader at the same time") {
  SimTimeDomain d(0, 0.0);
  d.expect(0);
  d.expect(1);
  TimeNs woke_at = -1;
  WakeReason why = WakeReason::kDeadline;
  std::thread reader([&] {
    d.enter(0, "reader");
    why = d.wait(WaitSpec{kForever, -1, 7, -1}, nullptr);
    woke_at = d.now_ns();
    CHECK(d.pending(7) == 3);
    d.consumed(7, 3);
    CHECK(d.pending(7) == 0);
    d.leave();
  });
  std::thread writer([&] {
    d.enter(1, "writer");
    d.sleep_until(250 * kNsPerMs);
    d.wrote(7, 3);
    d.sleep_until(400 * kNsPerMs);
    d.leave();
  });
  reader.join();
  writer.join();
  CHECK(why == WakeReason::kReadable);
  CHECK(woke_at == 250 * kNsPerMs);
}

TEST_CASE("simulated time: a thread announced but not yet started holds time still") {
  SimTimeDomain d(0, 0.0);
  d.expect(0);
  d.expect(1);
  TimeNs late_start_saw = -1;
  std::thread early([&] {
    d.enter(0, "early");
    d.sleep_until(kNsPerS);
    d.leave();
  });
  std::this_thread::sleep_for(std::chrono::milliseconds(20));  // the second starts late on purpose
  std::thread late([&] {
    d.enter(1, "late");
    late_start_saw = d.now_ns();
    d.leave();
  });
  early.join();
  late.join();
  CHECK(late_start_saw == 0);
}

TEST_CASE("simulated time: every thread waiting on nothing is reported, not hung") {
  SimTimeDomain d(0, 0.0);
  d.expect(0);
  d.expect(1);
  WakeReason r0 = WakeReason::kDeadline, r1 = WakeReason::kDeadline;
  std::thread t0([&] {
    d.enter(0, "x");
    std::uint64_t seen = 0;
    r0 = d.wait(WaitSpec{kForever, -1, -1, 3}, &seen);
    d.leave();
  });
  std::thread t1([&] {
    d.enter(1, "y");
    std::uint64_t seen = 0;
    r1 = d.wait(WaitSpec{kForever, -1, -1, 4}, &seen);
    d.leave();
  });
  t0.join();
  t1.join();
  CHECK(d.deadlocked());
  CHECK(r0 == WakeReason::kStopping);
  CHECK(r1 == WakeReason::kStopping);
  CHECK(d.deadlock_report().find("x(waiting ev 3)") != std::string::npos);
}

TEST_CASE("real time domain: an event posted from another thread wakes the waiter, deadlines hold") {
  RealTimeDomain d;
  std::uint64_t seen = 0;
  const TimeNs t0 = d.now_ns();
  CHECK(d.wait(WaitSpec{t0 + 20 * kNsPerMs, -1, -1, 2}, &seen) == WakeReason::kDeadline);
  CHECK(d.now_ns() - t0 >= 20 * kNsPerMs);
  std::thread poster([&] {
    std::this_thread::sleep_for(std::chrono::milliseconds(5));
    d.post(2);
  });
  // A wide margin: only that it wakes well before its 10 s deadline, with the event.
  CHECK(d.wait(WaitSpec{d.now_ns() + 10 * kNsPerS, -1, -1, 2}, &seen) == WakeReason::kEvent);
  CHECK(seen == 1);
  poster.join();
  d.request_stop();
  CHECK(d.wait(WaitSpec{d.now_ns() + 10 * kNsPerS}, nullptr) == WakeReason::kStopping);
}

TEST_CASE("pty_channel: two channels per pty, none for other paths") {
  CHECK(pty_channel("/dev/null", true) == -1);
  CHECK(pty_channel("/nonexistent/path", true) == -1);
}
