#include "firmware_host/daemon/replay_feeder.hpp"

#include <algorithm>
#include <cstdio>
#include <filesystem>
#include <nlohmann/json.hpp>

namespace splam::host::daemon {

ReplayFeeder::ReplayFeeder(rt::TimeDomain& domain, std::string link_dir)
    : domain_(domain), link_dir_(std::move(link_dir)) {
  arcos_.attach(&domain);
  scip_.attach(&domain);
}

bool ReplayFeeder::read_config(const std::string& file, std::string& toml, std::string* error) {
  record::RecordingReader r;
  if (!r.open(file, error)) return false;
  toml = r.header().config_toml;
  return true;
}

bool ReplayFeeder::load(const std::string& file, std::string* error) {
  record::RecordingReader::Next ending = record::RecordingReader::Next::kEnd;
  std::string problem;
  if (!record::read_all(file, header_, records_, ending, &problem)) {
    if (error) *error = problem.empty() ? file + ": cannot be read" : problem;
    return false;
  }
  if (ending == record::RecordingReader::Next::kTruncated)
    warning_ = problem + " (replaying the " + std::to_string(records_.size()) + " whole records before it)";
  devices_[0].pty = &arcos_;
  devices_[1].pty = &scip_;
  std::uint64_t tx[2] = {0, 0};
  for (std::size_t i = 0; i < records_.size(); ++i) {
    const record::Record& r = records_[i];
    const int dev = r.stream == record::kArcosRx || r.stream == record::kArcosTx ? 0
                    : r.stream == record::kScipRx || r.stream == record::kScipTx ? 1 : -1;
    if (r.stream == record::kNote) {
      const std::string note(r.bytes.begin(), r.bytes.end());
      unsigned long long begun = 0, applied = 0;
      char never[6] = {};
      if (note.rfind("scans=", 0) == 0) {
        recorded_scans_ = std::stoull(note.substr(6));
      } else if (std::sscanf(note.c_str(), "graph begun=%llu applied=%llu", &begun, &applied) == 2) {
        graph_applies_.emplace_back(begun, applied);
      } else if (std::sscanf(note.c_str(), "graph begun=%llu applied=%5s", &begun, never) == 2 &&
                 std::string(never) == "never") {
        graph_applies_.emplace_back(begun, kNever);
      }
    }
    if (dev < 0) continue;
    if (r.stream == record::kArcosTx || r.stream == record::kScipTx)
      tx[dev] += r.bytes.size();
    else
      devices_[dev].feeds.push_back({r.t_ns, tx[dev], i});
  }
  try {
    const nlohmann::json meta = nlohmann::json::parse(header_.metadata_json);
    if (meta.contains("start_pose") && meta["start_pose"].size() == 3)
      start_pose_ = {meta["start_pose"][0].get<double>(), meta["start_pose"][1].get<double>(),
                     meta["start_pose"][2].get<double>()};
  } catch (const std::exception& e) {
    if (error) *error = file + ": its metadata is not JSON: " + e.what();
    return false;
  }
  return true;
}

bool ReplayFeeder::open(std::string* error) {
  std::error_code ec;
  std::filesystem::create_directories(link_dir_, ec);
  return arcos_.open(error) && scip_.open(error) && arcos_.link_to(arcos_link(), error) &&
         scip_.link_to(scip_link(), error);
}

void ReplayFeeder::run(int slot) {
  domain_.enter(slot, "replay");
  std::uint8_t junk[1024];
  while (!stop_.load()) {
    rt::WaitSpec w;
    w.deadline_ns = domain_.now_ns() + 100 * rt::kNsPerMs;
    for (const Device& d : devices_)
      if (d.next < d.feeds.size() && d.tx_seen >= d.feeds[d.next].tx_before)
        w.deadline_ns = std::min(w.deadline_ns, d.feeds[d.next].t_ns);
    w.fd = arcos_.master_fd();
    w.channel = rt::pty_channel(arcos_.slave_path(), false);
    w.fd2 = scip_.master_fd();
    w.channel2 = rt::pty_channel(scip_.slave_path(), false);
    if (domain_.wait(w, nullptr) == rt::WakeReason::kStopping) break;
    const rt::TimeNs now = domain_.now_ns();
    bool done = true;
    for (Device& d : devices_) {
      for (;;) {
        const drivers::IoResult r = d.pty->read_master(junk, 0);
        if (r.status != drivers::IoStatus::kOk || r.bytes == 0) break;
        d.tx_seen += r.bytes;
      }
      while (d.next < d.feeds.size() && d.feeds[d.next].t_ns <= now && d.tx_seen >= d.feeds[d.next].tx_before)
        (void)d.pty->write_master(records_[d.feeds[d.next++].record].bytes, 200);
      done = done && d.next == d.feeds.size();
    }
    if (done) finished_.store(true);
  }
  domain_.leave();
}

std::uint64_t ReplayFeeder::graph_applied_at(std::uint64_t begun) const {
  for (const auto& [b, a] : graph_applies_)
    if (b == begun) return a;
  return kNotNoted;
}

}  // namespace splam::host::daemon
