// ARCOS: codec parse throughput (MB/s) and, in real time over a pty against the emulated P3DX,
// link-loss detection and reconnect times (unplug = pty closed; silent = SIPs stop).
#include <benchmark/benchmark.h>

#include <unistd.h>

#include <chrono>
#include <filesystem>
#include <random>
#include <string>
#include <thread>
#include <vector>

#include "drivers/arcos/arcos_client.hpp"
#include "drivers/arcos/arcos_codec.hpp"
#include "hil_mocks/p3dx/p3dx_emulator.hpp"
#include "hil_mocks/p3dx/p3dx_pty_server.hpp"
#include "hil_mocks/p3dx/p3dx_wire.hpp"
#include "rt/clock.hpp"

using namespace splam;
namespace arcos = splam::drivers::arcos;

namespace {

std::vector<std::uint8_t> sip_stream(std::size_t bytes) {
  std::vector<std::uint8_t> out;
  std::uint16_t x = 0;
  while (out.size() < bytes) {
    hil::p3dx::PacketWriter w(0x33);
    w.u16(x++ & 0x7FFF).u16(0).s16(100).s16(300).s16(300).u8(130).u16(0).s16(0).u16(0x1F).u8(0).u8(16);
    for (int i = 0; i < 16; ++i) w.u8(static_cast<std::uint8_t>(i)).u16(5000);
    w.u8(0).u8(0).u8(0).u8(0xFF).u8(0xFF).u16(130).u8(0).s16(0).u16(0).s16(0).u8(0x81).u8(0);
    const auto f = w.finish();
    out.insert(out.end(), f.begin(), f.end());
  }
  return out;
}

void BM_ArcosParseSipStream(benchmark::State& state) {
  const auto data = sip_stream(1 << 20);
  arcos::PacketParser parser;
  arcos::Packet p;
  arcos::Sip s;
  std::int64_t sips = 0;
  for (auto _ : state) {
    std::span<const std::uint8_t> in(data);
    for (;;) {
      bool got = false;
      in = in.subspan(parser.feed(in, p, got));
      if (got && arcos::decode_sip(p, s) == arcos::DecodeStatus::kOk) ++sips;
      if (!got && in.empty()) break;
    }
    benchmark::DoNotOptimize(s);
  }
  state.SetBytesProcessed(static_cast<std::int64_t>(state.iterations()) * static_cast<std::int64_t>(data.size()));
  state.counters["sips"] = benchmark::Counter(static_cast<double>(sips), benchmark::Counter::kIsRate);
}
BENCHMARK(BM_ArcosParseSipStream)->Unit(benchmark::kMillisecond);

void BM_ArcosParseNoise(benchmark::State& state) {
  std::vector<std::uint8_t> data(1 << 20);
  std::mt19937 rng(5);
  for (auto& b : data) b = static_cast<std::uint8_t>(rng());
  for (std::size_t i = 0; i + 2 < data.size(); i += 500) {  // frequent false headers
    data[i] = 0xFA;
    data[i + 1] = 0xFB;
  }
  arcos::PacketParser parser;
  arcos::Packet p;
  for (auto _ : state) {
    std::span<const std::uint8_t> in(data);
    for (;;) {
      bool got = false;
      in = in.subspan(parser.feed(in, p, got));
      if (!got && in.empty()) break;
    }
  }
  state.SetBytesProcessed(static_cast<std::int64_t>(state.iterations()) * static_cast<std::int64_t>(data.size()));
}
BENCHMARK(BM_ArcosParseNoise)->Unit(benchmark::kMillisecond);

void BM_ArcosEncodeVel(benchmark::State& state) {
  arcos::Frame f;
  int v = 0;
  for (auto _ : state) {
    arcos::encode_int(arcos::Cmd::kVel, (v++ % 2000) - 1000, f);
    benchmark::DoNotOptimize(f);
  }
}
BENCHMARK(BM_ArcosEncodeVel);

// Real time over a pty: the emulator on its thread, the client stepped every 10 ms here.
struct RealRig {
  hil::World world = hil::World::load_string(R"({"format": "splam-world/1", "name": "hall",
      "start": {"x": 1.5, "y": 1.5, "theta": 0.0},
      "walls": [{"type": "polyline", "points": [[0, 0], [30, 0], [30, 5], [0, 5]], "closed": true}]})", "hall");
  hil::p3dx::P3dxEmulator emu{world, {}};
  hil::p3dx::P3dxPtyServer server{emu};
  rt::MonotonicClock clock;
  hil::p3dx::P3dxRealtimeRunner runner{server, clock};
  arcos::ArcosClient client;
  std::string link = (std::filesystem::temp_directory_path() / ("splam-bench-arcos-" + std::to_string(::getpid()))).string();

