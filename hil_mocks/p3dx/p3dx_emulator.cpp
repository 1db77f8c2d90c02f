#include "hil_mocks/p3dx/p3dx_emulator.hpp"

#include <algorithm>
#include <cmath>
#include <numbers>

#include "hil_mocks/p3dx/sonar_ring.hpp"

namespace splam::hil::p3dx {

namespace {

constexpr double kDegToRad = std::numbers::pi / 180.0;


// Moves `v` toward `target` by at most rate*dt, with separate rates for speeding up and slowing down.
double ramp(double v, double target, double accel, double decel, double dt) {
  const bool speeding_up = (target > 0.0 && v >= 0.0 && target > v) || (target < 0.0 && v <= 0.0 && target < v);
  const double step = (speeding_up ? accel : decel) * dt;
  if (std::abs(target - v) <= step) return target;
  return v + (target > v ? step : -step);
}

std::vector<std::uint8_t> bare(std::uint8_t type) { return PacketWriter(type).finish(); }

}  // namespace

bool P3dxParams::for_subclass(const std::string& subclass, P3dxParams& out) {
  if (subclass == "p3dx") {
    out.subclass = subclass;
    out.dist_conv = 0.485;
    return true;
  }
  if (subclass == "p3dx-sh") {
    out.subclass = subclass;
    out.dist_conv = 1.0;
    return true;
  }
  return false;
}

P3dxEmulator::P3dxEmulator(const World& world, P3dxParams params)
    : P3dxEmulator(world, params, world.start()) {}

P3dxEmulator::P3dxEmulator(const World& world, P3dxParams params, core::Pose2 start)
    : world_(world), params_(std::move(params)), rng_(params_.seed), truth_(start) {
  sonar_on_ = params_.sonar_enabled_at_open;
  host_baud_ = params_.host_baud;
}

int P3dxEmulator::host_baud() const {
  std::lock_guard lock(mu_);
  return host_baud_;
}

void P3dxEmulator::queue(std::vector<std::uint8_t> frame) {
  out_.insert(out_.end(), frame.begin(), frame.end());
}

std::size_t P3dxEmulator::take_output(std::vector<std::uint8_t>& out) {
  std::lock_guard lock(mu_);
  const std::size_t n = out_.size();
  out.insert(out.end(), out_.begin(), out_.end());
  out_.clear();
  return n;
}

core::Pose2 P3dxEmulator::true_pose() const {
  std::lock_guard lock(mu_);
  return truth_;
}

void P3dxEmulator::set_true_pose(const core::Pose2& p) {
  std::lock_guard lock(mu_);
  truth_ = p;
}

void P3dxEmulator::set_battery_v(double v) {
  std::lock_guard lock(mu_);
  params_.battery_v = v;
}

void P3dxEmulator::press_motors_button() {
  std::lock_guard lock(mu_);
  motors_enabled_ = false;
}

P3dxTelemetry P3dxEmulator::telemetry() const {
  std::lock_guard lock(mu_);
  P3dxTelemetry t;
  t.true_pose = truth_;
  t.odom_pose_mm = {odo_x_mm_, odo_y_mm_, odo_th_rad_};
  t.v_mmps = v_;
  t.w_dps = w_;
  t.target_v_mmps = target_v_;
  t.target_w_dps = target_w_;
  t.open = link_ == Link::kOpen;
  t.motors_enabled = motors_enabled_;
  t.watchdog_tripped = watchdog_tripped_;
  t.bumped = bumped_front_ || bumped_rear_;
  t.stalled = stalled_;
  t.sips_sent = sips_sent_;
  t.commands = commands_;
  t.bad_checksums = rx_.bad_checksums();
  t.junk_bytes = rx_.junk_bytes();
  t.last_packet_ns = last_packet_ns_;
  t.xpos_raw = static_cast<std::uint16_t>(std::llround(odo_x_mm_ / params_.dist_conv) & 0x7FFF);
  t.ypos_raw = static_cast<std::uint16_t>(std::llround(odo_y_mm_ / params_.dist_conv) & 0x7FFF);
  t.thpos_raw = static_cast<std::int16_t>(((std::llround(odo_th_rad_ / params_.angle_conv_rad) % 4096) + 4096) % 4096);
  return t;
}

void P3dxEmulator::reset_controller() {
  std::lock_guard lock(mu_);
  close_session();
  odo_x_mm_ = odo_y_mm_ = odo_th_rad_ = 0.0;
  enc_left_mm_ = enc_right_mm_ = 0.0;
  out_.clear();
  rx_ = CommandReceiver{};
}

void P3dxEmulator::receive(std::span<const std::uint8_t> bytes, TimeNs now_ns) {
  std::lock_guard lock(mu_);
  for (std::uint8_t b : bytes) {
    if (rx_.push(b, cmd_)) handle(cmd_, now_ns);
  }
}

void P3dxEmulator::clear_motion() {
  target_v_ = target_w_ = target_vl_ = target_vr_ = 0.0;
  trans_pos_ = rot_pos_ = false;
}

void P3dxEmulator::close_session() {
  link_ = Link::kIdle;
  motors_enabled_ = false;
  clear_motion();
  v_ = w_ = 0.0;
  encoder_stream_ = 0;
  vel2_mode_ = false;
  host_baud_ = params_.host_baud;  // back to the power-up rate
}

void P3dxEmulator::handle(const Command& c, TimeNs now_ns) {
  ++commands_;
  last_packet_ns_ = now_ns;
  watchdog_tripped_ = false;  // any packet revives the controller
  if (link_ != Link::kOpen) {
    switch (c.number) {
      case 0:
        queue(bare(0));
        link_ = Link::kGotSync0;
        return;
      case 1:
        if (link_ == Link::kGotSync0) {
          queue(bare(1));
          link_ = Link::kGotSync1;
        } else if (link_ == Link::kReady) {
          link_ = Link::kOpen;  // OPEN, with or without argument
          motors_enabled_ = false;
          clear_motion();       // a new session starts at rest (docs/interop.md)
          sonar_on_ = params_.sonar_enabled_at_open;
          next_sip_ns_ = now_ns_;
        } else {
          link_ = Link::kIdle;  // out of sequence: ARCOS restarts at SYNC0
        }
        return;
      case 2:
        if (link_ == Link::kGotSync1) {
          queue(PacketWriter(2).cstr(params_.name).cstr("Pioneer").cstr(params_.subclass).finish());
          link_ = Link::kReady;
        } else {
          link_ = Link::kIdle;  // CLOSE before OPEN, or SYNC2 out of sequence
        }
        return;
      default:
        return;  // nothing else is served before OPEN
    }
  }
  const int v = c.value;
  switch (c.number) {
    case 0: break;  // PULSE
    case 1: break;  // OPEN again
    case 2: close_session(); break;
    case 4:
      motors_enabled_ = v != 0;
      if (!motors_enabled_) {
        v_ = w_ = 0.0;
        clear_motion();
      }
      break;
    case 5:
      if (v > 0) params_.accel_mmps2 = v;
      if (v < 0) params_.decel_mmps2 = -v;
      break;
    case 6: params_.max_vel_mmps = std::min<double>(std::abs(v), params_.top_vel_mmps); break;
    case 7:
      odo_x_mm_ = odo_y_mm_ = odo_th_rad_ = 0.0;
      rot_pos_ = false;  // a heading goal in the old frame means nothing now
      break;
    case 8:   // MOVE mm: drive that far along the path, at SETV speed with SETA ramps
    case 12:  // HEAD deg: turn to that heading of the controller's frame, the shorter way
    case 13:  // DHEAD deg: turn by that much from the current heading
      if (vel2_mode_) {  // leaving wheel-speed mode: the other axis holds still
        vel2_mode_ = false;
        target_v_ = target_w_ = 0.0;
      }
      estop_ = false;
      if (c.number == 8) {
        trans_pos_ = true;
        trans_goal_mm_ = 0.5 * (enc_left_mm_ + enc_right_mm_) + v;
      } else {
        rot_pos_ = true;
        rot_goal_rad_ = odo_th_rad_ + (c.number == 12 ? core::wrap_angle(v * kDegToRad - odo_th_rad_) : v * kDegToRad);
      }
      break;
    case 9:
    case 21: target_w_ = v; rot_pos_ = false; vel2_mode_ = false; estop_ = false; break;
    case 10: params_.max_rotvel_dps = std::min<double>(std::abs(v), params_.top_rotvel_dps); break;
    case 11: target_v_ = v; trans_pos_ = false; vel2_mode_ = false; estop_ = false; break;
    case 18: queue_config(); break;
    case 19:
      encoder_stream_ = v == 1 ? 1 : 0;
      if (v == 2) queue_encoder();
      break;
    case 23:
      if (v > 0) params_.rot_accel_dps2 = v;
      if (v < 0) params_.rot_decel_dps2 = -v;
      break;
    case 28: sonar_on_ = v != 0; break;
    case 29: clear_motion(); break;
    case 32: {
      const auto bits = static_cast<std::uint16_t>(v);
      target_vr_ = static_cast<std::int8_t>(bits & 0xFF) * 20.0;
      target_vl_ = static_cast<std::int8_t>(bits >> 8) * 20.0;
      vel2_mode_ = true;
      trans_pos_ = rot_pos_ = false;
      estop_ = false;
      break;
    }
    case 55:
    case 57:
      estop_ = true;
      clear_motion();
      break;
    case 50: {
      static constexpr int kRates[] = {9600, 19200, 38400, 57600, 115200};
      if (v >= 0 && v <= 4 && host_baud_ != 0) host_baud_ = kRates[v];
      break;
    }
    default: break;  // BUMPSTALL, SONARCYCLE...: accepted, no effect here
  }
}

void P3dxEmulator::step(TimeNs now_ns) {
  std::lock_guard lock(mu_);
  if (!time_started_) {
    time_started_ = true;
    now_ns_ = now_ns;
    last_packet_ns_ = now_ns;
    next_sip_ns_ = now_ns;
  }
  while (now_ns_ < now_ns) {
    const TimeNs h = std::min(params_.physics_step_ns, now_ns - now_ns_);
    if (motors_enabled_ && !watchdog_tripped_ && now_ns_ - last_packet_ns_ > params_.watchdog_ns) {
      watchdog_tripped_ = true;
      // Unless told to follow the manual, the stop forgets what was commanded: the next packet,
      // often a new client's SYNC0, revives the controller but not the motion (docs/interop.md).
      if (!params_.watchdog_revives_last_speed) clear_motion();
    }
    integrate(static_cast<double>(h) * 1e-9);
    now_ns_ += h;
    if (link_ == Link::kOpen && now_ns_ >= next_sip_ns_) {
      queue_sip();
      if (encoder_stream_ == 1) queue_encoder();
      next_sip_ns_ += params_.sip_period_ns;
      if (next_sip_ns_ <= now_ns_) next_sip_ns_ = now_ns_ + params_.sip_period_ns;
    }
  }
}

void P3dxEmulator::integrate(double dt) {
  const double base_mm = params_.wheelbase_m * 1000.0;
  double tv = target_v_, tw = target_w_;
  if (vel2_mode_) {
    tv = 0.5 * (target_vl_ + target_vr_);
    tw = (target_vr_ - target_vl_) / base_mm / kDegToRad;
  }
  // Position moves: the speed from which the decel still stops at the goal, within the max.
  auto to_goal = [](double rem, double vmax, double decel) {
    return std::copysign(std::min(vmax, std::sqrt(2.0 * decel * std::abs(rem))), rem);
  };
  const double rem_mm = trans_goal_mm_ - 0.5 * (enc_left_mm_ + enc_right_mm_);
  const double rem_deg = (rot_goal_rad_ - odo_th_rad_) / kDegToRad;
  if (trans_pos_) tv = to_goal(rem_mm, params_.max_vel_mmps, params_.decel_mmps2);
  if (rot_pos_) tw = to_goal(rem_deg, params_.max_rotvel_dps, params_.rot_decel_dps2);
  tv = std::clamp(tv, -params_.max_vel_mmps, params_.max_vel_mmps);
  tw = std::clamp(tw, -params_.max_rotvel_dps, params_.max_rotvel_dps);
  const bool forced_stop = watchdog_tripped_ || estop_;
  if (!motors_enabled_) {
    v_ = w_ = 0.0;
    tv = tw = 0.0;
  } else if (forced_stop) {
    tv = tw = 0.0;
  }
  const double decel = forced_stop ? params_.stop_decel_mmps2 : params_.decel_mmps2;
  const double rdecel = forced_stop ? params_.stop_rot_decel_dps2 : params_.rot_decel_dps2;
  v_ = ramp(v_, tv, params_.accel_mmps2, decel, dt);
  w_ = ramp(w_, tw, params_.rot_accel_dps2, rdecel, dt);
  if (motors_enabled_ && !forced_stop) {
    // Land on the goal: the last step covers exactly what remains, then the axis holds still.
    auto land = [dt](double& vel, double rem) {
      if (std::abs(rem) < 1e-9) vel = 0.0;
      else if (vel * rem > 0.0 && std::abs(vel) * dt > std::abs(rem)) vel = rem / dt;
    };
    if (trans_pos_) land(v_, rem_mm);
    if (rot_pos_) land(w_, rem_deg);
  }

  // Encoder travel per wheel (what the controller measures), in mm.
  const double w_rad = w_ * kDegToRad;
  const double dl = (v_ - 0.5 * w_rad * base_mm) * dt;
  const double dr = (v_ + 0.5 * w_rad * base_mm) * dt;
  // True travel: systematic and random error.
  auto noisy = [&](double d_mm, double err) {
    double t = d_mm * (1.0 + err);
    if (params_.noise_m_per_sqrt_m > 0.0 && d_mm != 0.0) {
      t += 1000.0 * params_.noise_m_per_sqrt_m * std::sqrt(std::abs(d_mm) * 1e-3) * gauss_(rng_);
    }
    return t;
  };
  const double dl_t = noisy(dl, params_.left_wheel_error);
  const double dr_t = noisy(dr, params_.right_wheel_error);
  const double base_true_mm = base_mm * (1.0 + params_.wheelbase_error);
  const double ds_t = 0.5 * (dl_t + dr_t) * 1e-3;
  double dth_t = (dr_t - dl_t) / base_true_mm;
  if (params_.noise_rad_per_sqrt_rad > 0.0 && dth_t != 0.0) {
    dth_t += params_.noise_rad_per_sqrt_rad * std::sqrt(std::abs(dth_t)) * gauss_(rng_);
  }
  core::Pose2 cand = truth_;
  const double mid = truth_.th_rad + 0.5 * dth_t;
  cand.x_m += ds_t * std::cos(mid);
  cand.y_m += ds_t * std::sin(mid);
  cand.th_rad = core::wrap_angle(truth_.th_rad + dth_t);

  const double r = params_.robot_radius_m;
  const bool moving = dl != 0.0 || dr != 0.0;
  bool blocked = false;
  if (moving && ds_t != 0.0 && world_.disk_collides(cand.translation(), r)) blocked = true;
  if (!blocked && moving) {
    truth_ = cand;
    enc_left_mm_ += dl;
    enc_right_mm_ += dr;
    const double ds_o = 0.5 * (dl + dr);
    const double dth_o = (dr - dl) / base_mm;
    const double mid_o = odo_th_rad_ + 0.5 * dth_o;
    odo_x_mm_ += ds_o * std::cos(mid_o);
    odo_y_mm_ += ds_o * std::sin(mid_o);
    odo_th_rad_ += dth_o;  // unwrapped; the counter wraps when sent
  }
  stalled_ = blocked;
  // Bumpers: in contact when a 1 cm nudge along the heading (or against it) would touch a wall.
  const double c = std::cos(truth_.th_rad), s = std::sin(truth_.th_rad);
  const core::Vec2 p = truth_.translation();
  bumped_front_ = world_.disk_collides(p + 0.01 * core::Vec2(c, s), r);
  bumped_rear_ = world_.disk_collides(p - 0.01 * core::Vec2(c, s), r);
  if (blocked) {
    // The motors push into the wall: the firmware stalls them (the wheels do not turn).
    v_ = 0.0;
    w_ = 0.0;
  }
}

double P3dxEmulator::sonar_range_mm(int i) const {
  const SonarMount& m = hil::kSonars[i];
  const core::Vec2 origin = truth_.transform({m.x_mm * 1e-3, m.y_mm * 1e-3});
  const double ang = truth_.th_rad + m.th_deg * kDegToRad;
  const auto hit = world_.ray_cast(origin, ang, params_.sonar_max_range_m);
  return hit ? hit->range_m * 1000.0 : params_.sonar_max_range_m * 1000.0;
}

void P3dxEmulator::queue_sip() {
  const double w_rad = w_ * kDegToRad;
  const double base_mm = params_.wheelbase_m * 1000.0;
  const double lvel = stalled_ ? 0.0 : v_ - 0.5 * w_rad * base_mm;
  const double rvel = stalled_ ? 0.0 : v_ + 0.5 * w_rad * base_mm;
  const bool moving = v_ != 0.0 || w_ != 0.0;
  const auto xpos = static_cast<std::uint16_t>(std::llround(odo_x_mm_ / params_.dist_conv) & 0x7FFF);
  const auto ypos = static_cast<std::uint16_t>(std::llround(odo_y_mm_ / params_.dist_conv) & 0x7FFF);
  const long long th_counts = std::llround(odo_th_rad_ / params_.angle_conv_rad);
  const auto thpos = static_cast<std::int16_t>(((th_counts % 4096) + 4096) % 4096);
  std::uint16_t stall_bumpers = 0;
  if (stalled_) stall_bumpers |= 0x0101;
  if (bumped_front_) stall_bumpers |= 0x3E00;  // five front bumper segments
  if (bumped_rear_) stall_bumpers |= 0x003E;
  std::uint16_t flags = 0;
  if (motors_enabled_) flags |= 0x0001;
  if (sonar_on_) flags |= 0x001E;
  if (estop_) flags |= 0x0040;  // E_stall engaged
  const auto dv = static_cast<std::uint8_t>(std::lround(params_.battery_v * 10.0));
  PacketWriter w(moving ? 0x33 : 0x32);
  w.u16(xpos).u16(ypos).s16(thpos)
      .s16(static_cast<std::int16_t>(std::lround(lvel / params_.vel_conv)))
      .s16(static_cast<std::int16_t>(std::lround(rvel / params_.vel_conv)))
      .u8(dv).u16(stall_bumpers).s16(thpos).u16(flags).u8(0);
  if (sonar_on_) {
    w.u8(16);
    for (int i = 0; i < 16; ++i) {
      w.u8(static_cast<std::uint8_t>(i)).u16(static_cast<std::uint16_t>(std::lround(sonar_range_mm(i))));
    }
  } else {
    w.u8(0);
  }
  // GRIP, ANPORT, ANALOG, DIGIN, DIGOUT, BATTERYX10, CHARGESTATE, ROTVEL, FAULTFLAGS, LATVEL,
  // TEMPERATURE (-127: none), STATE-OF-CHARGE.
  w.u8(0).u8(0).u8(0).u8(0xFF).u8(0xFF).u16(dv).u8(0)
      .s16(static_cast<std::int16_t>(std::lround(w_ * 10.0))).u16(0).s16(0).u8(0x81).u8(0);
  queue(w.finish());
  ++sips_sent_;
}

void P3dxEmulator::queue_config() {
  PacketWriter w(0x20);
  w.cstr("Pioneer").cstr(params_.subclass).cstr(params_.serial).u8(0)
      .s16(static_cast<std::int16_t>(params_.top_rotvel_dps))
      .s16(static_cast<std::int16_t>(params_.top_vel_mmps)).s16(300).s16(1000).s16(1023)
      .cstr(params_.name)
      .u8(static_cast<std::uint8_t>(params_.sip_period_ns / 1'000'000)).u8(0).u8(0)
      .u16(0).u16(1).u8(1).u16(110).u16(16570)
      .u16(static_cast<std::uint16_t>(params_.watchdog_ns / 1'000'000)).u8(0)
      .u16(0).u16(0).u16(300).u16(100)
      .u16(static_cast<std::uint16_t>(params_.max_rotvel_dps))
      .u16(static_cast<std::uint16_t>(params_.max_vel_mmps))
      .u16(static_cast<std::uint16_t>(params_.rot_accel_dps2))
      .u16(static_cast<std::uint16_t>(params_.rot_decel_dps2)).u16(40).u16(20).u16(0)
      .u16(static_cast<std::uint16_t>(params_.accel_mmps2))
      .u16(static_cast<std::uint16_t>(params_.decel_mmps2)).u16(30).u16(10).u16(0)
      .u8(5).u8(5).u8(0).u8(40).u8(0);
  if (params_.config_later_fields) {
    // Then, in the order of ARIA's reader (docs/interop.md): no gyro, drift factor 0, aux2/aux3
    // baud 0, ticks/mm and shutdown voltage not known (0), the firmware, gyro CW/CCW 0,
    // kinematics delay 0, no lateral axis (5 x 0), charge threshold 0, PDB port 0, gyro rate
    // limit 0, no high-temperature shutdown (-128), power bits 0, battery type 0, state of
    // charge low/shutdown 0, no bootloader version, config flags 0, gyro firmware 0.
    w.u8(0).s16(0).u8(0).u8(0).u16(0).u16(0).cstr("splam-p3dx-sim")
        .u16(0).u16(0).u8(0).u16(0).u16(0).u16(0).u16(0).u16(0).u16(0).u8(0).u16(0)
        .u8(0x80).u16(0).u8(0).u16(0).u16(0).cstr("").u32(0).s16(0);
  }
  queue(w.finish());
}

void P3dxEmulator::queue_encoder() {
  PacketWriter w(0x90);
  w.u32(static_cast<std::uint32_t>(static_cast<std::int32_t>(std::llround(enc_left_mm_))))
      .u32(static_cast<std::uint32_t>(static_cast<std::int32_t>(std::llround(enc_right_mm_))));
  queue(w.finish());
}

}  // namespace splam::hil::p3dx
