// SCIP 2.0 parser throughput: MD frames of the URG-04LX's full 682-step scan through the streaming
// parser (checksums of every line) and the value decoder, and the real GD capture.
#include <benchmark/benchmark.h>

#include <fstream>
#include <iterator>
#include <string>
#include <vector>

#include "drivers/scip/scip_codec.hpp"

using namespace splam::drivers::scip;

namespace {

std::string line_with_sum(const std::string& s) { return s + checksum(s) + "\n"; }

std::string md_frame(std::uint32_t ts, std::size_t n_values) {
  std::string out = "MD0044072501000\n99b\n";
  std::string t(4, '0');
  encode_chars(ts, 4, t);
  out += line_with_sum(t);
  std::string data;
  for (std::size_t i = 0; i < n_values; ++i) {
    char v[3];
    encode_chars(static_cast<std::uint32_t>(20 + (i * 37) % 5500), 3, v);
    data.append(v, 3);
  }
  for (std::size_t i = 0; i < data.size(); i += 64) out += line_with_sum(data.substr(i, 64));
  return out + "\n";
}

void BM_ParseMdStream(benchmark::State& state) {
  std::string stream;
  for (int i = 0; i < 100; ++i) stream += md_frame(static_cast<std::uint32_t>(i * 100), 682);
  ReplyParser parser;
  std::array<std::uint32_t, 800> values{};
  std::size_t frames = 0;
  for (auto _ : state) {
    std::size_t used = 0;
    while (used < stream.size()) {
      Reply r;
      bool got = false;
      used += parser.push(std::span<const char>(stream.data() + used, stream.size() - used), &r, &got);
      if (got && decode_scan_values(r, values) == 682) ++frames;
    }
  }
  benchmark::DoNotOptimize(frames);
  state.SetBytesProcessed(static_cast<std::int64_t>(state.iterations() * stream.size()));
  state.counters["frames/s"] = benchmark::Counter(static_cast<double>(frames), benchmark::Counter::kIsRate);
}
BENCHMARK(BM_ParseMdStream);

void BM_ParseRealCapture(benchmark::State& state) {
  std::ifstream f(std::string(SPLAM_SOURCE_DIR) + "/../shared/data/scip/urg04lx-ug01-gd-0044-0725-01.bin",
                  std::ios::binary);
  const std::string bytes((std::istreambuf_iterator<char>(f)), {});
  if (bytes.empty()) {
    state.SkipWithError("real capture not found (../shared/data/scip)");
    return;
  }
  std::array<std::uint32_t, 800> values{};
  for (auto _ : state) {
    Reply r;
    const auto e = parse_reply(bytes, &r);
    benchmark::DoNotOptimize(e);
    benchmark::DoNotOptimize(decode_scan_values(r, values));
  }
  state.SetBytesProcessed(static_cast<std::int64_t>(state.iterations() * bytes.size()));
}
BENCHMARK(BM_ParseRealCapture);

}  // namespace

BENCHMARK_MAIN();