  bool setup() {
    std::string err;
    if (!server.open(&err) || !server.link_to(link, &err)) return false;
    arcos::ArcosParams p;
    p.port = link;
    if (client.configure(p, &err) != arcos::ArcosStatus::kOk) return false;
    runner.start();
    client.activate(clock.now_ns(), &err);
    return wait_state(arcos::ClientState::kActive, 5000) >= 0;
  }
  ~RealRig() {
    runner.stop();
    std::filesystem::remove(link);
  }
  // Steps the client every 10 ms until `s`; returns the elapsed ms or -1.
  double wait_state(arcos::ClientState s, int timeout_ms) {
    const rt::TimeNs t0 = clock.now_ns();
    while (clock.now_ns() - t0 < timeout_ms * rt::kNsPerMs) {
      client.step(clock.now_ns());
      if (client.state() == s) return static_cast<double>(clock.now_ns() - t0) / 1e6;
      std::this_thread::sleep_for(std::chrono::milliseconds(10));
    }
    return -1.0;
  }
};

void BM_ArcosUnplugReplug(benchmark::State& state) {
  RealRig rig;
  if (!rig.setup()) {
    state.SkipWithError("could not connect to the emulator");
    return;
  }
  double detect_sum = 0, reconnect_sum = 0, detect_max = 0, reconnect_max = 0;
  for (auto _ : state) {
    rig.wait_state(arcos::ClientState::kLinkLost, 300);  // run a little connected
    rig.runner.stop();
    rig.server.close();  // unplug
    const double detect = rig.wait_state(arcos::ClientState::kLinkLost, 2000);
    std::string err;
    rig.server.open(&err);
    rig.server.link_to(rig.link, &err);
    rig.runner.start();  // replug
    const double reconnect = rig.wait_state(arcos::ClientState::kActive, 5000);
    state.SetIterationTime((detect + reconnect) / 1e3);
    detect_sum += detect;
    reconnect_sum += reconnect;
    detect_max = std::max(detect_max, detect);
    reconnect_max = std::max(reconnect_max, reconnect);
  }
  const double n = static_cast<double>(state.iterations());
  state.counters["detect_ms_mean"] = detect_sum / n;
  state.counters["detect_ms_max"] = detect_max;
  state.counters["reconnect_ms_mean"] = reconnect_sum / n;
  state.counters["reconnect_ms_max"] = reconnect_max;
}
BENCHMARK(BM_ArcosUnplugReplug)->Iterations(5)->UseManualTime()->Unit(benchmark::kMillisecond);

void BM_ArcosSilentLink(benchmark::State& state) {
  RealRig rig;
  if (!rig.setup()) {
    state.SkipWithError("could not connect to the emulator");
    return;
  }
  double detect_sum = 0, detect_max = 0, reconnect_sum = 0, reconnect_max = 0;
  for (auto _ : state) {
    rig.wait_state(arcos::ClientState::kLinkLost, 300);
    rig.runner.stop();  // the robot goes quiet, the port stays
    const double detect = rig.wait_state(arcos::ClientState::kLinkLost, 2000);
    rig.runner.start();
    const double reconnect = rig.wait_state(arcos::ClientState::kActive, 5000);
    state.SetIterationTime((detect + reconnect) / 1e3);
    detect_sum += detect;
    detect_max = std::max(detect_max, detect);
    reconnect_sum += reconnect;
    reconnect_max = std::max(reconnect_max, reconnect);
  }
  const double n = static_cast<double>(state.iterations());
  state.counters["detect_ms_mean"] = detect_sum / n;
  state.counters["detect_ms_max"] = detect_max;
  state.counters["reconnect_ms_mean"] = reconnect_sum / n;
  state.counters["reconnect_ms_max"] = reconnect_max;
}
BENCHMARK(BM_ArcosSilentLink)->Iterations(5)->UseManualTime()->Unit(benchmark::kMillisecond);

}  // namespace

BENCHMARK_MAIN();
