#pragma once
// `splamd --replay`: the devices' side of a recording. Two ptys stand where the P3DX and the
// URG-04LX were; each byte the daemon read from a device is written to it again at the simulated
// time it was read, so the unchanged drivers and pipeline see the run again. What the daemon
// writes is read and dropped (the recording's own copy of it is not needed to replay).
#include <atomic>
#include <cstdint>
#include <utility>
#include <string>
#include <vector>

#include "core/geometry/pose2.hpp"
#include "drivers/serial/pty.hpp"
#include "firmware_host/record/recording.hpp"
#include "rt/time_domain.hpp"

namespace splam::host::daemon {

class ReplayFeeder {
 public:
  ReplayFeeder(rt::TimeDomain& domain, std::string link_dir);

  /// The config text a recording was made with (its header), for the replay to run as the run did.
  static bool read_config(const std::string& file, std::string& toml, std::string* error);
  /// Reads and checks the whole recording: false (naming the record) when it is corrupt in the
  /// middle; a recording cut short loads up to its last whole record and sets warning().
  bool load(const std::string& file, std::string* error);
  const std::string& warning() const { return warning_; }
  core::Pose2 start_pose() const { return start_pose_; }
  std::uint64_t seed() const { return header_.seed; }
  std::size_t records() const { return records_.size(); }
  /// Scans the recorded run localized (its end note), 0 when not known (a recording cut short).
  std::uint64_t recorded_scans() const { return recorded_scans_; }
  /// The scan at which the recorded run applied the pose-graph optimization it began at scan
  /// `begun` (its "graph begun=K applied=M" notes); kNever when it never did (the run ended
  /// first); kNotNoted when the recording does not say (the replay then uses the --sim rule).
  static constexpr std::uint64_t kNever = ~std::uint64_t{0}, kNotNoted = kNever - 1;
  std::uint64_t graph_applied_at(std::uint64_t begun) const;

  bool open(std::string* error);
  std::string arcos_link() const { return link_dir_ + "/p3dx"; }
  std::string scip_link() const { return link_dir_ + "/urg"; }

  /// The thread's body, in the domain's `slot`, until stop().
  void run(int slot);
  void stop() { stop_.store(true); }
  /// Every record has been fed.
  bool finished() const { return finished_.load(); }

 private:
  rt::TimeDomain& domain_;
  std::string link_dir_;
  record::Header header_;
  std::vector<record::Record> records_;
  std::string warning_;
  std::uint64_t recorded_scans_ = 0;
  std::vector<std::pair<std::uint64_t, std::uint64_t>> graph_applies_;  // begun, applied
  core::Pose2 start_pose_;
  drivers::PtyPair arcos_, scip_;
  // Per device, in the order its thread read and wrote: a read is fed again once its time has
  // come and the daemon has written everything it wrote before that read (cause before effect).
  struct Feed {
    rt::TimeNs t_ns = 0;
    std::uint64_t tx_before = 0;  // bytes the host had written to the device before this read
    std::size_t record = 0;
  };
  struct Device {
    drivers::PtyPair* pty = nullptr;
    std::vector<Feed> feeds;
    std::size_t next = 0;
    std::uint64_t tx_seen = 0;
  };
  Device devices_[2];
  std::atomic<bool> stop_{false}, finished_{false};
};

}  // namespace splam::host::daemon
