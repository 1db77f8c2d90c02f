#include "firmware_host/daemon/daemon.hpp"

#include <unistd.h>

#include <algorithm>
#include <atomic>
#include <bit>
#include <chrono>
#include <cmath>
#include <csignal>
#include <cstdarg>
#include <cstdio>
#include <fstream>
#include <limits>
#include <memory>
#include <numbers>
#include <optional>
#include <sstream>
#include <thread>
#include <vector>

#include "core/control/controller.hpp"
#include "core/localization/graph_mapper.hpp"
#include "core/localization/localizer.hpp"
#include "core/localization/loss_detector.hpp"
#include "core/relocalization/confirmation.hpp"
#include "core/relocalization/global_matcher.hpp"
#include "core/planner/srt_explorer.hpp"
#include "drivers/arcos/arcos_client.hpp"
#include "drivers/scip/urg_client.hpp"
#include "firmware_host/common/exit_codes.hpp"
#include "firmware_host/common/paths.hpp"
#include "firmware_host/config/config.hpp"
#include "firmware_host/daemon/ctl_socket.hpp"
#include "firmware_host/daemon/messages.hpp"
#include "firmware_host/daemon/motors_watch.hpp"
#include "firmware_host/daemon/replay_feeder.hpp"
#include "firmware_host/daemon/sd_notify.hpp"
#include "firmware_host/io/map_export.hpp"
#include "firmware_host/io/run_outputs.hpp"
#include "firmware_host/io/run_store.hpp"
#include "firmware_host/record/recording.hpp"
#include "hil_mocks/sim/sim_devices.hpp"
#include "hil_mocks/world/world.hpp"
#include "rt/alloc_counter.hpp"
#include "rt/mailbox.hpp"
#include "rt/mpsc_ring.hpp"
#include "rt/rt_setup.hpp"
#include "rt/spsc_ring.hpp"
#include "rt/time_domain.hpp"

namespace splam::host::daemon {

namespace fs = std::filesystem;
using core::Pose2;
using core::Vec2;

namespace {

volatile std::sig_atomic_t g_signal = 0;
void on_signal(int s) { g_signal = s; }

// Cycles: each thread also wakes on its input (bytes, a pose, a command), so these only bound how
// late a timeout, a keep-alive or a stale-pose stop can be.
constexpr TimeNs kArcosPeriodNs = 50 * rt::kNsPerMs;
constexpr TimeNs kControlPeriodNs = 50 * rt::kNsPerMs;
constexpr TimeNs kSupervisorPeriodNs = 100 * rt::kNsPerMs;
// The control thread's deadline as the ARCOS thread sees it: no command for three of its periods
// (and a SIP's worth more) and the robot is stopped, whatever the last command said.
constexpr TimeNs kCommandDeadlineNs = 3 * kControlPeriodNs + 50 * rt::kNsPerMs;
// The localization thread's: scans come in but no pose goes out for this long (normal: a scan
// period plus at most the 250 ms wait for its odometry).
constexpr TimeNs kLocalizationDeadlineNs = 500 * rt::kNsPerMs;
constexpr TimeNs kIoPeriodNs = 100 * rt::kNsPerMs;
constexpr TimeNs kPlannerIdleNs = 200 * rt::kNsPerMs;
constexpr double kBlockedGiveUp_s = 6.0;       // a goal braked for this long is given up
constexpr double kOdomExtrapolateMax_s = 0.3;  // beyond the last SIP, at its speed, at most this
constexpr TimeNs kOdomWaitMaxNs = 250 * rt::kNsPerMs;  // a SIP every 100 ms plus its time on the wire
constexpr TimeNs kOdomGapNs = 500 * rt::kNsPerMs;      // SIPs this far apart: the link was lost between
constexpr std::size_t kLatencyCapacity = 1 << 21;
constexpr double kSvgPathStep_m = 0.1;  // map.svg's paths: a point every this far
constexpr TimeNs kRelocTimeoutNs = 60 * rt::kNsPerS;  // lost this long: the robot stops, reported
constexpr int kMaxLossEvents = 64;                     // losses and relocalizations kept for the summary

double wrap_pi(double a) { return std::remainder(a, 2.0 * std::numbers::pi); }

/// Atomic replacement of an output: written beside it, then renamed over it.
template <typename Fn>
bool atomic_write(const fs::path& path, Fn&& write, std::string& err) {
  fs::path tmp = path;
  tmp += ".tmp";
  if (!write(tmp, err)) {
    std::error_code ec;
    fs::remove(tmp, ec);  // a full disk: the half-written copy goes, the last whole file stays
    return false;
  }
  std::error_code ec;
  fs::rename(tmp, path, ec);
  if (ec) {
    err = path.string() + ": " + ec.message();
    return false;
  }
  return true;
}

/// Splits what a port moved into recorder chunks. [rt]
class RecordTap final : public drivers::IoTap {
 public:
  RecordTap(rt::SpscRing<ByteChunk, 2048>& ring, const rt::Clock& clock, record::Stream rx, record::Stream tx)
      : ring_(ring), clock_(clock), rx_(rx), tx_(tx) {}
  void on_read(std::span<const std::uint8_t> b) override { push(rx_, b); }
  void on_written(std::span<const std::uint8_t> b) override { push(tx_, b); }
  bool enabled = false;

 private:
  void push(record::Stream s, std::span<const std::uint8_t> b) {
    if (!enabled) return;
    const TimeNs t = clock_.now_ns();
    while (!b.empty()) {
      ByteChunk c;
      c.t_ns = t;
      c.stream = static_cast<std::uint8_t>(s);
      c.len = static_cast<std::uint16_t>(std::min(b.size(), c.data.size()));
      std::copy_n(b.begin(), c.len, c.data.begin());
      (void)ring_.try_push(c);  // a full ring drops and counts (reported)
      b = b.subspan(c.len);
    }
  }
  rt::SpscRing<ByteChunk, 2048>& ring_;
  const rt::Clock& clock_;
  record::Stream rx_, tx_;
};

/// The map and tree as the io thread draws them (made on the planner thread, handed over whole).
struct MapSnapshot {
  std::vector<io::MapSpline> splines;
  std::vector<std::array<Vec2, 2>> tree_edges;
};

struct StatusMsg {
  TimeNs t_ns = 0;
  std::uint64_t scans = 0;
  int features = 0, nodes = 0;
  double quality = 0.0;
  std::uint8_t explorer_state = 0;
  bool paused = false, robot_connected = false, laser_streaming = false;
  double battery_v = 0.0;
};

class Daemon {
 public:
  Daemon(const DaemonOptions& o, SplamConfig cfg, std::string config_text)
      : opt_(o), cfg_(std::move(cfg)), config_text_(std::move(config_text)) {}
  int run();

 private:
  // Set-up.
  int prepare();
  void start_thread(std::thread& t, int slot, void (Daemon::*body)());
  void event(const char* fmt, ...) __attribute__((format(printf, 2, 3)));
  bool shutting_down() const { return shutdown_.load(std::memory_order_acquire); }
  void begin_shutdown(const char* why);

  // Threads.
  void arcos_thread();
  void scip_thread();
  void localization_thread();
  void control_thread();
  void planner_thread();
  void supervisor_thread();
  void io_thread();
  void graph_thread();

  // Helpers.
  Pose2 odom_at(TimeNs t_ns) const;
  /// The k-th newest SIP in the localization thread's odometry history (0: the newest; k < odom_count_).
  const OdomMsg& odom_back(std::size_t k = 0) const {
    return odom_hist_[(odom_head_ + odom_hist_.size() - 1 - k) % odom_hist_.size()];
  }
  void take_odometry();  // the localization thread's: the SIPs arcos pushed into its history
  void drain_io();
  void write_outputs(bool final_pass);
  std::string status_text() const;
  void handle_ctl(const CtlRequest& r, std::string& reply);
  /// The planner's step while lost: the global matcher on the last scan, its confirmation over
  /// scans, and on a confirmed place the localizer reset there. True when relocalized.
  bool plan_lost(TimeNs now);
  /// summary.json's kidnap keys from the simulated kidnaps, the losses and the trajectory.
  /// The kidnap keys; the relocalization times from `rows` (the whole trajectory, the last pass).
  void kidnap_summary(nlohmann::json& extra, const std::vector<io::TrajectoryRow>& rows, bool final_pass) const;

  DaemonOptions opt_;
  SplamConfig cfg_;
  std::string config_text_;
  std::unique_ptr<rt::TimeDomain> domain_;
  rt::SimTimeDomain* sim_domain_ = nullptr;
  std::optional<hil::World> world_;
  std::unique_ptr<hil::sim::SimDevices> devices_;
  std::unique_ptr<ReplayFeeder> feeder_;
  Pose2 start_pose_;
  fs::path out_;
  TimeNs t0_ns_ = 0;
  std::chrono::steady_clock::time_point wall0_;

  // Hand-overs.
  rt::SpscRing<OdomMsg, 64> odom_ring_;
  rt::Mailbox<RobotMsg> robot_box_;
  rt::SpscRing<ScanMsg, 8> scan_ring_;
  rt::SpscRing<PoseMsg, 8> pose_ring_;      // localization -> control: localized poses
  rt::SpscRing<PoseMsg, 8> obstacle_ring_;  // scip -> control: each scan's returns on arrival
  rt::SpscRing<CommandMsg, 32> cmd_ring_;
  rt::SpscRing<GoalResultMsg, 16> result_ring_;
  rt::Mailbox<PlannerMsg> planner_box_;
  rt::Mailbox<ControlPoseMsg> control_pose_box_;
  // Under --sim: the control pose's error against the truth, sampled by the io thread.
  std::vector<float> control_pose_err_m_;
  std::uint64_t control_pose_seen_ = 0;
  rt::SpscRing<TrajMsg, 1024> traj_ring_;
  rt::MpscRing<EventMsg> event_ring_{1024};
  rt::SpscRing<ByteChunk, 2048> arcos_rec_ring_, scip_rec_ring_;
  rt::SpscRing<CtlMsg, 16> ctl_ring_;
  rt::Mailbox<StatusMsg> status_box_;
  std::atomic<MapSnapshot*> snapshot_{nullptr};
  std::atomic<bool> paused_{false};
  std::atomic<bool> held_by_robot_{false};  // the robot's own stop button: held until resume
  std::atomic<bool> shutdown_{false};
  std::atomic<bool> arcos_done_{false}, scip_done_{false};
  std::atomic<bool> laser_streaming_{false};
  std::atomic<std::uint64_t> scans_done_{0};
  std::atomic<TimeNs> last_scan_ns_{0};
  std::atomic<std::uint64_t> stale_commands_{0}, dropped_scans_{0}, odom_extrapolated_{0};
  std::atomic<std::uint64_t> scans_in_{0};  // scans the scip thread read
  std::atomic<TimeNs> loc_waiting_until_ns_{0};  // the localizer waits for a scan's SIP until then
  std::atomic<std::uint64_t> localization_late_stops_{0};
  // The drivers' link counters, each written by its own thread every cycle (for the summary).
  rt::Mailbox<drivers::arcos::ClientStats> arcos_stats_box_;
  rt::Mailbox<drivers::scip::UrgCounters> scip_stats_box_;
  std::atomic<bool> low_battery_return_{false};
  std::atomic<bool> device_fault_{false};  // a fault a restart cannot cure: exit kExitDevice
  std::atomic<std::uint64_t> control_deadline_misses_{0}, localization_deadline_misses_{0};
  std::vector<std::uint8_t> stalls_done_;  // one byte a stall, each touched by its own thread only
  void stall_if_due(const char* thread);
  std::atomic<std::uint64_t> allocations_{0};
  std::atomic<int> features_{0};
  // The supervisor's memory samples (a soak's measure): resident size every 60 s of run time.
  static constexpr std::size_t kRssSamples = 4096;
  std::array<std::array<double, 2>, kRssSamples> rss_kib_{};  // time (s), resident KiB
  std::atomic<std::size_t> n_rss_{0};
  std::uint64_t max_scans_ = 0;  // replay: the recorded run's scan count
  const char* shutdown_reason_ = "";

  // Localization <-> planner: the planner works on the localizer and the last scan only while the
  // localization thread waits for the next one (plan_done_ == plan_go_ hands them back).
  std::atomic<std::uint64_t> plan_go_{0}, plan_done_{0};
  std::unique_ptr<core::Localizer> loc_;
  std::unique_ptr<core::GraphMapper> graph_;
  std::unique_ptr<core::SrtExplorer> srt_;
  std::unique_ptr<ScanMsg> loc_scan_;  // the scan being localized / planned on
  core::LocalizationResult plan_in_;
  std::uint64_t plan_scan_index_ = 0;
  double plan_t_s_ = 0.0;
  Pose2 plan_odom_;  // the odometry at the planned scan (the confirmer's increments)

  // Planner <-> graph: an optimization begun on the planner (graph_->begin_optimization) is
  // solved on the graph thread while scans go on, and applied by the planner at a fixed scan.
  std::atomic<std::uint64_t> graph_go_{0}, graph_solved_{0};
  std::uint64_t graph_begun_scan_ = 0, graph_apply_at_ = 0;
  void note(const char* fmt, ...) __attribute__((format(printf, 2, 3)));  // a recording's note
  rt::SpscRing<ByteChunk, 64> note_rec_ring_;  // planner -> io: notes for the recording

