#pragma once
// The emulated Hokuyo URG-04LX: a SCIP 2.0 server (booting in SCIP 1.1) with its own framing code,
// deliberately independent of drivers/scip's codec so one misreading of the protocol cannot hide
// on both sides (golden frames from ../shared/protocols/SCIP2.md pin both).
//
// Transport-free and clock-free: bytes in with receive(), time moves with step(now), bytes out
// with take_output(). Scans are ray-cast from the laser's true pose at the time each step is
// measured (600 rpm: 100 ms per scan, 1024 steps per turn), so a moving robot sees motion skew.
// UrgPtyServer (urg_pty_server.hpp) puts it on a pseudo-terminal.
#include <cstdint>
#include <deque>
#include <functional>
#include <random>
#include <string>
#include <string_view>
#include <vector>

#include "core/geometry/pose2.hpp"
#include "rt/clock.hpp"

namespace splam::hil {

class World;
struct RayHit;

struct UrgEmulatorConfig {
  /// Gaussian range noise, standard deviation as a fraction of the range (the paper's 1 %).
  double noise_sd_fraction = 0.01;
  bool noise_enabled = true;
  std::uint64_t seed = 1;
  /// The 24-bit ms timer's value at power-on (set near 2^24 to test the wrap).
  std::uint32_t timer_start_ms = 0;
  /// Sensor clock rate error in parts per million (its ms tick against true time).
  double clock_drift_ppm = 0.0;
  /// Where in its ms tick the timer is at power-on (the motor's phase is not tied to the timer).
  rt::TimeNs timer_phase_ns = 370 * rt::kNsPerUs;
  /// Strings of the real VV reply (FW 3.1.00). FW >= 3.2 enables HS, >= 3.3 enables DB.
  std::string serial = "H0614967";
  std::string firmware = "3.1.00(18/Jan./2007)";
  /// Boots in SCIP 1.1, as the Classic URG-04LX does at every power-up.
  bool boot_in_scip11 = true;
  /// Incidence angle beyond which a beam is an error (code 6) instead of a range.
  double grazing_incidence_rad = 82.0 * 3.14159265358979323846 / 180.0;
  /// The laser in the robot's base frame.
  core::Pose2 T_base_laser{};
  /// Delay from the last step measured to the frame's first byte leaving the sensor.
  rt::TimeNs output_latency_ns = 2 * rt::kNsPerMs;
  /// The status of every command but TM (and SCIP2.0) in time-adjust mode (TM0 without TM2). The
  /// SCIP 2.0 spec only says no other command is accepted; urg_library expects "0E" ("undefined
  /// command 2") and fails to connect at every baud rate on anything else, so 0E is the default;
  /// "0A" is what urg-sim answered before (docs/interop.md).
  std::string time_adjust_refusal = "0E";
};

/// One scan the emulator sent, with what it measured: compare a client's scan with this.
struct UrgTruthScan {
  std::uint64_t scan_index = 0;      // rotation number since power-on
  std::uint32_t timestamp_ms = 0;    // the 24-bit stamp it carried
  rt::TimeNs step0_time_ns = 0;      // true time of step 0
  int start_step = 0, end_step = 0, cluster = 1;
  bool two_char = false;
  std::vector<std::uint32_t> values;  // what went on the wire (mm or error code)
  std::vector<double> true_range_m;   // noise-free range per value, 0 where nothing was hit
};

class UrgEmulator {
 public:
  /// True pose of the robot base in the world at a time.
  using PoseAt = std::function<core::Pose2(rt::TimeNs)>;

  /// world may be null (every beam then has no return); the pose source defaults to the origin.
  UrgEmulator(UrgEmulatorConfig config, const World* world, PoseAt pose_at, rt::TimeNs power_on_ns);

  /// Bytes from the host. Complete lines (LF, CR or CRLF) are executed in order at time now_ns.
  void receive(std::string_view bytes, rt::TimeNs now_ns);
  /// Moves the emulator to now_ns: emits every scan frame due by then.
  void step(rt::TimeNs now_ns);
  /// When something will next be due (for a real-time loop's sleep); INT64_MAX if nothing.
  rt::TimeNs next_due_ns() const;
  /// Bytes to send to the host (and forgets them).
  std::string take_output();

  /// Power cycle: back to SCIP 1.1, laser off, timer restarts from timer_start_ms.
  void power_cycle(rt::TimeNs now_ns);

