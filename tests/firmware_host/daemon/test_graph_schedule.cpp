// Pose-graph corrections in the daemon: solved on the graph thread while scans go on, applied at
// a fixed scan (begun + [graph] apply_after_scans under --sim and --replay), noted in the
// recording, and applied where the recording says in a replay (on the robot, the scan after the
// solve finished), so that runs repeat bit for bit with the graph at work.
#include <catch2/catch.hpp>

#include <algorithm>
#include <cstdio>
#include <filesystem>
#include <fstream>
#include <string>
#include <vector>

#include "firmware_host/record/recording.hpp"
#include "splamd_process.hpp"

namespace fs = std::filesystem;
using namespace splam::host;
using splam::test::estimate_columns;
using splam::test::fresh_dir;
using splam::test::run;
using splam::test::slurp;
using splam::test::summary;

namespace {

/// config/sim.toml with loops closed early and often (small submaps, a low trigger), so that a
/// short run optimizes the graph several times.
std::string busy_graph_config(const fs::path& dir) {
  std::string s = slurp(splam::test::source_dir() / "config" / "sim.toml");
  const std::size_t at = s.find("[graph]\n");
  REQUIRE(at != std::string::npos);
  s.insert(at + 8, "submap_nodes = 2\nloop_submap_gap = 1\nloop_trigger_m = 0.002\nloop_trigger_rad = 0.0005\napply_after_scans = 2\n");
  const fs::path p = dir / "sim-busy-graph.toml";
  std::ofstream(p) << s;
  return p.string();
}

struct GraphNote {
  unsigned long long begun = 0, applied = 0;
  bool never = false;
};

std::vector<GraphNote> graph_notes(const fs::path& rec) {
  record::RecordingReader r;
  std::string err;
  REQUIRE(r.open(rec.string(), &err));
  std::vector<GraphNote> out;
  record::Record x;
  while (r.next(x) == record::RecordingReader::Next::kRecord) {
    if (x.stream != record::kNote) continue;
    const std::string n(x.bytes.begin(), x.bytes.end());
    GraphNote g;
    char word[8] = {};
    if (std::sscanf(n.c_str(), "graph begun=%llu applied=%llu", &g.begun, &g.applied) == 2) {
      out.push_back(g);
    } else if (std::sscanf(n.c_str(), "graph begun=%llu applied=%7s", &g.begun, word) == 2) {
      g.never = std::string(word) == "never";
      REQUIRE(g.never);
      out.push_back(g);
    }
  }
  return out;
}

/// The recording with each applied note moved `later` scans on (the header and every other
/// record as they were).
void shift_notes(const fs::path& from, const fs::path& to, unsigned long long later) {
  record::RecordingReader r;
  record::RecordingWriter w;
  std::string err;
  REQUIRE(r.open(from.string(), &err));
  REQUIRE(w.open(to.string(), r.header(), &err));
  record::Record x;
  while (r.next(x) == record::RecordingReader::Next::kRecord) {
    GraphNote g;
    const std::string n(x.bytes.begin(), x.bytes.end());
    if (x.stream == record::kNote && std::sscanf(n.c_str(), "graph begun=%llu applied=%llu", &g.begun, &g.applied) == 2) {
      const std::string moved = "graph begun=" + std::to_string(g.begun) + " applied=" + std::to_string(g.applied + later);
      x.bytes.assign(moved.begin(), moved.end());
    }
    REQUIRE(w.append(x.stream, x.t_ns, x.bytes, &err));
  }
  REQUIRE(w.finish(&err));
}

}  // namespace

TEST_CASE("splamd --sim: graph corrections land at a fixed scan, repeat at two speeds, and the replay applies them where noted") {
  const fs::path d = fresh_dir("graph-schedule");
  const std::string cfg = busy_graph_config(d);
  const fs::path rec = d / "run.splamrec";
  const std::vector<std::string> base = {"--sim", "--config", cfg, "--world", "corridors", "--seed", "3", "--duration", "20", "--quiet"};
  auto with = [&](const std::vector<std::string>& extra, const std::string& out) {
    return splam::test::run_with(base, extra, d, out);
  };
  REQUIRE(with({"--record", rec.string()}, "a") == 0);
  REQUIRE(with({"--speed", "4"}, "b") == 0);  // 20 s simulated in 5 s of wall time
  const std::string a = slurp(d / "a" / "trajectory.csv");
  REQUIRE(a.size() > 1000);
  const auto optimizations = summary(d / "a")["graph_optimizations"].get<std::uint64_t>();
  INFO("graph optimizations applied: " << optimizations);
  REQUIRE(optimizations >= 3);  // the graph was at work
  CHECK(slurp(d / "b" / "trajectory.csv") == a);

  // Each optimization noted with its scan: begun + apply_after_scans, one at a time.
  const std::vector<GraphNote> notes = graph_notes(rec);
  std::size_t applied = 0;
  for (std::size_t i = 0; i < notes.size(); ++i) {
    if (notes[i].never) {
      CHECK(i + 1 == notes.size());  // only the last can be left unapplied, at the end of the run
      continue;
    }
    ++applied;
    CHECK(notes[i].applied == notes[i].begun + 2);
    if (i > 0) CHECK(notes[i].begun >= notes[i - 1].applied);
  }
  CHECK(applied >= optimizations);  // a solve that failed is noted too, and moves nothing

  // The replay: bit for bit; and it follows the notes, not its own rule (the robot's notes say
  // "the first scan after the solve finished", which no rule can know).
  REQUIRE(run({"--replay", rec.string(), "--quiet", "--out", (d / "replay").string()}, d / "replay.log") == 0);
  CHECK(estimate_columns(d / "replay") == estimate_columns(d / "a"));
  const fs::path later = d / "later.splamrec";
  shift_notes(rec, later, 3);
  REQUIRE(run({"--replay", later.string(), "--quiet", "--out", (d / "later").string()}, d / "later.log") == 0);
  CHECK(estimate_columns(d / "later") != estimate_columns(d / "a"));
  CHECK(summary(d / "later")["graph_optimizations"].get<std::uint64_t>() >= 1);
  fs::remove_all(d);
}
