#include "hil_mocks/faults/fault_injector.hpp"

#include <utility>

namespace splam::hil::faults {

const char* FaultParams::problem(const char** key) const {
  const auto bad = [&](const char* k, const char* why) {
    *key = k;
    return why;
  };
  const std::pair<const char*, double> rates[] = {
      {"bit_flip_rate", bit_flip_rate}, {"drop_rate", drop_rate}, {"duplicate_rate", duplicate_rate}, {"burst_rate", burst_rate}};
  for (const auto& [k, r] : rates)
    if (!(r >= 0.0 && r <= 1.0)) return bad(k, "must be in [0, 1]");
  if (bit_flip_rate + drop_rate + duplicate_rate + burst_rate > 1.0)
    return bad("bit_flip_rate", "the four rates add up to more than 1");
  if (burst_bytes < 1) return bad("burst_bytes", "must be at least 1");
  if (outages_s.size() % 2 != 0) return bad("outages_s", "must hold [from, to) pairs: an even count of times");
  for (std::size_t i = 0; i < outages_s.size(); ++i) {
    if (!(outages_s[i] >= 0.0)) return bad("outages_s", "a time is negative");
    if (i > 0 && !(outages_s[i] > outages_s[i - 1]))
      return bad("outages_s", "the times must increase (each outage ends after it starts and before the next)");
  }
  return nullptr;
}

FaultInjector::FaultInjector(const FaultParams& params, std::uint64_t seed)
    : params_(params), state_(seed * 0x9E3779B97F4A7C15ull + 0xD1B54A32D192ED03ull) {}

std::uint64_t FaultInjector::next() {
  std::uint64_t z = (state_ += 0x9E3779B97F4A7C15ull);
  z = (z ^ (z >> 30)) * 0xBF58476D1CE4E5B9ull;
  z = (z ^ (z >> 27)) * 0x94D049BB133111EBull;
  return z ^ (z >> 31);
}

double FaultInjector::uniform() { return static_cast<double>(next() >> 11) * 0x1.0p-53; }

void FaultInjector::apply(std::span<const std::uint8_t> in, std::vector<std::uint8_t>& out) {
  counts_.bytes_in += in.size();
  const std::size_t before = out.size();
  if (!params_.corrupts()) {
    out.insert(out.end(), in.begin(), in.end());
    counts_.bytes_out += in.size();
    return;
  }
  const double f = params_.bit_flip_rate, d = f + params_.drop_rate, u = d + params_.duplicate_rate,
               b = u + params_.burst_rate;
  for (const std::uint8_t byte : in) {
    if (burst_left_ > 0) {
      --burst_left_;
      ++counts_.burst_bytes;
      out.push_back(static_cast<std::uint8_t>(next()));
      continue;
    }
    const double r = uniform();
    if (r < f) {
      ++counts_.flipped;
      out.push_back(static_cast<std::uint8_t>(byte ^ (1u << (next() % 8))));
    } else if (r < d) {
      ++counts_.dropped;
    } else if (r < u) {
      ++counts_.duplicated;
      out.push_back(byte);
      out.push_back(byte);
    } else if (r < b) {
      ++counts_.bursts;
      ++counts_.burst_bytes;
      burst_left_ = params_.burst_bytes - 1;
      out.push_back(static_cast<std::uint8_t>(next()));
    } else {
      out.push_back(byte);
    }
  }
  counts_.bytes_out += out.size() - before;
}

int FaultInjector::outage_at(double t_s) const {
  for (std::size_t i = 0; i + 1 < params_.outages_s.size(); i += 2)
    if (t_s >= params_.outages_s[i] && t_s < params_.outages_s[i + 1]) return static_cast<int>(i / 2);
  return -1;
}

}  // namespace splam::hil::faults