  // Faults on demand.
  /// Hardware trouble with this status (50..97): the stream ends with it, MD/GD/BM refuse.
  /// cleared_by_reset: an RS clears it (a transient fault), otherwise only clear_hardware_trouble().
  void inject_hardware_trouble(int status, bool cleared_by_reset);
  void clear_hardware_trouble();
  /// A stalled sensor: receives but neither answers nor streams.
  void set_stalled(bool stalled) { stalled_ = stalled; }

  // Observation for tests.
  bool in_scip2() const { return scip2_; }
  bool laser_on() const { return laser_on_; }
  bool streaming() const { return md_.active; }
  std::uint32_t timer_ms(rt::TimeNs t_ns) const;
  /// Scans sent (most recent last, at most truth_capacity()).
  const std::deque<UrgTruthScan>& truth() const { return truth_; }
  static constexpr std::size_t truth_capacity() { return 512; }
  std::uint64_t commands_received() const { return commands_; }
  const UrgEmulatorConfig& config() const { return config_; }

  // The sensor's fixed parameters (PP).
  static constexpr int kStepMax = 768;
  static constexpr int kAmin = 44, kAmax = 725, kAfrt = 384, kAres = 1024;
  static constexpr int kDminMm = 20, kDmaxMm = 5600;
  static constexpr rt::TimeNs kScanPeriodNs = 100 * rt::kNsPerMs;  // 600 rpm

 private:
  struct Stream {
    bool active = false;
    bool two_char = false;
    std::string echo_base;  // "MD" + start end cluster interval (count follows)
    std::string tag;        // with its ';', or empty
    int start = 0, end = 0, cluster = 1, interval = 0;
    int remaining = 0;      // 0 with unlimited = until QT
    bool unlimited = true;
    std::uint64_t next_scan = 0;  // rotation index of the next scan to send
  };
  struct PendingGet {
    std::string echo;
    bool two_char = false;
    int start = 0, end = 0, cluster = 1;
    std::uint64_t scan = 0;
  };

  void execute(std::string_view line, rt::TimeNs now_ns);
  void reply(std::string_view echo, std::string_view status, std::string_view body = {});
  void cmd_scan(std::string_view echo, std::string_view cmd, std::string_view params, rt::TimeNs now_ns);
  void cmd_key_values(std::string_view echo, std::string_view cmd);
  void cmd_tm(std::string_view echo, std::string_view params, rt::TimeNs now_ns);
  void cmd_ss(std::string_view echo, std::string_view params);
  void cmd_cr(std::string_view echo, std::string_view params);
  void cmd_hs(std::string_view echo, std::string_view params);
  void cmd_db(std::string_view echo, std::string_view params);
  void stop_stream();
  bool firmware_at_least(int major, int minor) const;
  static std::string_view body_without_count(std::string_view echo);

  rt::TimeNs scan_start_ns(std::uint64_t k) const { return power_on_ns_ + static_cast<rt::TimeNs>(k) * kScanPeriodNs; }
  rt::TimeNs step_time_ns(std::uint64_t k, int step) const;
  rt::TimeNs frame_due_ns(std::uint64_t k, int end_step) const;
  std::uint64_t first_scan_after(rt::TimeNs t_ns) const;
  /// Measures steps start..end of rotation k; fills the truth record and the wire values.
  UrgTruthScan measure(std::uint64_t k, int start, int end, int cluster, bool two_char);
  std::string frame_body(const UrgTruthScan& s) const;
  bool near_wall_end(const RayHit& hit, const core::Vec2& origin, double angle_rad) const;

  UrgEmulatorConfig config_;
  const World* world_;
  PoseAt pose_at_;
  rt::TimeNs power_on_ns_ = 0;
  rt::TimeNs last_now_ns_ = 0;
  rt::TimeNs timer_zero_ns_ = 0;   // where the timer last read timer_base_ms_
  std::uint32_t timer_base_ms_ = 0;
  std::mt19937_64 rng_;
  std::normal_distribution<double> gauss_{0.0, 1.0};

  std::string in_line_;
  std::string out_;
  bool scip2_ = false;
  bool laser_on_ = false;
  bool tm_adjust_ = false;
  bool stalled_ = false;
  int hw_status_ = 0;  // 0 = healthy
  bool hw_cleared_by_reset_ = true;
  bool hw_reported_ = false;
  int bit_rate_ = 19200;
  int motor_level_ = 0;
  int sensitivity_ = 0;
  Stream md_;
  std::vector<PendingGet> gets_;
  std::deque<UrgTruthScan> truth_;
  std::uint64_t commands_ = 0;
};

/// The SCIP sum char, the emulator's own implementation.
char urg_sum(std::string_view bytes);

}  // namespace splam::hil