  // Lost and found (issue 18): the loss detector on the localization thread, the global matcher
  // and its confirmation on the planner's (both under the plan_go_ / plan_done_ hand-over).
  std::unique_ptr<core::LossDetector> loss_;
  std::unique_ptr<core::GlobalMatcher> matcher_;
  std::unique_ptr<core::RelocConfirmer> confirmer_;
  std::atomic<bool> lost_{false};           // localization -> control, planner
  std::atomic<bool> lost_gave_up_{false};   // planner -> control: the timeout, the robot held
  bool lost_seen_ = false;                  // the planner's: matcher synced for this loss
  bool ambiguous_reported_ = false;
  TimeNs lost_since_ns_ = 0;
  std::array<double, kMaxLossEvents> lost_at_s_{}, found_at_s_{};
  std::atomic<int> n_lost_{0}, n_found_{0};

  // Localization thread's odometry history (SIPs after a gap re-anchored by odom_gap_offset_ at
  // the odometry the localizer last used, last_odom_used_).
  Pose2 odom_gap_offset_, last_odom_used_;
  bool have_odom_used_ = false;
  std::array<OdomMsg, 256> odom_hist_{};
  std::size_t odom_count_ = 0, odom_head_ = 0;

  // Measured inside.
  std::vector<float> latency_us_, latency_e2e_us_;  // reserved at start: no allocation while running
  std::atomic<std::size_t> n_latency_{0}, n_e2e_{0};

