// The byte faults of splamd --sim's links: what comes out for what goes in, at the configured
// rates, the same for the same seed, and the cable-pull windows.
#include <catch2/catch.hpp>

#include <bit>
#include <cmath>
#include <cstdint>
#include <cstring>
#include <vector>

#include "hil_mocks/faults/fault_injector.hpp"

using splam::hil::faults::FaultInjector;
using splam::hil::faults::FaultParams;

namespace {

std::vector<std::uint8_t> pattern(std::size_t n) {
  std::vector<std::uint8_t> v(n);
  for (std::size_t i = 0; i < n; ++i) v[i] = static_cast<std::uint8_t>(i * 37 + 11);
  return v;
}

// Within 5 standard deviations of the binomial's mean.
void check_rate(std::uint64_t count, std::size_t n, double p) {
  const double mean = p * static_cast<double>(n), sd = std::sqrt(mean * (1.0 - p));
  INFO("count " << count << ", expected " << mean << " +- " << 5 * sd);
  CHECK(std::abs(static_cast<double>(count) - mean) <= 5.0 * sd);
}

}  // namespace

TEST_CASE("fault injector: without faults every byte passes unchanged, whatever the chunking", "[hil][faults]") {
  FaultInjector f(FaultParams{}, 1);
  const auto in = pattern(10000);
  std::vector<std::uint8_t> out;
  for (std::size_t i = 0; i < in.size(); i += 333)
    f.apply(std::span<const std::uint8_t>(in).subspan(i, std::min<std::size_t>(333, in.size() - i)), out);
  CHECK(out == in);
  CHECK(f.counts().bytes_in == 10000);
  CHECK(f.counts().bytes_out == 10000);
}

TEST_CASE("fault injector: bit flips at their rate, one bit each, the same for the same seed", "[hil][faults]") {
  FaultParams p;
  p.bit_flip_rate = 1e-3;
  const auto in = pattern(1'000'000);
  std::vector<std::uint8_t> a, b, c;
  FaultInjector fa(p, 7), fb(p, 7), fc(p, 8);
  fa.apply(in, a);
  fb.apply(in, b);
  fc.apply(in, c);
  REQUIRE(a.size() == in.size());
  CHECK(a == b);  // seeded: the same faults at the same bytes
  CHECK(a != c);
  std::uint64_t differing = 0;
  for (std::size_t i = 0; i < in.size(); ++i) {
    if (a[i] == in[i]) continue;
    ++differing;
    CHECK(std::popcount(static_cast<unsigned>(a[i] ^ in[i])) == 1);
  }
  CHECK(differing == fa.counts().flipped);
  check_rate(fa.counts().flipped, in.size(), 1e-3);
}

TEST_CASE("fault injector: drops and duplicates change the length by their counts", "[hil][faults]") {
  FaultParams p;
  p.drop_rate = 2e-3;
  p.duplicate_rate = 1e-3;
  const auto in = pattern(500'000);
  std::vector<std::uint8_t> out;
  FaultInjector f(p, 3);
  f.apply(in, out);
  const auto& k = f.counts();
  CHECK(out.size() == in.size() - k.dropped + k.duplicated);
  CHECK(k.bytes_out == out.size());
  check_rate(k.dropped, in.size(), 2e-3);
  check_rate(k.duplicated, in.size(), 1e-3);
}

TEST_CASE("fault injector: a burst replaces burst_bytes bytes, across chunk boundaries", "[hil][faults]") {
  FaultParams p;
  p.burst_rate = 1e-4;
  p.burst_bytes = 16;
  const auto in = pattern(400'000);
  std::vector<std::uint8_t> out;
  FaultInjector f(p, 5);
  for (std::size_t i = 0; i < in.size(); i += 10)  // chunks shorter than a burst
    f.apply(std::span<const std::uint8_t>(in).subspan(i, 10), out);
  REQUIRE(out.size() == in.size());
  const auto& k = f.counts();
  REQUIRE(k.bursts > 0);
  CHECK(k.burst_bytes <= 16 * k.bursts);
  CHECK(k.burst_bytes > 16 * (k.bursts - 1));  // only the last may be cut by the end
  check_rate(k.bursts, in.size() - k.burst_bytes, 1e-4);
  std::size_t changed = 0;
  for (std::size_t i = 0; i < in.size(); ++i) changed += out[i] != in[i];
  CHECK(changed <= k.burst_bytes);
  CHECK(changed > k.burst_bytes * 200 / 256 - 50);  // random bytes differ 255 times in 256
}

TEST_CASE("fault injector: the cable is out over [from, to) of each outage", "[hil][faults]") {
  FaultParams p;
  p.outages_s = {60.0, 65.0, 100.0, 100.5};
  FaultInjector f(p, 1);
  CHECK(f.outage_at(59.999) == -1);
  CHECK(f.outage_at(60.0) == 0);
  CHECK(f.outage_at(64.999) == 0);
  CHECK(f.outage_at(65.0) == -1);
  CHECK(f.outage_at(100.2) == 1);
  CHECK(f.outage_at(100.5) == -1);
}

TEST_CASE("fault injector: bad settings are named", "[hil][faults]") {
  const char* key = "";
  FaultParams p;
  CHECK(p.problem(&key) == nullptr);
  p.drop_rate = 1.5;
  CHECK(p.problem(&key) != nullptr);
  CHECK(std::strcmp(key, "drop_rate") == 0);
  p = {};
  p.bit_flip_rate = 0.6;
  p.duplicate_rate = 0.6;
  CHECK(p.problem(&key) != nullptr);
  p = {};
  p.burst_bytes = 0;
  CHECK(p.problem(&key) != nullptr);
  CHECK(std::strcmp(key, "burst_bytes") == 0);
  p = {};
  p.outages_s = {60.0};
  CHECK(p.problem(&key) != nullptr);
  CHECK(std::strcmp(key, "outages_s") == 0);
  p.outages_s = {60.0, 65.0, 64.0, 70.0};
  CHECK(p.problem(&key) != nullptr);
  CHECK(std::strcmp(key, "outages_s") == 0);
}
