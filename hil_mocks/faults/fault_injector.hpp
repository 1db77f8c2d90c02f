#pragma once
// Byte faults on a link between a driver and an emulated device (splamd --sim's
// [sim.faults.arcos] and [sim.faults.scip]): on a seeded schedule each byte may have one bit
// flipped, be dropped, be sent twice, or start a burst of random bytes that replace it and the
// ones after it; and the link may be down (the cable pulled) over configured windows. One
// injector per direction of a link. Pure: its state is the PRNG and the counters, time comes in.
#include <cstdint>
#include <span>
#include <vector>

namespace splam::hil::faults {

struct FaultParams {
  double bit_flip_rate = 0.0;   // per byte: one of its bits flipped
  double drop_rate = 0.0;       // per byte: lost
  double duplicate_rate = 0.0;  // per byte: sent twice
  double burst_rate = 0.0;      // per byte: a burst starts here ...
  int burst_bytes = 8;          // ... and this many bytes are replaced by random ones
  // The cable pulled: [from, to) pairs in seconds from the start of the run, in order.
  std::vector<double> outages_s;

  bool corrupts() const { return bit_flip_rate > 0 || drop_rate > 0 || duplicate_rate > 0 || burst_rate > 0; }
  /// nullptr when valid, else what is wrong, and `key` the setting (rates in [0, 1] summing to
  /// at most 1, burst_bytes >= 1, outages as increasing non-overlapping pairs).
  const char* problem(const char** key) const;
};

struct FaultCounts {
  std::uint64_t bytes_in = 0, bytes_out = 0;
  std::uint64_t flipped = 0, dropped = 0, duplicated = 0, bursts = 0, burst_bytes = 0;
};

class FaultInjector {
 public:
  FaultInjector(const FaultParams& params, std::uint64_t seed);

  /// What reaches the other end for the bytes `in` sent (appended to `out`).
  void apply(std::span<const std::uint8_t> in, std::vector<std::uint8_t>& out);
  /// The outage the link is in at t_s (seconds from the start of the run), or -1.
  int outage_at(double t_s) const;
  const FaultCounts& counts() const { return counts_; }
  const FaultParams& params() const { return params_; }

 private:
  std::uint64_t next();   // splitmix64: the same sequence on every platform
  double uniform();       // [0, 1)
  FaultParams params_;
  std::uint64_t state_;
  int burst_left_ = 0;
  FaultCounts counts_;
};

}  // namespace splam::hil::faults