  // io thread's. The trajectory: each drained scan's record goes to a spill file (unlinked: the
  // disk holds it, so memory stays flat over hours) and its row of the online estimate is
  // appended to trajectory.csv at the next refresh; the last pass rewrites trajectory.csv from the
  // spill with the pose graph's corrections. In memory per scan: two floats for the summary.
  struct TrajRecord {
    TrajMsg msg;
    Pose2 truth;  // --sim: the true pose at the scan's stamp
  };
  /// The trajectory's figures and map.svg's thinned paths, a scan at a time.
  struct TrajFigures {
    double se = 0.0, so = 0.0, max_pos = 0.0, max_head = 0.0;  // against the truth (--sim)
    io::SvgLayers paths;  // a point every kSvgPathStep_m of estimated travel
    Vec2 kept{0.0, 0.0};
    std::size_t n = 0;
    void add(const Pose2& est, const Pose2& odo, const Pose2* truth);
  };
  void take_trajectory(const TrajMsg& tm);
  bool append_trajectory(std::string& err);
  io::TrajectoryRow row_of(const TrajRecord& r, const Pose2& T_map_odom, const Pose2& est) const;
  std::FILE* spill_ = nullptr;
  std::vector<TrajRecord> traj_new_;  // drained since the last append to trajectory.csv
  std::size_t traj_n_ = 0;
  TrajMsg traj_first_{}, traj_last_{};
  std::vector<float> traj_odom_wait_ms_;
  TrajFigures traj_online_;  // the estimate as it was at each scan
  double traj_est_m_ = 0.0;
  long long traj_matched_ = 0;
  bool csv_started_ = false;
  long csv_good_bytes_ = 0;  // trajectory.csv up to its last whole append
  std::unique_ptr<MapSnapshot> snap_;
  io::EventLog events_;
  record::RecordingWriter recorder_;
  bool recording_ = false;
  std::string record_error_;
  CtlServer ctl_;
  bool ctl_open_ = false;
  SystemdNotifier notifier_;
  rt::RtSetup rt_setup_;
  std::chrono::steady_clock::time_point last_refresh_{};
  std::chrono::steady_clock::time_point last_status_{};
  std::uint64_t write_failures_ = 0;
  std::unique_ptr<RecordTap> arcos_tap_, scip_tap_;
  int exit_code_ = kExitOk;
};

void Daemon::event(const char* fmt, ...) {
  EventMsg m;
  m.t_ns = domain_ ? domain_->now_ns() : 0;
  va_list ap;
  va_start(ap, fmt);
  std::vsnprintf(m.text.data(), m.text.size(), fmt, ap);
  va_end(ap);
  (void)event_ring_.try_push(m);
}

void Daemon::note(const char* fmt, ...) {
  ByteChunk c;
  c.t_ns = domain_->now_ns();
  c.stream = record::kNote;
  va_list ap;
  va_start(ap, fmt);
  const int n = std::vsnprintf(reinterpret_cast<char*>(c.data.data()), c.data.size(), fmt, ap);
  va_end(ap);
  c.len = static_cast<std::uint16_t>(std::clamp(n, 0, static_cast<int>(c.data.size()) - 1));
  (void)note_rec_ring_.try_push(c);
}

void Daemon::begin_shutdown(const char* why) {
  if (shutdown_.exchange(true)) return;
  shutdown_reason_ = why;
  event("shutting down: %s", why);
  for (int e = 0; e < kEvCount; ++e) domain_->post(e);
}

void Daemon::start_thread(std::thread& t, int slot, void (Daemon::*body)()) {
  t = std::thread([this, body, slot] {
    // Its [rt.threads.*] entry; without the privileges the thread runs normally (one warning).
    static constexpr const char* kNames[] = {"devices", "arcos", "scip", "localization", "control", "planner", "supervisor", "io", "graph"};
    const rt::RtConfig& r = cfg_.rt;
    const rt::ThreadRtParams* p[] = {nullptr, &r.arcos, &r.scip, &r.localization, &r.control, &r.planner, &r.supervisor, &r.io, &r.graph};
    if (opt_.mode == Mode::kLive && p[slot] != nullptr) {
      rt_setup_.apply_to_self(*p[slot], kNames[slot]);
      if (p[slot]->priority > 0) rt::prefault_stack(static_cast<std::size_t>(r.prefault_stack_kib) * 1024);
    }
    ::pthread_setname_np(::pthread_self(), kNames[slot]);
    (this->*body)();
  });
}

// --- arcos ---------------------------------------------------------------------------------------

void Daemon::arcos_thread() {
  domain_->enter(kSlotArcos, "arcos");
  drivers::arcos::ArcosClient client;
  std::string err;
  const drivers::arcos::ArcosParams params = arcos_params(cfg_);
  if (client.configure(params, &err) != drivers::arcos::ArcosStatus::kOk) {
    event("arcos: %s", err.c_str());
    begin_shutdown("bad [arcos] parameters");
  }
  client.attach_io(domain_.get(), arcos_tap_.get());
  if (client.activate(domain_->now_ns(), &err) != drivers::arcos::ArcosStatus::kOk)
    event("arcos: %s (retrying)", err.c_str());
  const int rx_channel = rt::pty_channel(params.port, true);
  const TimeNs stale_ns = static_cast<TimeNs>(cfg_.control.pose_timeout_s * 1e9);
  TimeNs next = domain_->now_ns();
  std::uint64_t seen_cmd = 0, last_sip = 0;
  TimeNs last_cmd_ns = -1;
  bool control_late = false;
  bool counting = false;
  std::uint64_t a0 = 0;
  MotorsButtonWatch motors_watch;
  while (!shutting_down()) {
    rt::WaitSpec w;
    w.deadline_ns = next;
    w.fd = client.port_fd();
    w.channel = w.fd >= 0 ? rx_channel : -1;
    w.event = kEvCommand;
    if (domain_->wait(w, &seen_cmd) == rt::WakeReason::kStopping) break;
    const TimeNs now = domain_->now_ns();
    if (counting) a0 = rt::thread_allocations();
    CommandMsg c;
    bool have = false;
    TimeNs e2e_arrival = 0;
    while (cmd_ring_.try_pop(c)) {
      have = true;
      if (c.arrival_mono_ns != 0) e2e_arrival = c.arrival_mono_ns;
    }
    if (have) {
      // The last line of defence: a command from a pose older than its timeout is a stop.
      const bool stale = now - c.pose_stamp_ns > stale_ns;
      if (stale) stale_commands_.fetch_add(1, std::memory_order_relaxed);
      const bool hold = stale || paused_.load() || held_by_robot_.load();
      client.set_velocity(hold ? 0.0 : c.v_mps, hold ? 0.0 : c.w_radps, now);
      last_cmd_ns = now;
      if (control_late) event("control: commands again");
      control_late = false;
    } else if (last_cmd_ns >= 0 && !control_late && now - last_cmd_ns > kCommandDeadlineNs) {
      // The control thread missed its deadline: the robot must not drive on its last command.
      control_late = true;
      control_deadline_misses_.fetch_add(1, std::memory_order_relaxed);
      client.set_velocity(0.0, 0.0, now);
      event("control: no command for %lld ms (deadline missed): robot stopped",
            static_cast<long long>((now - last_cmd_ns) / rt::kNsPerMs));
    }
    client.step(now);
    if (e2e_arrival != 0) {
      const std::size_t i = n_e2e_.fetch_add(1);
      if (i < latency_e2e_us_.size())
        latency_e2e_us_[i] = static_cast<float>(static_cast<double>(rt::monotonic_now_ns() - e2e_arrival) * 1e-3);
    }
    const drivers::arcos::RobotState& rs = client.robot();
    if (rs.sip_count != last_sip) {
      last_sip = rs.sip_count;
      // Stamped when its first byte left the robot: arrival minus its time on the wire.
      const TimeNs wire_ns = client.baud() > 0 ? static_cast<TimeNs>(rs.wire_bytes) * 10 * rt::kNsPerS / client.baud() : 0;
      OdomMsg o{rs.stamp_ns - wire_ns, rs.odom, rs.v_mps, rs.w_radps};
      if (odom_ring_.try_push(o)) domain_->post(kEvOdom);
      RobotMsg m;
      m.stamp_ns = o.stamp_ns;
      m.sip_count = rs.sip_count;
      m.odom = rs.odom;
      m.v_mps = rs.v_mps;
      m.w_radps = rs.w_radps;
      m.battery_v = rs.battery_v;
      m.connected = client.state() == drivers::arcos::ClientState::kActive;
      m.motors_enabled = rs.motors_enabled;
      m.estop = rs.estop_pressed;
      m.stall = rs.left_stall || rs.right_stall;
      m.front_bumpers = rs.front_bumpers;
      m.rear_bumpers = rs.rear_bumpers;
      for (std::size_t k = 0; k < m.sonar_range_m.size() && k < rs.sonar_range_m.size(); ++k)
        m.sonar_range_m[k] = rs.sonar_range_m[k];
      robot_box_.write(m);
      // Motors turned off from the robot (its stop button): held until `splamd ctl resume`.
      if (motors_watch.on_sip(rs.session, rs.motors_enabled) && !held_by_robot_.load()) {
        held_by_robot_.store(true);
        event("the robot's motors were disabled on the robot: holding still until `splamd ctl resume`");
      }
    }
    const std::uint32_t ev = client.take_events();
    if (ev & drivers::arcos::kEventConnected) event("p3dx: connected (%s)", client.identity().subclass.c_str());
    if ((ev & drivers::arcos::kEventUnknownSubclass) && !device_fault_.exchange(true)) {
      // Not a P3DX: its speeds and odometry factors are unknown here; a restart cannot cure it.
      event("p3dx: %s", client.last_error().c_str());
      begin_shutdown("the robot on the ARCOS link is not a P3DX");
    }
    if (ev & drivers::arcos::kEventLinkLost) event("p3dx: link lost");
    if (ev & drivers::arcos::kEventReconnected) event("p3dx: reconnected");
    if (ev & drivers::arcos::kEventBumper) event("p3dx: bumper");
    if (ev & drivers::arcos::kEventStall) event("p3dx: wheel stall");
    if (ev & drivers::arcos::kEventCmdTimeout) event("p3dx: command timed out, stopped");
    if (ev & drivers::arcos::kEventOdomGap) event("p3dx: odometry gap (new session)");
    arcos_stats_box_.write(client.stats());
    if (counting) allocations_.fetch_add(rt::thread_allocations() - a0, std::memory_order_relaxed);
    counting = client.state() == drivers::arcos::ClientState::kActive;
    while (next <= now) next += kArcosPeriodNs;
  }
  // Stop first, then motors off and CLOSE (deactivate), whatever else is going on.
  const TimeNs now = domain_->now_ns();
  client.set_velocity(0.0, 0.0, now);
  client.step(now);
  client.deactivate(domain_->now_ns());
  arcos_done_.store(true);
  domain_->leave();
}

// --- scip ----------------------------------------------------------------------------------------

void Daemon::scip_thread() {
  domain_->enter(kSlotScip, "scip");
  drivers::scip::UrgClient client(*domain_);
  const drivers::scip::UrgConfig uc = urg_config(cfg_);
  if (client.configure(uc) != drivers::scip::ConfigError::kOk) {
    event("scip: bad [scip] parameters");
    begin_shutdown("bad [scip] parameters");
  }
  client.attach_io(domain_.get(), scip_tap_.get());
  auto msg = std::make_unique<ScanMsg>();
  auto obstacles = std::make_unique<PoseMsg>();
  const Pose2 T_bl = cfg_.localization.T_base_laser;
  bool reported = false;
  bool counting = false;
  // Hardware trouble: each is reset and resumed; too many too close together is a device fault.
  std::array<TimeNs, 64> troubles{};
  std::size_t n_troubles = 0;
  std::uint64_t troubles_seen = 0;
  const std::size_t max_troubles = static_cast<std::size_t>(std::min(uc.max_hardware_faults, 64));
  const TimeNs trouble_window_ns = static_cast<TimeNs>(uc.hardware_fault_window_s * 1e9);
  while (!shutting_down()) {
    if (client.state() == drivers::scip::ClientState::kInactive) {
      if (!client.activate()) {
        if (!reported) event("urg: not ready (%s); retrying", std::string(drivers::scip::urg_error_text(client.last_error())).c_str());
        reported = true;
        domain_->sleep_until(domain_->now_ns() + 1 * rt::kNsPerS);
        continue;
      }
      event("urg: streaming (%s, firmware %s)", client.info().serial.c_str(), client.info().firmware.c_str());
      reported = false;
      laser_streaming_.store(true);
    }
    const std::uint64_t a0 = rt::thread_allocations();
    const drivers::scip::ReadResult r = client.read(&msg->scan, 100);
    const drivers::scip::UrgCounters& cn = client.counters();
    scip_stats_box_.write(cn);
    if (cn.hardware_troubles != troubles_seen) {
      troubles_seen = cn.hardware_troubles;
      const TimeNs now = domain_->now_ns();
      if (n_troubles == troubles.size()) n_troubles = 0;
      troubles[n_troubles++] = now;
      std::size_t recent = 0;
      for (std::size_t i = 0; i < n_troubles; ++i) recent += now - troubles[i] <= trouble_window_ns;
      event("urg: hardware trouble (status %d), %zu within %.0f s", cn.last_hardware_status, recent, uc.hardware_fault_window_s);
      if (recent >= max_troubles && !device_fault_.exchange(true)) {
        laser_streaming_.store(false);
        domain_->post(kEvPose);  // the controller stops now
        begin_shutdown("the laser keeps reporting hardware trouble");
      }
    }
    if (r == drivers::scip::ReadResult::kScan) {
      msg->arrival_mono_ns = rt::monotonic_now_ns();
      msg->seq = scans_in_.fetch_add(1, std::memory_order_relaxed) + 1;
      // Its obstacles to the safety checks at once (the end-to-end path), before localizing.
      const core::LaserScan& sc = msg->scan;
      std::uint32_t n = 0;
      for (std::uint32_t i = 0; i < sc.beam_count; ++i) {
        if (!sc.valid(i)) continue;
        const double a = sc.geometry.angle(i), rr = sc.range_m[i];
        const Vec2 p = T_bl.transform(Vec2(rr * std::cos(a), rr * std::sin(a)));
        obstacles->laser_base_xy[2 * n] = static_cast<float>(p.x());
        obstacles->laser_base_xy[2 * n + 1] = static_cast<float>(p.y());
        ++n;
      }
      obstacles->points = n;
      obstacles->localized = false;
      obstacles->seq = msg->seq;
      obstacles->stamp_ns = sc.stamp_ns;
      obstacles->arrival_mono_ns = msg->arrival_mono_ns;
      if (obstacle_ring_.try_push(*obstacles)) domain_->post(kEvPose);
      if (scan_ring_.try_push(*msg))
        domain_->post(kEvScan);
      else
        dropped_scans_.fetch_add(1, std::memory_order_relaxed);
      if (counting) allocations_.fetch_add(rt::thread_allocations() - a0, std::memory_order_relaxed);
      counting = true;
    } else if (r == drivers::scip::ReadResult::kRecovering || r == drivers::scip::ReadResult::kDisconnected) {
      if (laser_streaming_.exchange(false)) {
        domain_->post(kEvPose);  // the controller stops now
        event("urg: %s (%s)", r == drivers::scip::ReadResult::kDisconnected ? "disconnected" : "recovering",
              std::string(drivers::scip::urg_error_text(client.last_error())).c_str());
      }
      counting = false;
    } else if (r == drivers::scip::ReadResult::kNoScan && client.state() == drivers::scip::ClientState::kActive &&
               !laser_streaming_.exchange(true)) {
      event("urg: streaming again");
    }
  }
  client.deactivate();
  scip_done_.store(true);
  domain_->leave();
}

// --- localization --------------------------------------------------------------------------------

Pose2 Daemon::odom_at(TimeNs t) const {
  if (odom_count_ == 0) return {};
  const OdomMsg& newest = odom_back(0);
  if (t >= newest.stamp_ns) {
    const double dt = std::min(static_cast<double>(t - newest.stamp_ns) * 1e-9, kOdomExtrapolateMax_s);
    const double ds = newest.v_mps * dt, dth = newest.w_radps * dt;
    return newest.odom * Pose2{ds * std::cos(0.5 * dth), ds * std::sin(0.5 * dth), dth};
  }
  for (std::size_t k = 1; k < odom_count_; ++k) {
    const OdomMsg& a = odom_back(k);
    if (a.stamp_ns <= t) {
      const OdomMsg& b = odom_back(k - 1);
      const double f = static_cast<double>(t - a.stamp_ns) / static_cast<double>(std::max<TimeNs>(1, b.stamp_ns - a.stamp_ns));
      return core::interpolate(a.odom, b.odom, f);
    }
  }
  return odom_back(odom_count_ - 1).odom;
}

void Daemon::take_odometry() {
  OdomMsg o;
  while (odom_ring_.try_pop(o)) {
    if (odom_count_ > 0 && have_odom_used_) {
      const OdomMsg& newest = odom_back();
      if (o.stamp_ns - newest.stamp_ns > kOdomGapNs) {
        // SIPs again after a lost link: the scans have followed the robot meanwhile (on held
        // odometry), so its travel in the gap is in the estimate already; the odometry goes on
        // from where the localizer last used it rather than adding that travel a second time.
        odom_gap_offset_ = last_odom_used_ * (odom_gap_offset_ * o.odom).inverse() * odom_gap_offset_;
        event("odometry again after %.1f s without SIPs: taken up from the scans' estimate",
              static_cast<double>(o.stamp_ns - newest.stamp_ns) * 1e-9);
      }
    }
    o.odom = odom_gap_offset_ * o.odom;
    odom_hist_[odom_head_] = o;
    odom_head_ = (odom_head_ + 1) % odom_hist_.size();
    odom_count_ = std::min(odom_count_ + 1, odom_hist_.size());
  }
}

void Daemon::localization_thread() {
  domain_->enter(kSlotLocalization, "localization");
  std::uint64_t seen_scan = 0, seen_done = 0, seen_odom = 0;
  std::uint64_t scan_index = 0;
  PoseMsg pose;
  bool first = true;
  while (!shutting_down()) {
    stall_if_due("localization");
    // The planner may still be working on the localizer and the last scan.
    if (plan_done_.load(std::memory_order_acquire) != plan_go_.load(std::memory_order_acquire)) {
      if (domain_->wait(rt::WaitSpec{domain_->now_ns() + rt::kNsPerS, -1, -1, kEvPlanDone}, &seen_done) ==
          rt::WakeReason::kStopping)
        break;
      continue;
    }
    take_odometry();
    if (!scan_ring_.try_pop(*loc_scan_)) {
      if (domain_->wait(rt::WaitSpec{domain_->now_ns() + 500 * rt::kNsPerMs, -1, -1, kEvScan}, &seen_scan) ==
          rt::WakeReason::kStopping)
        break;
      continue;
    }
    if (odom_count_ == 0) continue;  // no odometry yet: nothing to pair the scan with
    if (max_scans_ > 0 && scan_index >= max_scans_) continue;  // a replay ends where the run did
    const core::LaserScan& scan = loc_scan_->scan;
    const std::uint64_t a0 = rt::thread_allocations();
    const TimeNs t_last = scan.stamp_ns + static_cast<TimeNs>(scan.geometry.beam_period_s * 1e9 *
                                                               static_cast<double>(scan.beam_count > 0 ? scan.beam_count - 1 : 0));
    // The localizer waits for the SIP after the sweep's last beam: extrapolating the
    // odometry over the 100 ms between SIPs (and 60 ms on a 9600-baud line) while the robot
    // accelerates cost 0.3 deg per turn, kept in the map (bounded: a silent robot is not waited on).
    const TimeNs wait_from = domain_->now_ns();
    const TimeNs give_up = wait_from + kOdomWaitMaxNs;
    auto newest_odom = [&] { return odom_back().stamp_ns; };
    // ... while SIPs come: a silent link is not waited on at every scan (the scans would fall behind).
    const bool sips_coming = t_last - newest_odom() < kOdomWaitMaxNs + 150 * rt::kNsPerMs;
    // The controller tells this wait from a stall.
    if (sips_coming && newest_odom() < t_last) loc_waiting_until_ns_.store(give_up, std::memory_order_release);
    while (sips_coming && newest_odom() < t_last && domain_->now_ns() < give_up && !shutting_down()) {
      if (domain_->wait(rt::WaitSpec{give_up, -1, -1, kEvOdom}, &seen_odom) == rt::WakeReason::kStopping) break;
      take_odometry();
    }
    if (newest_odom() < t_last) odom_extrapolated_.fetch_add(1, std::memory_order_relaxed);
    const double waited_ms = static_cast<double>(domain_->now_ns() - wait_from) * 1e-6;
    const TimeNs mono_loc0 = rt::monotonic_now_ns();
    const Pose2 odom0 = odom_at(scan.stamp_ns), odom1 = odom_at(t_last);
    if (first) {
      loc_->reset(start_pose_);
      first = false;
    }
    const core::LocalizationResult r = loc_->process(scan, odom0, odom1);
    last_odom_used_ = odom1;
    have_odom_used_ = true;
    const Pose2 est = loc_->pose();
    const core::LossVerdict lv = cfg_.relocalization.enabled ? loss_->update(*loc_, r) : core::LossVerdict{};
    if (lv.newly_lost) {
      // The estimate is not to be trusted: no more mapping from it; the planner looks globally.
      loc_->set_update_map(false);
      const int dropped = loc_->drop_features_since(loss_->disagree_since_scan());
      const int k = n_lost_.load(std::memory_order_relaxed);
      if (k < kMaxLossEvents) {
        lost_at_s_[static_cast<std::size_t>(k)] = static_cast<double>(domain_->now_ns() - t0_ns_) * 1e-9;
        n_lost_.store(k + 1, std::memory_order_release);
      }
      lost_.store(true, std::memory_order_release);
      event("lost: %s (%d scans, %.0f%% on new features, q %.2f) near %.2f,%.2f,%.0f; %d features dropped",
            core::loss_cause_name(lv.cause), lv.cause == core::LossCause::kStarved ? lv.starved_streak : lv.disagree_streak,
            100.0 * lv.young_share, r.quality, est.x_m, est.y_m, est.th_rad * 180.0 / std::numbers::pi, dropped);
    }
    pose.localized = true;
    pose.stamp_ns = scan.stamp_ns;
    pose.arrival_mono_ns = loc_scan_->arrival_mono_ns;
    pose.scan_index = scan_index;
    pose.seq = loc_scan_->seq;
    pose.points = 0;  // its obstacles went to the controller when it arrived
    pose.T_map_base = est;
    pose.odom_at_stamp = odom0;
    pose.odom_offset = odom_gap_offset_;
    pose.quality = r.quality;
    (void)pose_ring_.try_push(pose);
    domain_->post(kEvPose);
    const TimeNs mono1 = rt::monotonic_now_ns();
    TrajMsg tm;
    tm.stamp_ns = scan.stamp_ns;
    tm.scan_index = scan_index;
    tm.est = est;
    tm.odo = odom0;
    tm.matched = r.matched;
    tm.quality = r.quality;
    tm.latency_us = static_cast<float>(static_cast<double>(mono1 - mono_loc0) * 1e-3);
    tm.odom_wait_ms = static_cast<float>(waited_ms);
    tm.features = static_cast<int>(loc_->map().size());
    (void)traj_ring_.try_push(tm);
    const std::size_t li = n_latency_.fetch_add(1);
    if (li < latency_us_.size()) latency_us_[li] = tm.latency_us;
    if (scan_index > 0) allocations_.fetch_add(rt::thread_allocations() - a0, std::memory_order_relaxed);
    features_.store(tm.features);
    scans_done_.fetch_add(1);
    last_scan_ns_.store(domain_->now_ns());
    // Hand the localizer and the scan to the planner until it says it is done.
    plan_in_ = r;
    plan_odom_ = odom0;
    plan_scan_index_ = scan_index;
    plan_t_s_ = static_cast<double>(scan.stamp_ns - t0_ns_) * 1e-9;
    ++scan_index;
    plan_go_.fetch_add(1, std::memory_order_acq_rel);
    domain_->post(kEvPlanGo);
  }
  domain_->leave();
}

// --- control -------------------------------------------------------------------------------------

void Daemon::stall_if_due(const char* thread) {
  if (opt_.stalls.empty()) return;
  const TimeNs now = domain_->now_ns();
  for (std::size_t i = 0; i < opt_.stalls.size(); ++i) {
    const DaemonOptions::Stall& st = opt_.stalls[i];
    if (stalls_done_[i] || st.thread != thread || now - t0_ns_ < static_cast<TimeNs>(st.at_s * 1e9)) continue;
    stalls_done_[i] = 1;
    event("test hook: the %s thread stalls for %.1f s", thread, st.for_s);
    if (devices_) devices_->watch_stop(now, static_cast<int>(i));  // when the robot was stopped
    domain_->sleep_until(now + static_cast<TimeNs>(st.for_s * 1e9));
  }
}

void Daemon::control_thread() {
  domain_->enter(kSlotControl, "control");
  core::Controller ctl(cfg_.control);
  std::vector<Vec2> laser_base(core::kMaxBeams);
  std::array<core::SonarReading, 16> sonars{};
  std::uint32_t nl = 0;
  PoseMsg p;
  bool have_pose = false;
  Pose2 est, odom_at_est, odom_offset_at_est;
  TimeNs est_stamp = 0;
  double quality = 0.0;
  std::uint64_t seen_pose = 0;
  TimeNs next_tick = domain_->now_ns();
  PlannerMsg goal;
  std::uint32_t goal_seen = 0;
  bool goal_active = false;
  double goal_started_s = 0.0, goal_budget_s = 0.0, blocked_s = 0.0;
  TimeNs last_cycle = domain_->now_ns();
  bool counting = false;
  // Scans reach the controller (their obstacles) before their poses do: when the oldest one not
  // localized yet came tells a stalled localization within a scan, where the last pose's age
  // (up to 0.35 s in normal running) would take pose_timeout_s.
  std::array<std::pair<std::uint64_t, TimeNs>, 16> pending{};  // (seq, when it came)
  std::size_t pending_head = 0, pending_n = 0;
  const TimeNs late_after_ns = std::llround(cfg_.control.localization_timeout_s * 1e9);
  std::uint64_t late_stepped_seq = 0;  // a late scan wakes the controller once, then its ticks
  auto late_at = [&]() -> TimeNs {
    if (pending_n == 0 || pending[pending_head].first == late_stepped_seq) return std::numeric_limits<TimeNs>::max();
    return std::max(pending[pending_head].second + late_after_ns, loc_waiting_until_ns_.load(std::memory_order_acquire)) + 1;
  };
  bool was_late = false;
  while (!shutting_down()) {
    const rt::WakeReason why = domain_->wait(rt::WaitSpec{std::min(next_tick, late_at()), -1, -1, kEvPose}, &seen_pose);
    if (why == rt::WakeReason::kStopping) break;
    stall_if_due("control");
    const TimeNs now = domain_->now_ns();
    const std::uint64_t a0 = rt::thread_allocations();
    // One control step per localized pose (every one, not only the latest), then the tick's.
    auto step = [&](TimeNs arrival_mono) {
      RobotMsg robot;
      const bool have_robot = robot_box_.read_latest(robot);
      if (!have_pose || !have_robot) return;
      planner_box_.read_latest(goal);
      const double t_s = static_cast<double>(now - t0_ns_) * 1e-9;
      if (goal.goal_id != goal_seen) {
        goal_seen = goal.goal_id;
        goal_active = goal.goal_kind != static_cast<std::uint8_t>(core::MotionGoal::Kind::kNone);
        goal_started_s = t_s;
        blocked_s = 0.0;
        if (goal.goal_kind == static_cast<std::uint8_t>(core::MotionGoal::Kind::kSegment)) {
          ctl.set_goal(core::SegmentGoal{Vec2(goal.from_x, goal.from_y), Vec2(goal.to_x, goal.to_y), false, 0.0});
          goal_budget_s = 30.0 + 4.0 * std::hypot(goal.to_x - goal.from_x, goal.to_y - goal.from_y) / cfg_.control.v_max_mps;
        } else if (goal.goal_kind == static_cast<std::uint8_t>(core::MotionGoal::Kind::kTurn)) {
          ctl.turn_in_place(goal.heading_rad);
          goal_budget_s = 30.0;
        } else {
          ctl.cancel();
        }
      }
      if (goal.has_home) ctl.set_recovery_target(Vec2(goal.home_x, goal.home_y), goal.home_safe);
      core::ControlInput in;
      in.T_map_base = est * core::between(odom_at_est, odom_offset_at_est * robot.odom);
      control_pose_box_.write(ControlPoseMsg{now, in.T_map_base});
      in.pose_stamp_ns = est_stamp;
      in.quality = quality;
      in.now_ns = now;
      in.v_meas_mps = robot.v_mps;
      in.w_meas_radps = robot.w_radps;
      in.laser_base = std::span<const Vec2>(laser_base.data(), nl);
      for (std::size_t k = 0; k < sonars.size(); ++k) {
        // The P3DX's front and rear rings (ARCOS sonar numbering), 5 m when nothing echoed.
        static constexpr std::array<std::array<double, 3>, 16> kMount = {{
            {0.069, 0.136, 90}, {0.114, 0.119, 50}, {0.148, 0.078, 30}, {0.166, 0.027, 10},
            {0.166, -0.027, -10}, {0.148, -0.078, -30}, {0.114, -0.119, -50}, {0.069, -0.136, -90},
            {-0.157, -0.136, -90}, {-0.203, -0.119, -130}, {-0.237, -0.078, -150}, {-0.255, -0.027, -170},
            {-0.255, 0.027, 170}, {-0.237, 0.078, 150}, {-0.203, 0.119, 130}, {-0.157, 0.136, 90}}};
        sonars[k] = {kMount[k][0], kMount[k][1], kMount[k][2] * std::numbers::pi / 180.0, robot.sonar_range_m[k]};
      }
      in.sonars = sonars;
      in.bumper = robot.front_bumpers != 0 || robot.rear_bumpers != 0;
      in.stall = robot.stall;
      in.unlocalized_since_ns = pending_n > 0 ? pending[pending_head].second : -1;
      in.localizer_waiting_until_ns = loc_waiting_until_ns_.load(std::memory_order_acquire);
      const bool lost = lost_.load(std::memory_order_acquire);
      ctl.set_lost(lost, now);  // stop, then turn slowly in place until relocalized
      const core::VelocityCommand cmd = ctl.step(in);
      const bool late = cmd.reason == core::CommandReason::kLocalizationLate;
      if (late && !was_late) {
        localization_late_stops_.fetch_add(1, std::memory_order_relaxed);
        event("localization late: a scan that came %.0f ms ago is not localized; robot stopped",
              static_cast<double>(now - pending[pending_head].second) * 1e-6);
      }
      was_late = late;
      const double dt_s = static_cast<double>(now - last_cycle) * 1e-9;
      last_cycle = now;
      if (lost) {
        // The goal waits for the relocalization: its time does not run meanwhile.
        goal_started_s += dt_s;
        blocked_s = 0.0;
      } else if (goal_active) {
        blocked_s = cmd.reason == core::CommandReason::kSafetyStop ? blocked_s + dt_s : 0.0;
        const bool gave_up = cmd.state == core::ControllerState::kGaveUp || blocked_s > kBlockedGiveUp_s ||
                             t_s - goal_started_s > goal_budget_s;
        if (cmd.state == core::ControllerState::kArrived || gave_up) {
          const bool reached = cmd.state == core::ControllerState::kArrived;
          if (!reached) {
            ctl.cancel();
            const core::PathClearance& cl = ctl.last_clearance();
            const bool blocked = cmd.state != core::ControllerState::kGaveUp && blocked_s > kBlockedGiveUp_s;
            event("goal %u (%s to %.2f,%.2f) given up at %.2f,%.2f: %s", goal_seen,
                  goal.goal_kind == static_cast<std::uint8_t>(core::MotionGoal::Kind::kTurn) ? "turn" : "segment", goal.to_x, goal.to_y,
                  in.T_map_base.x_m, in.T_map_base.y_m,
                  cmd.state == core::ControllerState::kGaveUp ? "the controller's recovery gave up (poses of low quality)"
                  : blocked                                   ? "blocked by the safety checks"
                                                              : "over its time budget");
            // What blocked it, in the robot's frame: where a user looks first.
            if (blocked)
              event("goal %u blocked by a %s return at %.2f,%.2f (base frame), %.2f m of free travel%s", goal_seen,
                    cl.from_sonar ? "sonar" : "laser", cl.p_base_nearest.x(), cl.p_base_nearest.y(), cl.free_m,
                    cl.contact ? ", touching" : "");
          }
          goal_active = false;
          (void)result_ring_.try_push(GoalResultMsg{goal_seen, reached, in.T_map_base});
          domain_->post(kEvGoalResult);
        }
      }
      // A laser that is away (its cable, its recovery) stops the robot at once, not at the
      // stale pose's timeout: nothing else sees what is in front of it.
      const bool hold = paused_.load() || held_by_robot_.load() || lost_gave_up_.load(std::memory_order_acquire) ||
                        !laser_streaming_.load(std::memory_order_acquire);
      (void)cmd_ring_.try_push(CommandMsg{hold ? 0.0 : cmd.v_mps, hold ? 0.0 : cmd.w_radps, cmd.stamp_ns, arrival_mono});
      domain_->post(kEvCommand);
    };
    bool stepped = false;
    const TimeNs due = late_at();
    while (obstacle_ring_.try_pop(p)) {
      if (pending_n < pending.size()) pending[(pending_head + pending_n++) % pending.size()] = {p.seq, now};
      nl = p.points;
      for (std::uint32_t i = 0; i < nl; ++i) laser_base[i] = Vec2(p.laser_base_xy[2 * i], p.laser_base_xy[2 * i + 1]);
      step(p.arrival_mono_ns);  // end to end: the first command from the scan
      stepped = true;
    }
    while (pose_ring_.try_pop(p)) {
      if (p.localized) {
        have_pose = true;
        est = p.T_map_base;
        odom_at_est = p.odom_at_stamp;
        odom_offset_at_est = p.odom_offset;
        while (pending_n > 0 && pending[pending_head].first <= p.seq) {
          pending_head = (pending_head + 1) % pending.size();
          --pending_n;
        }
        est_stamp = p.stamp_ns;
        quality = p.quality;
      }
      step(0);
      stepped = true;
    }
    if (now >= due) late_stepped_seq = pending[pending_head].first;
    if (now >= next_tick || now >= due) {
      if (!stepped) step(0);
      while (next_tick <= now) next_tick += kControlPeriodNs;
    }
    if (counting) allocations_.fetch_add(rt::thread_allocations() - a0, std::memory_order_relaxed);
    counting = have_pose;
  }
  domain_->leave();
}

// --- planner -------------------------------------------------------------------------------------

void Daemon::planner_thread() {
  domain_->enter(kSlotPlanner, "planner");
  std::uint64_t seen = 0, seen_graph = 0;
  std::uint32_t ctl_goal_id = 0x80000000u;
  bool ctl_goal = false;
  core::MotionGoal ctl_goal_value;
  bool complete_seen = false, full_seen = false;
  TimeNs last_snapshot = -10 * rt::kNsPerS;
  bool low_battery_seen = false;
  while (!shutting_down()) {
    if (domain_->wait(rt::WaitSpec{domain_->now_ns() + kPlannerIdleNs, -1, -1, kEvPlanGo}, &seen) ==
        rt::WakeReason::kStopping)
      break;
    const TimeNs now = domain_->now_ns();
    const bool have_scan = plan_go_.load(std::memory_order_acquire) != plan_done_.load(std::memory_order_acquire);
    CtlMsg c;
    while (ctl_ring_.try_pop(c)) {
      switch (c.kind) {
        case CtlMsg::kStop: srt_->stop(); ctl_goal = false; break;
        case CtlMsg::kResume: srt_->resume(); ctl_goal = false; break;
        case CtlMsg::kHome: srt_->go_home(); ctl_goal = false; break;
        case CtlMsg::kGoto: {
          srt_->stop();
          ctl_goal = true;
          ctl_goal_value = core::MotionGoal{};
          ctl_goal_value.kind = core::MotionGoal::Kind::kSegment;
          ctl_goal_value.from = loc_scan_ ? Vec2(plan_in_.T_map_base.x_m, plan_in_.T_map_base.y_m) : Vec2(0, 0);
          ctl_goal_value.to = Vec2(c.x_m, c.y_m);
          ctl_goal_value.id = ++ctl_goal_id;
          break;
        }
      }
    }
    GoalResultMsg gr;
    while (result_ring_.try_pop(gr)) {
      if (gr.goal_id >= 0x80000000u) {
        event("goto %s", gr.reached ? "reached" : "given up");
        ctl_goal = false;
        continue;
      }
      srt_->on_goal_result(gr.reached, gr.T_map_base);
    }
    RobotMsg robot;
    if (robot_box_.read_latest(robot) && robot.battery_v > 0.0 &&
        robot.battery_v < cfg_.planner.return_home_battery_v && !low_battery_seen) {
      low_battery_seen = true;
      low_battery_return_.store(true);
      event("battery low (%.1f V): returning to the root", robot.battery_v);
      srt_->go_home();
    }
    if (have_scan) {
      // Between two scans: the localization thread waits until plan_done_ catches up.
      (void)graph_->record(*loc_, plan_in_);
      core::GraphStep gs;
      if (graph_->in_flight()) {
        // Applied at a fixed scan (so that --sim and --replay repeat bit for bit); on the robot
        // at the first scan after its solve finished, noted in the recording for the replay.
        const bool live = opt_.mode == Mode::kLive;
        const bool due = live ? graph_solved_.load(std::memory_order_acquire) == graph_go_.load(std::memory_order_relaxed)
                              : plan_scan_index_ >= graph_apply_at_;
        while (due && graph_solved_.load(std::memory_order_acquire) != graph_go_.load(std::memory_order_relaxed) &&
               !shutting_down())
          (void)domain_->wait(rt::WaitSpec{domain_->now_ns() + rt::kNsPerS, -1, -1, kEvGraphDone}, &seen_graph);
        if (due && graph_solved_.load(std::memory_order_acquire) == graph_go_.load(std::memory_order_relaxed)) {
          gs = graph_->apply_optimization(*loc_);
          note("graph begun=%llu applied=%llu", static_cast<unsigned long long>(graph_begun_scan_),
               static_cast<unsigned long long>(plan_scan_index_));
        }
      }
      if (graph_->wants_optimization() && graph_->begin_optimization()) {
        graph_begun_scan_ = plan_scan_index_;
        graph_apply_at_ = plan_scan_index_ + static_cast<std::uint64_t>(cfg_.graph.apply_after_scans);
        if (feeder_) {
          const std::uint64_t noted = feeder_->graph_applied_at(plan_scan_index_);
          if (noted != ReplayFeeder::kNotNoted) graph_apply_at_ = noted;
        }
        graph_go_.fetch_add(1, std::memory_order_release);
        domain_->post(kEvGraphGo);
      }
      if (gs.optimized) {
        if (lost_seen_) matcher_->sync(loc_->map());  // the map moved under the matcher's index
        srt_->relocate([&](std::uint64_t i) { return graph_->corrected_pose(static_cast<std::size_t>(i)); });
        // Most optimizations move the map by millimetres; only the ones that matter are events.
        if (gs.correction_m >= 0.02 || gs.correction_rad >= 0.01)
          event("loop closed: the map moved by %.3f m %.4f rad (%d features)", gs.correction_m, gs.correction_rad,
                gs.moved_features);
      }
      // Lost: the estimate is not to be trusted, so neither the tree grown from it; the global
      // matcher looks for the robot instead, and exploration resumes once it is found.
      const bool lost = lost_.load(std::memory_order_acquire) && !plan_lost(now);
      if (!lost)
        srt_->on_scan(loc_scan_->scan, loc_->pose(), cfg_.localization.T_base_laser, plan_scan_index_, plan_t_s_,
                      loc_->map());
      if (srt_->exploration_complete() && !complete_seen) {
        complete_seen = true;
        event("exploration finished: %d nodes", srt_->tree().size());
      }
      if (srt_->tree_full() && !full_seen) {
        full_seen = true;
        event("the tree is full (%d nodes): it stopped growing", srt_->tree().size());
      }
      if (now - last_snapshot >= 2 * rt::kNsPerS) {
        // For the outputs: copied here (this thread may allocate; the scan path may not).
        last_snapshot = now;
        auto snap = std::make_unique<MapSnapshot>();
        snap->splines = io::export_map(loc_->map());
        for (int i = 1; i < srt_->tree().size(); ++i) {
          const core::SrtNode& nd = srt_->tree().node(i);
          snap->tree_edges.push_back({srt_->tree().node(nd.parent).T_map_node.translation(), nd.T_map_node.translation()});
        }
        delete snapshot_.exchange(snap.release());
      }
    }
    const core::MotionGoal& g = ctl_goal ? ctl_goal_value : srt_->goal();
    PlannerMsg m;
    m.goal_id = g.id;
    m.goal_kind = static_cast<std::uint8_t>(g.kind);
    m.from_x = g.from.x();
    m.from_y = g.from.y();
    m.to_x = g.to.x();
    m.to_y = g.to.y();
    m.heading_rad = g.heading_rad;
    m.target_node = g.target_node;
    if (srt_->current_node() >= 0) {
      const Vec2 home = srt_->tree().node(srt_->current_node()).T_map_node.translation();
      m.has_home = true;
      m.home_x = home.x();
      m.home_y = home.y();
      m.home_safe = srt_->segment_in_safe_region(loc_->pose().translation(), home);
    }
    m.state = static_cast<std::uint8_t>(srt_->state());
    m.nodes = srt_->tree().size();
    m.complete = srt_->exploration_complete();
    m.finished = srt_->state() == core::ExplorerState::kFinished;
    m.tree_full = srt_->tree_full();
    planner_box_.write(m);
    if (have_scan) {
      plan_done_.store(plan_go_.load(std::memory_order_acquire), std::memory_order_release);
      domain_->post(kEvPlanDone);
    }
  }
  if (graph_->in_flight())
    note("graph begun=%llu applied=never", static_cast<unsigned long long>(graph_begun_scan_));
  // Hand the localizer back for good (the localization thread may be waiting for it).
  plan_done_.store(plan_go_.load(std::memory_order_acquire), std::memory_order_release);
  domain_->post(kEvPlanDone);
  domain_->leave();
}

// --- graph ---------------------------------------------------------------------------------------

void Daemon::graph_thread() {
  domain_->enter(kSlotGraph, "graph");
  std::uint64_t seen = 0;
  while (!shutting_down()) {
    if (graph_go_.load(std::memory_order_acquire) == graph_solved_.load(std::memory_order_relaxed)) {
      if (domain_->wait(rt::WaitSpec{rt::kForever, -1, -1, kEvGraphGo}, &seen) == rt::WakeReason::kStopping) break;
      continue;
    }
    const std::uint64_t go = graph_go_.load(std::memory_order_acquire);
    graph_->solve();  // the copy begin_optimization() made: nothing the planner touches meanwhile
    graph_solved_.store(go, std::memory_order_release);
    domain_->post(kEvGraphDone);
  }
  domain_->leave();
}

bool Daemon::plan_lost(TimeNs now) {
  if (!lost_seen_) {
    // The map is frozen while lost: one sync (re-indexing what changed since the last loss).
    lost_seen_ = true;
    ambiguous_reported_ = false;
    lost_since_ns_ = now;
    matcher_->sync(loc_->map());
    confirmer_->reset();
  }
  if (lost_gave_up_.load(std::memory_order_relaxed)) return false;
  const core::GlobalMatchResult gm = matcher_->match(loc_->last_features());
  const core::ConfirmResult c = confirmer_->add(*matcher_, plan_odom_);
  const double lost_s = static_cast<double>(now - lost_since_ns_) * 1e-9;
  if (c.status == core::ConfirmStatus::kConfirmed) {
    Eigen::Matrix3d cov = Eigen::Matrix3d::Zero();
    cov.diagonal() << 0.05 * 0.05, 0.05 * 0.05, 0.035 * 0.035;
    loc_->reset_pose(c.T_map_base, cov);
    loc_->set_update_map(true);
    loss_->reset();
    lost_seen_ = false;
    const int k = n_found_.load(std::memory_order_relaxed);
    if (k < kMaxLossEvents) {
      found_at_s_[static_cast<std::size_t>(k)] = static_cast<double>(now - t0_ns_) * 1e-9;
      n_found_.store(k + 1, std::memory_order_release);
    }
    lost_.store(false, std::memory_order_release);
    event("relocalized at %.2f,%.2f,%.1f after %.1f s lost (fit %.2f, %d scans agreeing)", c.T_map_base.x_m,
          c.T_map_base.y_m, c.T_map_base.th_rad * 180.0 / std::numbers::pi, lost_s, gm.best.fit, c.streak);
    return true;
  }
  if (c.status == core::ConfirmStatus::kAmbiguous && !ambiguous_reported_) {
    ambiguous_reported_ = true;
    event("lost: ambiguous (%d of %d places agree): turning to tell them apart", c.agreeing_tracks, c.tracks);
  }
  if (now - lost_since_ns_ > kRelocTimeoutNs) {
    lost_gave_up_.store(true, std::memory_order_release);
    srt_->stop();
    event("lost: not relocalized within %.0f s: the robot stopped", static_cast<double>(kRelocTimeoutNs) * 1e-9);
  }
  return false;
}

// --- supervisor ----------------------------------------------------------------------------------

void Daemon::supervisor_thread() {
  domain_->enter(kSlotSupervisor, "supervisor");
  if (notifier_.enabled()) {
    notifier_.ready();
    notifier_.status(opt_.mode == Mode::kLive ? "running on the robot" : "running");
  }
  const std::int64_t watchdog_us = notifier_.watchdog_period_us();
  auto last_pet = std::chrono::steady_clock::now();
  TimeNs next = domain_->now_ns();
  const bool status_line = !opt_.quiet && opt_.mode != Mode::kLive && ::isatty(STDERR_FILENO);
  std::uint64_t scans_seen = 0;
  TimeNs scans_stalled_since = -1;
  bool laser_silence_reported = false;
  TimeNs next_rss = domain_->now_ns();
  bool rt_reported = false;
  std::uint64_t loc_progress_seen = 0, scans_in_seen = 0;
  TimeNs last_scan_in_ns = -1;
  TimeNs loc_progress_ns = -1;
  bool loc_late = false;
  while (!shutting_down()) {
    next += kSupervisorPeriodNs;
    if (domain_->sleep_until(next) == rt::WakeReason::kStopping) break;
    const TimeNs now = domain_->now_ns();
    const double t_s = static_cast<double>(now - t0_ns_) * 1e-9;
    if (!rt_reported && !rt_setup_.warning().empty()) event("%s", rt_setup_.warning().c_str());
    rt_reported = true;
    if (now >= next_rss) {
      next_rss += 60 * rt::kNsPerS;
      const std::size_t k = n_rss_.load(std::memory_order_relaxed);
      if (k < kRssSamples) {
        rss_kib_[k] = {t_s, static_cast<double>(rt::resident_kib())};
        n_rss_.store(k + 1, std::memory_order_release);
      }
    }
    if (g_signal != 0) {
      begin_shutdown(g_signal == SIGINT ? "SIGINT" : "SIGTERM");
      break;
    }
    if (opt_.duration_s > 0.0 && t_s >= opt_.duration_s) {
      begin_shutdown("--duration reached");
      break;
    }
    PlannerMsg pm;
    RobotMsg rm;
    const bool have_pm = planner_box_.read_latest(pm);
    const bool have_rm = robot_box_.read_latest(rm);
    if (opt_.mode != Mode::kLive && have_pm && pm.finished && have_rm && std::abs(rm.v_mps) < 1e-3 &&
        std::abs(rm.w_radps) < 1e-3) {
      begin_shutdown(low_battery_return_.load() ? "battery low, back at the root"
                     : pm.complete              ? "exploration complete, back at the root"
                                                : "the explorer stopped where it was (goals given up), the robot at rest");
      break;
    }
    if (feeder_ && feeder_->finished() && scans_done_.load() == scans_seen) {
      begin_shutdown("end of the recording");
      break;
    }
    // Deadlines: scans come in but no pose goes out (the controller stops on the stale pose).
    const std::uint64_t scans_in = scans_in_.load();
    if (scans_in != scans_in_seen) {
      // Scans again after a gap (the laser was away): the localization's deadline runs from now.
      if (last_scan_in_ns >= 0 && now - last_scan_in_ns > 3 * kSupervisorPeriodNs && loc_progress_ns >= 0)
        loc_progress_ns = std::max(loc_progress_ns, now);
      last_scan_in_ns = now;
    }
    if (scans_done_.load() != loc_progress_seen) {
      loc_progress_seen = scans_done_.load();
      loc_progress_ns = now;
      if (loc_late) event("localization: poses again");
      loc_late = false;
    } else if (scans_in != scans_in_seen && loc_progress_ns >= 0 && !loc_late && now - loc_progress_ns > kLocalizationDeadlineNs) {
      loc_late = true;
      localization_deadline_misses_.fetch_add(1, std::memory_order_relaxed);
      event("localization: no pose for %lld ms while scans arrive (deadline missed)",
            static_cast<long long>((now - loc_progress_ns) / rt::kNsPerMs));
    }
    scans_in_seen = scans_in;
    // Health: scans that stop coming while the laser should stream.
    const std::uint64_t scans = scans_done_.load();
    if (scans != scans_seen) {
      scans_seen = scans;
      scans_stalled_since = -1;
      laser_silence_reported = false;
    } else if (scans > 0) {
      if (scans_stalled_since < 0) scans_stalled_since = now;
      if (!laser_silence_reported && now - scans_stalled_since > 2 * rt::kNsPerS) {
        laser_silence_reported = true;
        event("no localized scan for 2 s (laser %s)", laser_streaming_.load() ? "streaming" : "not streaming");
        if (notifier_.enabled()) notifier_.status("waiting for the laser");
      }
    }
    StatusMsg st;
    st.t_ns = now;
    st.scans = scans;
    st.features = features_.load();
    st.nodes = have_pm ? pm.nodes : 0;
    st.explorer_state = have_pm ? pm.state : 0;
    st.paused = paused_.load() || held_by_robot_.load();
    st.robot_connected = have_rm && rm.connected;
    st.laser_streaming = laser_streaming_.load();
    st.battery_v = have_rm ? rm.battery_v : 0.0;
    status_box_.write(st);
    const auto wall = std::chrono::steady_clock::now();
    if (watchdog_us > 0 && wall - last_pet >= std::chrono::microseconds(watchdog_us / 2)) {
      notifier_.watchdog();
      last_pet = wall;
    }
    if (status_line && wall - last_status_ >= std::chrono::milliseconds(500)) {
      last_status_ = wall;
      std::fprintf(stderr, "\r%8.1f s  scans %6llu  features %4d  nodes %4d  %-11s %s%s   ", t_s,
                   static_cast<unsigned long long>(scans), st.features, st.nodes,
                   core::explorer_state_name(static_cast<core::ExplorerState>(st.explorer_state)),
                   devices_ ? ("coverage " + std::to_string(static_cast<int>(devices_->coverage() * 100.0)) + " %").c_str() : "",
                   st.paused ? "  (paused)" : "");
      std::fflush(stderr);
    }
  }
  if (status_line) std::fputc('\n', stderr);
  if (notifier_.enabled()) notifier_.stopping();
  domain_->leave();
}

// --- io ------------------------------------------------------------------------------------------

void Daemon::take_trajectory(const TrajMsg& tm) {
  TrajRecord r{tm, Pose2{}};
  const bool sim = devices_ != nullptr;
  if (sim) r.truth = devices_->true_pose_at(tm.stamp_ns);
  if (spill_ != nullptr && std::fwrite(&r, sizeof r, 1, spill_) != 1) {
    std::fclose(spill_);  // the temporary disk is full: the final pass keeps the online rows
    spill_ = nullptr;
  }
  if (traj_n_ == 0) traj_first_ = tm;
  const Pose2 T_map_odom = start_pose_ * traj_first_.odo.inverse();
  if (traj_n_ > 0) traj_est_m_ += (tm.est.translation() - traj_last_.est.translation()).norm();
  traj_last_ = tm;
  ++traj_n_;
  traj_new_.push_back(r);
  traj_odom_wait_ms_.push_back(tm.odom_wait_ms);
  traj_matched_ += tm.matched;
  traj_online_.add(tm.est, T_map_odom * tm.odo, sim ? &r.truth : nullptr);
}

void Daemon::TrajFigures::add(const Pose2& est, const Pose2& odo, const Pose2* truth) {
  if (truth != nullptr) {
    const double e = (est.translation() - truth->translation()).norm();
    const double eo = (odo.translation() - truth->translation()).norm();
    se += e * e;
    so += eo * eo;
    max_pos = std::max(max_pos, e);
    max_head = std::max(max_head, std::abs(wrap_pi(est.th_rad - truth->th_rad)));
  }
  if (n++ == 0 || (est.translation() - kept).norm() >= kSvgPathStep_m) {
    kept = est.translation();
    paths.estimated_path.push_back(est.translation());
    paths.odometry_path.push_back(odo.translation());
    if (truth != nullptr) paths.true_path.push_back(truth->translation());
  }
}

io::TrajectoryRow Daemon::row_of(const TrajRecord& r, const Pose2& T_map_odom, const Pose2& est) const {
  io::TrajectoryRow row;
  row.t_s = static_cast<double>(r.msg.stamp_ns - t0_ns_) * 1e-9;
  row.est = est;
  row.odo = T_map_odom * r.msg.odo;
  row.matched = r.msg.matched;
  row.quality = r.msg.quality;
  row.has_truth = devices_ != nullptr;
  row.truth = r.truth;
  return row;
}

bool Daemon::append_trajectory(std::string& err) {
  // Appended, not rewritten: a refresh costs what came since the last one. A failed append is cut
  // back to the last whole one, so the file stays readable; its rows come again at the next.
  const fs::path path = out_ / "trajectory.csv";
  std::FILE* f = std::fopen(path.c_str(), csv_started_ ? "r+" : "w");
  if (f == nullptr) {
    err = path.string() + ": " + std::strerror(errno);
    return false;
  }
  bool ok = std::fseek(f, csv_good_bytes_, SEEK_SET) == 0;
  if (ok && !csv_started_) ok = io::write_trajectory_header(f);
  const Pose2 T_map_odom = start_pose_ * traj_first_.odo.inverse();
  for (std::size_t i = 0; ok && i < traj_new_.size(); ++i) ok = io::write_trajectory_row(f, row_of(traj_new_[i], T_map_odom, traj_new_[i].msg.est));
  ok = ok && std::fflush(f) == 0;
  const long end = ok ? std::ftell(f) : csv_good_bytes_;
  if (!ok) err = path.string() + ": " + std::strerror(errno);
  ok = ok && end >= 0;
  if (ok) {
    csv_good_bytes_ = end;
    csv_started_ = true;
    traj_new_.clear();
  }
  // Cut back what a failed append left (or nothing: it ended there).
  const bool cut = ::ftruncate(fileno(f), csv_good_bytes_) == 0;
  std::fclose(f);
  return ok && cut;
}

void Daemon::drain_io() {
  TrajMsg tm;
  while (traj_ring_.try_pop(tm)) take_trajectory(tm);
  ControlPoseMsg cp;
  if (devices_ != nullptr && control_pose_box_.read_if_newer(cp, control_pose_seen_))
    control_pose_err_m_.push_back(
        static_cast<float>((cp.T_map_base.translation() - devices_->true_pose_at(cp.stamp_ns).translation()).norm()));
  EventMsg em;
  while (event_ring_.try_pop(em)) {
    const double t_s = static_cast<double>(em.t_ns - t0_ns_) * 1e-9;
    events_.event(t_s, em.text.data());
    if (opt_.mode == Mode::kLive || opt_.quiet || !::isatty(STDERR_FILENO))
      std::fprintf(stderr, "splamd: %.3f %s\n", t_s, em.text.data());
  }
  const auto drain = [&](auto& ring) {
    ByteChunk c;
    while (ring.try_pop(c)) {
      if (!recording_) continue;
      std::string err;
      if (!recorder_.append(static_cast<record::Stream>(c.stream), c.t_ns - t0_ns_, {c.data.data(), c.len}, &err)) {
        // Stop recording, keep running; what is written stays readable.
        recording_ = false;
        record_error_ = err;
        events_.event(static_cast<double>(c.t_ns - t0_ns_) * 1e-9, "recording stopped: " + err);
      }
    }
  };
  drain(arcos_rec_ring_);
  drain(scip_rec_ring_);
  drain(note_rec_ring_);
}

std::string Daemon::status_text() const {
  StatusMsg st;
  status_box_.read_latest(st);
  PlannerMsg pm;
  const bool have_pm = planner_box_.read_latest(pm);
  std::ostringstream o;
  o << "ok\n";
  o << "time_s: " << static_cast<double>(st.t_ns - t0_ns_) * 1e-9 << "\n";
  o << "mode: " << (opt_.mode == Mode::kLive ? "live" : opt_.mode == Mode::kSim ? "sim" : "replay") << "\n";
  o << "scans: " << st.scans << "\nfeatures: " << st.features << "\nnodes: " << st.nodes << "\n";
  o << "explorer: " << (have_pm ? core::explorer_state_name(static_cast<core::ExplorerState>(pm.state)) : "starting") << "\n";
  o << "paused: " << (paused_.load() ? "yes" : "no") << "\n";
  o << "held_by_robot: " << (held_by_robot_.load() ? "yes" : "no") << "\n";
  o << "robot: " << (st.robot_connected ? "connected" : "not connected") << "\n";
  o << "laser: " << (st.laser_streaming ? "streaming" : "not streaming") << "\n";
  o << "battery_v: " << st.battery_v << "\n";
  o << "out: " << out_.string() << "\n";
  return o.str();
}

void Daemon::handle_ctl(const CtlRequest& r, std::string& reply) {
  CtlMsg m;
  switch (r.kind) {
    case CtlRequest::Kind::kStatus: reply = status_text(); return;
    case CtlRequest::Kind::kPause:
      paused_.store(true);
      event("ctl: pause");
      reply = "ok paused\n";
      return;
    case CtlRequest::Kind::kResume:
      paused_.store(false);
      if (held_by_robot_.exchange(false)) event("ctl: resume after the robot's own stop");
      event("ctl: resume");
      m.kind = CtlMsg::kResume;
      break;
    case CtlRequest::Kind::kStop: m.kind = CtlMsg::kStop; event("ctl: stop"); break;
    case CtlRequest::Kind::kHome: m.kind = CtlMsg::kHome; event("ctl: home"); break;
    case CtlRequest::Kind::kGoto:
      m.kind = CtlMsg::kGoto;
      m.x_m = r.x_m;
      m.y_m = r.y_m;
      m.th_rad = r.th_rad;
      m.has_th = r.has_th;
      event("ctl: goto %.2f,%.2f", r.x_m, r.y_m);
      break;
  }
  reply = ctl_ring_.try_push(m) ? "ok\n" : "error: busy, try again\n";
}

void Daemon::io_thread() {
  domain_->enter(kSlotIo, "io");
  while (!(shutting_down() && arcos_done_.load() && scip_done_.load())) {
    if (domain_->sleep_until(domain_->now_ns() + kIoPeriodNs) == rt::WakeReason::kStopping) break;
    drain_io();
    if (ctl_open_) ctl_.poll(0, [this](const CtlRequest& r) {
      std::string reply;
      handle_ctl(r, reply);
      return reply;
    });
    MapSnapshot* s = snapshot_.exchange(nullptr);
    if (s != nullptr) snap_.reset(s);
    const auto wall = std::chrono::steady_clock::now();
    if (wall - last_refresh_ >= std::chrono::seconds(5)) {
      last_refresh_ = wall;
      write_outputs(false);
      if (recording_) {
        std::string err;
        if (!recorder_.flush(&err)) {
          recording_ = false;
          record_error_ = err;
        }
      }
    }
  }
  domain_->leave();
}

void Daemon::write_outputs(bool final_pass) {
  std::string err;
  const bool sim = devices_ != nullptr;
  // The run's figures: the online estimate's, kept as the scans came; the last pass reads the
  // spilled records back and takes the pose graph's corrections (the ATE after loop closure).
  TrajFigures fig_final;
  const TrajFigures* fig = &traj_online_;
  std::vector<io::TrajectoryRow> rows;  // the last pass only
  bool traj_ok = true;
  if (final_pass && spill_ != nullptr && std::fflush(spill_) == 0 && std::fseek(spill_, 0, SEEK_SET) == 0) {
    const Pose2 T_map_odom = start_pose_ * traj_first_.odo.inverse();
    rows.reserve(traj_n_);
    TrajRecord r;
    for (std::size_t i = 0; i < traj_n_ && std::fread(&r, sizeof r, 1, spill_) == 1; ++i) {
      const Pose2 est = cfg_.graph.enabled && i < graph_->scan_count() ? graph_->corrected_pose(i) : r.msg.est;
      const io::TrajectoryRow row = row_of(r, T_map_odom, est);
      fig_final.add(row.est, row.odo, sim ? &row.truth : nullptr);
      rows.push_back(row);
    }
    traj_ok = rows.size() == traj_n_;
    if (traj_ok) fig = &fig_final;
    if (traj_ok)
      traj_ok = atomic_write(out_ / "trajectory.csv", [&](const fs::path& p, std::string& e) { return io::write_trajectory_csv(p, rows, e); }, err);
    if (traj_ok) csv_started_ = false;  // rewritten whole
  }
  if (!final_pass || rows.size() != traj_n_) {
    // The run goes on (or its spill was lost): what came since the last refresh is appended.
    if (final_pass) rows.clear();
    traj_ok = append_trajectory(err);
  }
  io::SvgLayers layers = fig->paths;
  std::vector<io::MapSpline> splines;
  if (final_pass) {
    splines = io::export_map(loc_->map());
    layers.srt_edges.clear();
    for (int i = 1; i < srt_->tree().size(); ++i) {
      const core::SrtNode& nd = srt_->tree().node(i);
      layers.srt_edges.push_back({srt_->tree().node(nd.parent).T_map_node.translation(), nd.T_map_node.translation()});
    }
  } else if (snap_) {
    splines = snap_->splines;
    layers.srt_edges = snap_->tree_edges;
  }
  if (world_)
    for (const auto& e : world_->elements()) layers.world_walls.push_back(e.outline);
  layers.title = std::string("splamd ") + (opt_.mode == Mode::kSim ? "--sim" : opt_.mode == Mode::kReplay ? "--replay" : "") +
                 (world_ ? " " + world_->name() : "");
  bool ok = traj_ok &&
            atomic_write(out_ / "map.json", [&](const fs::path& p, std::string& e) { return io::write_map_json(p, splines, e); }, err) &&
            atomic_write(out_ / "map.svg", [&](const fs::path& p, std::string& e) { return io::write_map_svg(p, splines, layers, e); }, err);
  if (ok && final_pass) {
    std::vector<Pose2> est_path(rows.size());
    std::transform(rows.begin(), rows.end(), est_path.begin(), [](const io::TrajectoryRow& r) { return r.est; });
    ok = io::write_occupancy_map(out_ / "map", splines, est_path, {}, err);
  }

  io::RunSummary sm;
  sm.mode = opt_.mode == Mode::kLive ? "live" : opt_.mode == Mode::kSim ? "sim" : "replay";
  sm.input = opt_.mode == Mode::kSim ? opt_.world : opt_.mode == Mode::kReplay ? opt_.replay_file
                                                   : cfg_.serial.arcos.path + " " + cfg_.serial.scip.path;
  sm.scans = traj_n_;
  sm.duration_s = traj_n_ == 0 ? 0.0 : static_cast<double>(traj_last_.stamp_ns - traj_first_.stamp_ns) * 1e-9;
  sm.wall_s = std::chrono::duration<double>(std::chrono::steady_clock::now() - wall0_).count();
  sm.features = traj_n_ == 0 ? 0 : traj_last_.features;
  PlannerMsg pm;
  const bool have_pm = planner_box_.read_latest(pm);
  sm.srt_nodes = have_pm ? pm.nodes : 0;
  // A soak's measure: the per-scan pipeline's first and last 10 minutes (6 000 scans at 10 Hz),
  // taken before percentiles() sorts them, and the resident memory every 60 s.
  constexpr std::size_t kTenMinutes = 6000;
  // The localization thread's own record of every scan's latency (fixed, allocated at start).
  std::vector<double> lat(latency_us_.begin(),
                          latency_us_.begin() + static_cast<std::ptrdiff_t>(std::min(n_latency_.load(), latency_us_.size())));
  if (lat.size() >= 2 * kTenMinutes) {
    std::vector<double> first(lat.begin(), lat.begin() + kTenMinutes), last(lat.end() - kTenMinutes, lat.end());
    const io::Percentiles pf = io::percentiles(first), pl = io::percentiles(last);
    sm.extra["latency_us_first_10min"] = io::percentiles_json(pf);
    sm.extra["latency_us_last_10min"] = io::percentiles_json(pl);
  }
  sm.latency_us = io::percentiles(lat);
  nlohmann::json rss = nlohmann::json::array();
  for (std::size_t i = 0; i < std::min(n_rss_.load(std::memory_order_acquire), kRssSamples); ++i)
    rss.push_back({rss_kib_[i][0], rss_kib_[i][1]});
  sm.extra["rss_kib"] = rss;
  sm.allocations_after_init = allocations_.load();
  std::vector<double> e2e;
  const std::size_t ne = std::min(n_e2e_.load(), latency_e2e_us_.size());
  e2e.assign(latency_e2e_us_.begin(), latency_e2e_us_.begin() + static_cast<std::ptrdiff_t>(ne));
  const io::Percentiles pe = io::percentiles(e2e);
  sm.extra["latency_e2e_us"] = io::percentiles_json(pe);
  double distance = traj_est_m_;  // online; the corrected path's on the last pass
  if (!rows.empty()) {
    distance = 0.0;
    for (std::size_t i = 1; i < rows.size(); ++i) distance += (rows[i].est.translation() - rows[i - 1].est.translation()).norm();
  }
  sm.distance_m = sim ? devices_->distance_m() : distance;
  const double n = std::max<double>(1.0, static_cast<double>(traj_n_));
  if (sim) {
    sm.extra["coverage"] = devices_->coverage();
    sm.extra["ate_rmse_m"] = std::sqrt(fig->se / n);
    sm.extra["online_ate_rmse_m"] = std::sqrt(traj_online_.se / n);  // the estimate as it was at each scan
    sm.extra["odom_ate_rmse_m"] = std::sqrt(fig->so / n);
    sm.extra["max_pos_err_m"] = fig->max_pos;
    sm.extra["max_heading_err_deg"] = fig->max_head * 180.0 / std::numbers::pi;
    sm.extra["collisions"] = devices_->collisions();
    // The pose the controller steered by (the estimate dead-reckoned to the control step).
    std::vector<double> ce(control_pose_err_m_.begin(), control_pose_err_m_.end());
    const io::Percentiles pc = io::percentiles(ce);
    sm.extra["control_pose_error_m"] = io::percentiles_json(pc);
    sm.extra["time_to_95_s"] = devices_->time_to_95_s();
    sm.extra["path_to_95_m"] = devices_->path_to_95_m();
    sm.extra["seed"] = opt_.seed;
  }
  sm.extra["exploration_complete"] = have_pm && pm.complete;
  if (sim) kidnap_summary(sm.extra, rows, final_pass);
  else io::set_no_kidnaps(sm.extra);
  sm.extra["loop_closures"] = final_pass ? graph_->loop_edges() : 0;
  sm.extra["graph_optimizations"] = final_pass ? graph_->optimizations() : 0;  // applied
  sm.extra["false_loop_closures"] = 0;
  sm.extra["stale_commands"] = stale_commands_.load();
  sm.extra["localization_late_stops"] = localization_late_stops_.load();
  sm.extra["deadline_misses"] = {{"control", control_deadline_misses_.load()},
                                 {"localization", localization_deadline_misses_.load()}};
  sm.extra["odometry_extrapolated_scans"] = odom_extrapolated_.load();
  std::vector<double> waits(traj_odom_wait_ms_.begin(), traj_odom_wait_ms_.end());
  const io::Percentiles pw = io::percentiles(waits);
  sm.extra["odometry_wait_ms"] = io::percentiles_json(pw);
  sm.extra["dropped_scans"] = dropped_scans_.load() + scan_ring_.dropped();
  drivers::arcos::ClientStats as;
  drivers::scip::UrgCounters us;
  (void)arcos_stats_box_.read_latest(as);
  (void)scip_stats_box_.read_latest(us);
  sm.extra["links"] = {{"arcos", {{"bad_checksums", as.bad_checksums}, {"junk_bytes", as.junk_bytes},
                                  {"link_losses", as.link_losses}, {"reconnects", as.reconnects},
                                  {"implausible_sips", as.implausible_sips}, {"enable_retries", as.enable_retries}}},
                       {"scip", {{"bad_frames", us.bad_frames}, {"disconnects", us.disconnects},
                                 {"reconnects", us.reconnects}, {"recoveries", us.recoveries}}}};
  if (devices_ && final_pass) {
    // What the simulated links did ([sim.faults.*]); read once the devices thread has ended.
    const auto link = [](const hil::sim::LinkFaults& f) {
      const auto dir = [](const hil::faults::FaultCounts& c) {
        return nlohmann::json{{"bytes", c.bytes_in}, {"flipped", c.flipped}, {"dropped", c.dropped},
                              {"duplicated", c.duplicated}, {"bursts", c.bursts}};
      };
      return nlohmann::json{{"to_host", dir(f.to_host)}, {"from_host", dir(f.from_host)}, {"outages", f.outages}};
    };
    sm.extra["faults_injected"] = {{"arcos", link(devices_->link_faults(0))}, {"scip", link(devices_->link_faults(1))}};
    nlohmann::json outs = nlohmann::json::array();
    const auto s_of = [&](TimeNs t) { return t < 0 ? -1.0 : static_cast<double>(t - t0_ns_) * 1e-9; };
    for (const hil::sim::OutageRecord& o : devices_->outages())
      outs.push_back({{"device", o.device == 0 ? "p3dx" : "urg"}, {"from_s", s_of(o.down_ns)}, {"to_s", s_of(o.up_ns)},
                      {"last_bytes_s", s_of(o.last_to_host_ns)}, {"moving", o.moving},
                      {"stop_commanded_s", s_of(o.stop_commanded_ns)}, {"at_rest_s", s_of(o.at_rest_ns)}});
    sm.extra["outages"] = outs;
    nlohmann::json stalls = nlohmann::json::array();
    for (const hil::sim::StopWatch& w : devices_->stop_watches()) {
      const DaemonOptions::Stall& st = opt_.stalls[static_cast<std::size_t>(w.tag)];
      stalls.push_back({{"thread", st.thread}, {"from_s", s_of(w.since_ns)}, {"for_s", st.for_s}, {"moving", w.moving},
                        {"stop_commanded_s", s_of(w.stop_commanded_ns)}, {"at_rest_s", s_of(w.at_rest_ns)}});
    }
    sm.extra["stalls"] = stalls;
  }
  sm.extra["matched_mean"] = static_cast<double>(traj_matched_) / n;
  sm.extra["speed"] = opt_.speed;
  sm.extra["config"] = opt_.config_file.string();
  sm.extra["ended_by"] = shutdown_reason_;
  if (!opt_.record_file.empty()) {
    sm.extra["recording"] = opt_.record_file;
    sm.extra["recording_error"] = record_error_;
    sm.extra["recording_dropped_chunks"] = arcos_rec_ring_.dropped() + scip_rec_ring_.dropped();
  }
  if (ok) ok = atomic_write(out_ / "summary.json", [&](const fs::path& p, std::string& e) { return io::write_summary_json(p, sm, e); }, err);
  if (!ok) {
    // Reported once a run; the run goes on and the last complete files stay.
    if (write_failures_++ == 0) {
      events_.event(sm.duration_s, "cannot write the outputs: " + err);
      std::fprintf(stderr, "splamd: %.3f cannot write the outputs: %s (the run goes on; reported once)\n", sm.duration_s, err.c_str());
    }
  }
}

void Daemon::kidnap_summary(nlohmann::json& extra, const std::vector<io::TrajectoryRow>& rows, bool final_pass) const {
  const std::vector<hil::sim::KidnapRecord> kid = devices_->kidnaps();
  const int n_lost = std::min(n_lost_.load(std::memory_order_acquire), kMaxLossEvents);
  std::vector<double> detection(kid.size(), -1.0), reloc(kid.size(), -1.0);
  nlohmann::json where = nlohmann::json::array();
  for (std::size_t k = 0; k < kid.size(); ++k) {
    const double tk = static_cast<double>(kid[k].t_ns - t0_ns_) * 1e-9;
    const double tk1 = k + 1 < kid.size() ? static_cast<double>(kid[k + 1].t_ns - t0_ns_) * 1e-9 : 1e300;
    // Back: the first scan within 0.3 m and 5 deg of the truth after one that was not (the scans
    // swept before the kidnap are still where the robot was).
    bool off = false;
    for (const io::TrajectoryRow& row : rows) {
      if (row.t_s < tk || row.t_s >= tk1) continue;
      const bool near = (row.est.translation() - row.truth.translation()).norm() <= 0.3 &&
                        std::abs(wrap_pi(row.est.th_rad - row.truth.th_rad)) <= 5.0 * std::numbers::pi / 180.0;
      if (!near) off = true;
      else if (off) {
        reloc[k] = row.t_s - tk;
        break;
      }
    }
    where.push_back({{"t_s", tk},
                     {"from", {kid[k].from.x_m, kid[k].from.y_m, kid[k].from.th_rad}},
                     {"to", {kid[k].to.x_m, kid[k].to.y_m, kid[k].to.th_rad}}});
  }
  // A loss counts for the kidnap before it when that one was not yet detected nor relocalized.
  int false_detections = 0, detected = 0, relocalized = 0;
  for (int i = 0; i < n_lost; ++i) {
    const double t = lost_at_s_[static_cast<std::size_t>(i)];
    bool ours = false;
    for (std::size_t k = kid.size(); k-- > 0;) {
      const double tk = static_cast<double>(kid[k].t_ns - t0_ns_) * 1e-9;
      if (tk > t) continue;
      ours = detection[k] < 0.0 && (reloc[k] < 0.0 || t - tk <= reloc[k]);
      if (ours) detection[k] = t - tk;
      break;
    }
    if (!ours) ++false_detections;
  }
  for (std::size_t k = 0; k < kid.size(); ++k) {
    detected += detection[k] >= 0.0 ? 1 : 0;
    relocalized += reloc[k] >= 0.0 ? 1 : 0;
  }
  extra["kidnaps"] = kid.size();
  extra["kidnaps_detected"] = detected;
  extra["kidnap_detection_s"] = detection;
  extra["relocalized"] = relocalized;
  extra["relocalization_s"] = reloc;
  extra["false_kidnap_detections"] = false_detections;
  extra["kidnap_poses"] = where;
  extra["losses"] = n_lost;
  extra["relocalizations"] = std::min(n_found_.load(std::memory_order_acquire), kMaxLossEvents);
  if (final_pass) {  // the localization thread's counters, once it has ended
    extra["loss_max_disagree_scans"] = loss_->max_disagree_streak();
    extra["loss_max_starved_scans"] = loss_->max_starved_streak();
  }
}

// --- set-up and the run --------------------------------------------------------------------------

fs::path default_out_dir(const io::OutputConfig& c) {
  char stamp[32];
  const std::time_t now = std::time(nullptr);
  std::strftime(stamp, sizeof stamp, "%Y%m%d-%H%M%S", std::gmtime(&now));
  return io::runs_folder(c) / stamp;
}

int Daemon::prepare() {
  wall0_ = std::chrono::steady_clock::now();
  out_ = opt_.out_dir.empty() ? default_out_dir(cfg_.output) : opt_.out_dir;
  std::error_code ec;
  fs::create_directories(out_, ec);
  std::vector<std::string> prune_errors;
  std::vector<fs::path> pruned;
  if (opt_.out_dir.empty() && cfg_.output.keep_mib > 0)  // the state folder keeps the newest runs within its size
    pruned = io::prune_runs(out_.parent_path(), cfg_.output.keep_mib << 20, out_, &prune_errors);
  std::string err;
  if (ec || !events_.open(out_ / "events.log", err)) {
    std::fprintf(stderr, "splamd: cannot use the output folder %s: %s\n", out_.string().c_str(),
                 ec ? ec.message().c_str() : err.c_str());
    return kExitConfig;
  }
  if (opt_.mode == Mode::kLive) {
    domain_ = std::make_unique<rt::RealTimeDomain>();
  } else {
    auto d = std::make_unique<rt::SimTimeDomain>(0, opt_.speed);
    sim_domain_ = d.get();
    domain_ = std::move(d);
  }
  t0_ns_ = domain_->now_ns();
  if (opt_.mode == Mode::kSim) {
    fs::path wp = fs::exists(opt_.world) ? fs::path(opt_.world) : config_path("worlds/" + opt_.world + ".json");
    try {
      world_.emplace(hil::World::load_file(wp));
    } catch (const std::exception& e) {
      std::fprintf(stderr, "splamd: %s\n", e.what());
      return kExitData;
    }
    opt_.world = wp.string();
    start_pose_ = world_->start();
    hil::sim::SimDevicesConfig dc;
    dc.link_dir = (out_ / "devices").string();
    dc.seed = opt_.seed;
    dc.odometry = cfg_.sim.odometry;
    dc.baud = cfg_.serial.arcos.baud;
    dc.subclass = cfg_.sim.robot_subclass;
    dc.urg_timer_start_ms = opt_.urg_timer_start_ms;
    dc.events = opt_.sim_events;
    for (double t : cfg_.sim.urg_hardware_trouble_s) dc.events.push_back({t, hil::sim::SimEvent::Kind::kLaserTrouble, 0.0});
    dc.kidnap_at_s = opt_.kidnap_at_s;
    dc.arcos_faults = cfg_.sim.arcos_faults;
    dc.scip_faults = cfg_.sim.scip_faults;
    devices_ = std::make_unique<hil::sim::SimDevices>(*world_, dc, *domain_);
    if (!devices_->open(&err)) {
      std::fprintf(stderr, "splamd: the simulated robot: %s\n", err.c_str());
      return kExitInternal;
    }
    cfg_.serial.arcos.path = devices_->arcos_link();
    cfg_.serial.scip.path = devices_->scip_link();
  } else if (opt_.mode == Mode::kReplay) {
    feeder_ = std::make_unique<ReplayFeeder>(*domain_, (out_ / "devices").string());
    if (!feeder_->load(opt_.replay_file, &err)) {
      std::fprintf(stderr, "splamd: %s\n", err.c_str());
      return kExitData;
    }
    if (!feeder_->warning().empty()) std::fprintf(stderr, "splamd: warning: %s\n", feeder_->warning().c_str());
    start_pose_ = feeder_->start_pose();
    max_scans_ = feeder_->recorded_scans();
    opt_.seed = static_cast<std::uint32_t>(feeder_->seed());
    if (!feeder_->open(&err)) {
      std::fprintf(stderr, "splamd: replay: %s\n", err.c_str());
      return kExitInternal;
    }
    cfg_.serial.arcos.path = feeder_->arcos_link();
    cfg_.serial.scip.path = feeder_->scip_link();
  }
  loc_ = std::make_unique<core::Localizer>(cfg_.features, cfg_.localization, cfg_.map);
  graph_ = std::make_unique<core::GraphMapper>(cfg_.graph);
  core::PlannerParams pp = planner_params(cfg_);
  if (opt_.patrol_until_s > 0.0) pp.patrol_until_s = opt_.patrol_until_s;
  srt_ = std::make_unique<core::SrtExplorer>(pp);
  srt_->reset(opt_.seed);
  loss_ = std::make_unique<core::LossDetector>(cfg_.relocalization);
  core::GlobalMatcherParams gmp;
  gmp.T_base_laser = cfg_.localization.T_base_laser;
  gmp.huber_m = cfg_.localization.huber_m;
  matcher_ = std::make_unique<core::GlobalMatcher>(gmp);
  confirmer_ = std::make_unique<core::RelocConfirmer>();
  loc_scan_ = std::make_unique<ScanMsg>();
  latency_us_.assign(kLatencyCapacity, 0.0f);
  latency_e2e_us_.assign(kLatencyCapacity, 0.0f);
  traj_new_.reserve(1 << 13);
  traj_odom_wait_ms_.reserve(1 << 16);
  spill_ = std::tmpfile();
  if (spill_ == nullptr) {
    std::fprintf(stderr, "splamd: cannot open a temporary file for the trajectory: %s\n", std::strerror(errno));
    return kExitConfig;
  }
  arcos_tap_ = std::make_unique<RecordTap>(arcos_rec_ring_, *domain_, record::Stream::kArcosRx, record::Stream::kArcosTx);
  scip_tap_ = std::make_unique<RecordTap>(scip_rec_ring_, *domain_, record::Stream::kScipRx, record::Stream::kScipTx);
  if (!opt_.record_file.empty()) {
    record::Header h;
    h.seed = opt_.seed;
    h.start_ns = t0_ns_;
    h.mode = opt_.mode == Mode::kLive ? "live" : opt_.mode == Mode::kSim ? "sim" : "replay";
    h.config_toml = config_text_;
    nlohmann::json meta;
    meta["start_pose"] = {start_pose_.x_m, start_pose_.y_m, start_pose_.th_rad};
    meta["world"] = opt_.world;
    meta["arcos"] = cfg_.serial.arcos.path;
    meta["scip"] = cfg_.serial.scip.path;
    meta["version"] = SPLAMD_VERSION;
    h.metadata_json = meta.dump();
    if (!recorder_.open(opt_.record_file, h, &err)) {
      std::fprintf(stderr, "splamd: --record: %s\n", err.c_str());
      return kExitConfig;
    }
    recording_ = true;
    arcos_tap_->enabled = scip_tap_->enabled = true;
  }
  // The control socket: in the run's folder for simulated runs (parallel runs never collide).
  const std::string sock = !opt_.ctl_socket.empty() ? opt_.ctl_socket
                           : opt_.mode == Mode::kLive ? default_ctl_socket_path("")
                                                      : (out_ / "ctl.sock").string();
  if (sock.size() < 100 && ctl_.open(sock, &err)) {
    ctl_open_ = true;
  } else {
    events_.event(0.0, "no control socket: " + (sock.size() >= 100 ? sock + ": path too long" : err));
  }
  for (const fs::path& p : pruned) events_.event(0.0, "deleted the old run " + p.string() + " ([output] keep_mib)");
  for (const std::string& e : prune_errors) events_.event(0.0, "cannot delete an old run: " + e);
  events_.event(0.0, std::string("splamd ") + SPLAMD_VERSION + " started: " + (opt_.mode == Mode::kLive ? "live" : opt_.mode == Mode::kSim ? "sim " + opt_.world : "replay " + opt_.replay_file) +
                         ", config " + opt_.config_file.string() + ", seed " + std::to_string(opt_.seed));
  return kExitOk;
}

int Daemon::run() {
  const int rc = prepare();
  if (rc != kExitOk) return rc;
  std::signal(SIGTERM, on_signal);
  std::signal(SIGINT, on_signal);
  // Real-time set-up on the robot only (a simulated run is judged by its results, not its timing).
  if (opt_.mode == Mode::kLive && cfg_.rt.lock_memory)
    rt_setup_.lock_memory(static_cast<std::size_t>(cfg_.rt.prefault_stack_kib) * 1024);
  std::thread devices, arcos, scip, loc, control, planner, supervisor, io, graph;
  // Every thread is announced before any starts: simulated time moves only once all are in.
  if (devices_ || feeder_) domain_->expect(kSlotDevices);
  for (int slot = kSlotArcos; slot <= kSlotGraph; ++slot) domain_->expect(slot);
  if (devices_) {
    devices = std::thread([this] { devices_->run(kSlotDevices); });
  } else if (feeder_) {
    devices = std::thread([this] { feeder_->run(kSlotDevices); });
  }
  stalls_done_.assign(opt_.stalls.size(), 0);
  start_thread(arcos, kSlotArcos, &Daemon::arcos_thread);
  start_thread(scip, kSlotScip, &Daemon::scip_thread);
  start_thread(loc, kSlotLocalization, &Daemon::localization_thread);
  start_thread(control, kSlotControl, &Daemon::control_thread);
  start_thread(planner, kSlotPlanner, &Daemon::planner_thread);
  start_thread(supervisor, kSlotSupervisor, &Daemon::supervisor_thread);
  start_thread(io, kSlotIo, &Daemon::io_thread);
  start_thread(graph, kSlotGraph, &Daemon::graph_thread);
  for (std::thread* t : {&arcos, &scip, &loc, &control, &planner, &supervisor, &io, &graph}) t->join();
  const TimeNs end_ns = domain_->now_ns();
  if (devices_) {
    // Let the simulated robot come to rest on what the daemon sent it last.
    devices_->stop_after(end_ns + 3 * rt::kNsPerS);
    devices.join();
  } else if (feeder_) {
    feeder_->stop();
    devices.join();
  }
  drain_io();
  if (sim_domain_ != nullptr && sim_domain_->deadlocked()) {
    events_.event(static_cast<double>(end_ns - t0_ns_) * 1e-9, "internal error: every thread waits on nothing: " + sim_domain_->deadlock_report());
    exit_code_ = kExitInternal;
  }
  if (device_fault_.load() && exit_code_ == kExitOk) exit_code_ = kExitDevice;
  write_outputs(true);
  if (devices_) {
    const auto log = devices_->command_log();
    const auto tel = devices_->telemetry();
    nlohmann::json j;
    j["last_host_bytes_s"] = static_cast<double>(log.last_bytes_ns - t0_ns_) * 1e-9;
    j["last_motion_s"] = log.last_motion_ns < 0 ? -1.0 : static_cast<double>(log.last_motion_ns - t0_ns_) * 1e-9;
    j["stopped_at_s"] = log.stopped_at_ns < 0 ? -1.0 : static_cast<double>(log.stopped_at_ns - t0_ns_) * 1e-9;
    j["motors_off_s"] = log.motors_off_ns < 0 ? -1.0 : static_cast<double>(log.motors_off_ns - t0_ns_) * 1e-9;
    j["shutdown_s"] = static_cast<double>(end_ns - t0_ns_) * 1e-9;
    j["motors_enabled_at_end"] = tel.motors_enabled;
    j["v_mmps_at_end"] = tel.v_mmps;
    j["w_dps_at_end"] = tel.w_dps;
    std::ofstream(out_ / "sim_robot.json") << j.dump(2) << "\n";
  }
  if (recording_) {
    // The scans this run localized: its replay stops at the same one.
    const std::string note = "scans=" + std::to_string(scans_done_.load());
    std::string err;
    if (!recorder_.append(record::kNote, end_ns - t0_ns_, {reinterpret_cast<const std::uint8_t*>(note.data()), note.size()}, &err) ||
        !recorder_.finish(&err))
      events_.event(0.0, "recording: " + err);
  }
  events_.event(static_cast<double>(end_ns - t0_ns_) * 1e-9, std::string("stopped: ") + shutdown_reason_);
  events_.close();
  if (ctl_open_) ctl_.close();
  return exit_code_;
}

}  // namespace

int run_daemon(const DaemonOptions& options) {
  DaemonOptions o = options;
  if (o.config_file.empty()) {
    if (o.mode == Mode::kSim) {
      o.config_file = config_path("sim.toml");
    } else if (o.mode == Mode::kLive) {
      // Installed: <prefix>/etc/splamd (/etc/splamd for /usr); in the tree: config/splamd.toml.
      const fs::path prefix = executable_dir().parent_path();
      const fs::path installed = prefix == "/usr" ? fs::path("/etc/splamd/splamd.toml") : prefix / "etc/splamd/splamd.toml";
      o.config_file = fs::exists(installed) ? installed : config_path("splamd.toml");
    }
  }
  std::string text;
  SplamConfig cfg;
  try {
    if (o.mode == Mode::kReplay) {
      // The recording's own config, so the replay runs as the run did.
      std::string err;
      if (!ReplayFeeder::read_config(o.replay_file, text, &err)) {
        std::fprintf(stderr, "splamd: %s\n", err.c_str());
        return kExitData;
      }
      cfg = load_config_string(text, o.replay_file + " (its config)");
      o.config_file = o.replay_file;
    } else {
      std::ifstream in(o.config_file);
      std::stringstream ss;
      ss << in.rdbuf();
      text = ss.str();
      cfg = load_config(o.config_file);
    }
  } catch (const std::exception& e) {
    std::fprintf(stderr, "splamd: %s\n", e.what());
    return kExitConfig;
  }
  if (o.world.empty()) o.world = "corridors";
  Daemon d(o, std::move(cfg), std::move(text));
  return d.run();
}

}  // namespace splam::host::daemon
