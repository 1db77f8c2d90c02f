#include "hil_mocks/sim/sim_devices.hpp"

#include <algorithm>
#include <cmath>
#include <filesystem>
#include <numbers>
#include <random>

namespace splam::hil::sim {

namespace {

constexpr rt::TimeNs kNever = -1;
constexpr double kLaserRangeMax_m = 5.6;

}  // namespace

void apply_odometry_error(const OdometryErrorParams& e, p3dx::P3dxParams& p) {
  // The encoders see true travel / (1 + wheel error): odometry reports ds (1 + scale_error) when
  // both wheels are off by 1 / (1 + scale_error) - 1. Driving straight, the heading drifts by
  // (e_left - e_right) / wheelbase per metre.
  const double common = 1.0 / (1.0 + e.scale_error) - 1.0;
  const double half_diff = 0.5 * e.heading_bias_rad_per_m * p.wheelbase_m;
  p.left_wheel_error = common + half_diff;
  p.right_wheel_error = common - half_diff;
  // A turn in place is reported as (b_true / b_nominal) / (1 + common) of the true one: the
  // wheelbase takes the wheels' common error out, so turns are off by rot_scale_error alone (the
  // wheelbase set to rot_scale_error reported turns 3 % long, not 1 %).
  p.wheelbase_error = (1.0 + e.rot_scale_error) * (1.0 + common) - 1.0;
  // Random wheel travel: heading noise sqrt(2) n / wheelbase per sqrt(metre), matched to the
  // heading's random walk of [sim.odometry] (the translation's then comes out at n / sqrt(2), below
  // the harness's: one wheel noise cannot match both, and the heading is what drifts a map). Taking
  // trans_noise_m_per_sqrt_m per wheel gave 2.3 deg per sqrt(m), 4.6 times the config's 0.5.
  p.noise_m_per_sqrt_m = e.rot_noise_rad_per_sqrt_m * p.wheelbase_m / std::sqrt(2.0);
  p.noise_rad_per_sqrt_rad = e.rot_noise_rad_per_sqrt_rad;
}

namespace {

p3dx::P3dxParams robot_params(const SimDevicesConfig& c) {
  p3dx::P3dxParams p;
  if (!p3dx::P3dxParams::for_subclass(c.subclass, p)) p.subclass = c.subclass;  // another robot: its name only
  p.host_baud = c.baud;
  p.seed = c.seed;
  p.config_later_fields = false;  // the 101-byte CONFIGpac (p3dx_emulator.hpp says why)
  apply_odometry_error(c.odometry, p);
  return p;
}

UrgEmulatorConfig laser_params(const SimDevicesConfig& c) {
  UrgEmulatorConfig u;
  u.seed = 0x9E3779B97F4A7C15ull ^ c.seed;
  u.timer_start_ms = c.urg_timer_start_ms;
  u.noise_enabled = c.urg_noise;
  return u;
}

}  // namespace

SimDevices::SimDevices(const World& world, const SimDevicesConfig& config, rt::TimeDomain& domain)
    : world_(world),
      config_(config),
      domain_(domain),
      robot_(world, robot_params(config), world.start()),
      history_(4096),
      laser_(laser_params(config), &world, [this](rt::TimeNs t) { return history_.at(t); }, domain.now_ns()),
      to_host_{faults::FaultInjector(config.arcos_faults, config.seed * 4 + 0), faults::FaultInjector(config.scip_faults, config.seed * 4 + 1)},
      from_host_{faults::FaultInjector(config.arcos_faults, config.seed * 4 + 2), faults::FaultInjector(config.scip_faults, config.seed * 4 + 3)},
      free_space_(FreeSpace::compute(world)),
      coverage_(free_space_) {
  t0_ns_ = domain.now_ns();
  robot_now_ns_ = t0_ns_;
  history_.add(domain.now_ns(), world.start());
  truth_.reserve(2 * kTruthKept);
  truth_.push_back({domain.now_ns(), world.start()});
  arcos_pty_.attach(&domain);
  scip_pty_.attach(&domain);
}

bool SimDevices::open(std::string* error) {
  std::error_code ec;
  std::filesystem::create_directories(config_.link_dir, ec);
  return arcos_pty_.open(error) && scip_pty_.open(error) && arcos_pty_.link_to(arcos_link(), error) &&
         scip_pty_.link_to(scip_link(), error);
}

void SimDevices::queue_p3dx_output(rt::TimeNs t_ns) {
  // What the controller produced at t goes on the line after what is still being sent.
  out_buf_.clear();
  robot_.take_output(out_buf_);
  if (out_buf_.empty()) return;
  const rt::TimeNs byte_ns = config_.baud > 0 ? 10 * rt::kNsPerS / config_.baud : 0;
  const rt::TimeNs start = std::max(wire_free_ns_, t_ns);
  wire_free_ns_ = start + byte_ns * static_cast<rt::TimeNs>(out_buf_.size());
  wire_.push_back({wire_free_ns_, out_buf_});
}

void SimDevices::pump_p3dx_wire(rt::TimeNs t_ns) {
  queue_p3dx_output(t_ns);  // replies to what the host sent now
  while (!wire_.empty() && wire_.front().due_ns <= t_ns) {
    write_to_host(0, wire_.front().bytes);  // a pulled cable loses it
    wire_.pop_front();
  }
}

void SimDevices::write_to_host(int dev, std::span<const std::uint8_t> bytes) {
  if (unplugged_[dev]) return;
  last_to_host_ns_[dev] = robot_now_ns_;
  faulted_.clear();
  to_host_[dev].apply(bytes, faulted_);
  (void)(dev == 0 ? arcos_pty_ : scip_pty_).write_master(faulted_, 50);
}

bool SimDevices::update_link(int dev, rt::TimeNs t_ns) {
  const bool out = to_host_[dev].outage_at(static_cast<double>(t_ns - t0_ns_) * 1e-9) >= 0;
  drivers::PtyPair& pty = dev == 0 ? arcos_pty_ : scip_pty_;
  if (out && !unplugged_[dev]) {
    // The cable pulled: the host's port hangs up; what was on the line is lost.
    pty.close();
    unplugged_[dev] = true;
    const p3dx::P3dxTelemetry tel = robot_.telemetry();
    std::lock_guard<std::mutex> lk(mu_);
    OutageRecord o;
    o.device = dev;
    o.down_ns = t_ns;
    o.last_to_host_ns = last_to_host_ns_[dev];
    o.moving = std::abs(tel.v_mmps) > 1.0 || std::abs(tel.w_dps) > 0.5;
    outage_log_.push_back(o);
  } else if (!out && unplugged_[dev]) {
    // Plugged back: a new port at the same link, as udev makes it. The URG-04LX, powered from
    // its USB cable, boots again; the P3DX runs on its own battery and keeps its state.
    std::string err;
    if (pty.open(&err) && pty.link_to(dev == 0 ? arcos_link() : scip_link(), &err)) {
      unplugged_[dev] = false;
      if (dev == 1) laser_.power_cycle(t_ns);
      std::lock_guard<std::mutex> lk(mu_);
      for (OutageRecord& o : outage_log_)
        if (o.device == dev && o.up_ns < 0) o.up_ns = t_ns;
    }
  }
  return unplugged_[dev];
}

void SimDevices::step_to(rt::TimeNs t_ns) {
  std::uint8_t buf[1024];
  // The robot up to now on its old commands, a millisecond at a time: a SIP goes on the line
  // within 1 ms of the instant its odometry was taken (what the host's stamp assumes).
  for (rt::TimeNs tau = robot_now_ns_ + rt::kNsPerMs; tau < t_ns; tau += rt::kNsPerMs) {
    robot_.step(tau);
    queue_p3dx_output(tau);
  }
  robot_.step(t_ns);
  queue_p3dx_output(t_ns);
  robot_now_ns_ = t_ns;
  event_done_.resize(config_.events.size(), false);
  for (std::size_t i = 0; i < config_.events.size(); ++i) {
    const SimEvent& e = config_.events[i];
    if (event_done_[i] || t_ns - t0_ns_ < static_cast<rt::TimeNs>(e.t_s * 1e9)) continue;
    event_done_[i] = true;
    switch (e.kind) {
      case SimEvent::Kind::kBatteryVolts: robot_.set_battery_v(e.value); break;
      case SimEvent::Kind::kMotorsButton: robot_.press_motors_button(); break;
      case SimEvent::Kind::kLaserTrouble: laser_.inject_hardware_trouble(50, true); break;  // a reset clears it
    }
  }
  kidnap_done_.resize(config_.kidnap_at_s.size(), false);
  for (std::size_t k = 0; k < config_.kidnap_at_s.size(); ++k) {
    if (kidnap_done_[k] || t_ns - t0_ns_ < static_cast<rt::TimeNs>(config_.kidnap_at_s[k] * 1e9)) continue;
    kidnap_done_[k] = true;
    const core::Pose2 from = robot_.telemetry().true_pose;
    core::Pose2 to;
    if (!kidnap_pose(k, from, to)) continue;
    robot_.set_true_pose(to);
    std::lock_guard<std::mutex> lk(mu_);
    // The truth jumps at t: the old pose just before, the new one at t (not travelled).
    truth_.push_back({t_ns - 1, from});
    truth_.push_back({t_ns, to});
    history_.add(t_ns - 1, from);
    history_.add(t_ns, to);
    kidnaps_.push_back({t_ns, from, to});
  }
  // The host's bytes, stamped now (the host-to-robot line's time is not modelled).
  for (;;) {
    if (update_link(0, t_ns)) break;
    const drivers::IoResult r = arcos_pty_.read_master(buf, 0);
    if (r.status != drivers::IoStatus::kOk || r.bytes == 0) break;
    faulted_.clear();
    from_host_[0].apply({buf, r.bytes}, faulted_);
    robot_.receive(faulted_, t_ns);
    std::lock_guard<std::mutex> lk(mu_);
    log_.last_bytes_ns = t_ns;
  }
  for (;;) {
    if (update_link(1, t_ns)) break;
    const drivers::IoResult r = scip_pty_.read_master(buf, 0);
    if (r.status != drivers::IoStatus::kOk || r.bytes == 0) break;
    faulted_.clear();
    from_host_[1].apply({buf, r.bytes}, faulted_);
    laser_.receive({reinterpret_cast<const char*>(faulted_.data()), faulted_.size()}, t_ns);
  }
  const p3dx::P3dxTelemetry tel = robot_.telemetry();
  history_.add(t_ns, tel.true_pose);
  {
    std::lock_guard<std::mutex> lk(mu_);
    const core::Pose2& last = truth_.back().pose;
    distance_m_ += (tel.true_pose.translation() - last.translation()).norm();
    if (truth_.back().t_ns == t_ns) truth_.back().pose = tel.true_pose;  // a kidnap's sample at t
    else truth_.push_back({t_ns, tel.true_pose});
    // The daemon takes the truth at each scan as it drains it: a window is enough, and memory
    // stays flat over a long run.
    if (truth_.size() >= 2 * kTruthKept) truth_.erase(truth_.begin(), truth_.end() - kTruthKept);
    // A contact: the disk on a wall, or the emulator's own bumper (between two samples).
    const bool touching = world_.disk_collides(tel.true_pose.translation()) || tel.bumped;
    if (touching && !contact_) ++collisions_;
    contact_ = touching;
    const bool moving = std::abs(tel.v_mmps) > 1.0 || std::abs(tel.w_dps) > 0.5;
    if (moving) {
      log_.last_motion_ns = t_ns;
      log_.stopped_at_ns = kNever;
    } else if (log_.last_motion_ns >= 0 && log_.stopped_at_ns < 0) {
      log_.stopped_at_ns = t_ns;
    }
    // Once the cable was pulled (or a stop watched for): the stop (a zero target, from the host or
    // the robot's own watchdog), then the robot at rest.
    const auto track = [&](rt::TimeNs& stop_ns, rt::TimeNs& rest_ns) {
      if (stop_ns < 0 && tel.target_v_mmps == 0.0 && tel.target_w_dps == 0.0) stop_ns = t_ns;
      if (stop_ns >= 0 && rest_ns < 0 && !moving) rest_ns = t_ns;
    };
    for (OutageRecord& o : outage_log_) track(o.stop_commanded_ns, o.at_rest_ns);
    for (StopWatch& w : stop_watches_)
      if (t_ns >= w.since_ns) track(w.stop_commanded_ns, w.at_rest_ns);
    moving_ = moving;
    if (motors_were_enabled_ && !tel.motors_enabled) log_.motors_off_ns = t_ns;
    if (tel.motors_enabled) log_.motors_off_ns = kNever;
    motors_were_enabled_ = tel.motors_enabled;
  }
  laser_.step(t_ns);
  {
    // Coverage from what the laser really measured, from where it really was.
    std::lock_guard<std::mutex> lk(mu_);
    for (const UrgTruthScan& s : laser_.truth()) {
      if (s.scan_index < truth_scans_seen_) continue;
      truth_scans_seen_ = s.scan_index + 1;
      const core::Pose2 T_bl = laser_.config().T_base_laser;
      for (std::size_t k = 0; k < s.true_range_m.size(); ++k) {
        const int step = s.start_step + static_cast<int>(k) * s.cluster;
        const rt::TimeNs t_step = s.step0_time_ns + UrgEmulator::kScanPeriodNs * step / UrgEmulator::kAres;
        const core::Pose2 T_wl = history_.at(t_step) * T_bl;
        const double a = T_wl.th_rad + (step - UrgEmulator::kAfrt) * 2.0 * M_PI / UrgEmulator::kAres;
        const double r = s.true_range_m[k] > 0.0 ? s.true_range_m[k] : kLaserRangeMax_m;
        coverage_.add_beam(T_wl.translation(), a, r);
      }
      if (t95_s_ < 0.0 && coverage_.coverage() >= 0.95) {
        t95_s_ = static_cast<double>(t_ns - t0_ns_) * 1e-9;
        path95_m_ = distance_m_;
      }
    }
  }
  std::string out = laser_.take_output();
  if (!out.empty()) write_to_host(1, {reinterpret_cast<const std::uint8_t*>(out.data()), out.size()});
  pump_p3dx_wire(t_ns);
}

void SimDevices::run(int slot) {
  domain_.enter(slot, "devices");
  rt::TimeNs next_tick = domain_.now_ns();
  for (;;) {
    if (stop_.load(std::memory_order_acquire) && domain_.now_ns() >= stop_at_ns_.load(std::memory_order_acquire)) break;
    rt::TimeNs deadline = next_tick;
    deadline = std::min(deadline, laser_.next_due_ns());
    if (!wire_.empty()) deadline = std::min(deadline, wire_.front().due_ns);
    rt::WaitSpec w;
    w.deadline_ns = deadline;
    // A pulled cable has no port to wait on (the tick plugs it back in time).
    w.fd = unplugged_[0] ? -1 : arcos_pty_.master_fd();
    w.channel = unplugged_[0] ? -1 : rt::pty_channel(arcos_pty_.slave_path(), false);
    w.fd2 = unplugged_[1] ? -1 : scip_pty_.master_fd();
    w.channel2 = unplugged_[1] ? -1 : rt::pty_channel(scip_pty_.slave_path(), false);
    if (domain_.wait(w, nullptr) == rt::WakeReason::kStopping) break;
    const rt::TimeNs now = domain_.now_ns();
    step_to(now);
    while (next_tick <= now) next_tick += config_.tick_ns;
  }
  domain_.leave();
}

core::Pose2 SimDevices::true_pose_at(rt::TimeNs t_ns) const {
  std::lock_guard<std::mutex> lk(mu_);
  if (truth_.empty()) return {};
  auto it = std::lower_bound(truth_.begin(), truth_.end(), t_ns,
                             [](const TruthSample& s, rt::TimeNs t) { return s.t_ns < t; });
  if (it == truth_.end()) return truth_.back().pose;
  if (it == truth_.begin() || it->t_ns == t_ns) return it->pose;
  const TruthSample& b = *it;
  const TruthSample& a = *(it - 1);
  const double f = static_cast<double>(t_ns - a.t_ns) / static_cast<double>(b.t_ns - a.t_ns);
  return core::interpolate(a.pose, b.pose, f);
}


double SimDevices::time_to_95_s() const {
  std::lock_guard<std::mutex> lk(mu_);
  return t95_s_;
}

double SimDevices::path_to_95_m() const {
  std::lock_guard<std::mutex> lk(mu_);
  return path95_m_;
}

double SimDevices::coverage() const {
  std::lock_guard<std::mutex> lk(mu_);
  return coverage_.coverage();
}

int SimDevices::collisions() const {
  std::lock_guard<std::mutex> lk(mu_);
  return collisions_;
}

double SimDevices::distance_m() const {
  std::lock_guard<std::mutex> lk(mu_);
  return distance_m_;
}

bool SimDevices::kidnap_pose(std::size_t k, const core::Pose2& from, core::Pose2& to) const {
  // Seeded by the run's seed and the kidnap's index only: the same run kidnaps to the same place.
  std::mt19937_64 rng(0xC2B2AE3D27D4EB4Full ^ (static_cast<std::uint64_t>(config_.seed) << 8) ^ k);
  std::vector<core::Vec2> cells;
  {
    std::lock_guard<std::mutex> lk(mu_);
    for (int j = free_space_.j0(); j < free_space_.j0() + free_space_.ny(); ++j)
      for (int i = free_space_.i0(); i < free_space_.i0() + free_space_.nx(); ++i) {
        if (!free_space_.reachable(i, j) || !coverage_.covered(i, j)) continue;
        const core::Vec2 c = FreeSpace::cell_center(i, j);
        if ((c - from.translation()).norm() < config_.kidnap_min_distance_m) continue;
        cells.push_back(c);
      }
  }
  std::shuffle(cells.begin(), cells.end(), rng);
  for (const core::Vec2& c : cells) {
    if (world_.disk_collides(c) || world_.clearance_m(c) < config_.kidnap_clearance_m) continue;
    // A heading at least kidnap_min_turn_rad from the current one, either way.
    std::uniform_real_distribution<double> u(config_.kidnap_min_turn_rad, 2.0 * std::numbers::pi - config_.kidnap_min_turn_rad);
    to = core::Pose2{c.x(), c.y(), std::remainder(from.th_rad + u(rng), 2.0 * std::numbers::pi)};
    return true;
  }
  return false;
}

std::vector<KidnapRecord> SimDevices::kidnaps() const {
  std::lock_guard<std::mutex> lk(mu_);
  return kidnaps_;
}

SimDevices::CommandLog SimDevices::command_log() const {
  std::lock_guard<std::mutex> lk(mu_);
  return log_;
}

LinkFaults SimDevices::link_faults(int device) const {
  std::lock_guard<std::mutex> lk(mu_);
  LinkFaults f{to_host_[device].counts(), from_host_[device].counts(), 0};
  for (const OutageRecord& o : outage_log_) f.outages += o.device == device;
  return f;
}

void SimDevices::watch_stop(rt::TimeNs t_ns, int tag) {
  std::lock_guard<std::mutex> lk(mu_);
  StopWatch w;
  w.since_ns = t_ns;
  w.tag = tag;
  w.moving = moving_;
  stop_watches_.push_back(w);
}

std::vector<StopWatch> SimDevices::stop_watches() const {
  std::lock_guard<std::mutex> lk(mu_);
  return stop_watches_;
}

std::vector<OutageRecord> SimDevices::outages() const {
  std::lock_guard<std::mutex> lk(mu_);
  return outage_log_;
}

}  // namespace splam::hil::sim
