#pragma once
// The URG-04LX client: opens the sensor whatever state it was left in, streams MD scans into the
// caller's LaserScan (no heap copy), stamps them in host time, and recovers from hardware trouble,
// stalls and unplugging. Lifecycle after ros2_control: configure -> activate -> read()* ->
// deactivate. Time comes from the Clock passed in; errors are small enums, never exceptions.
//
// Threads: one thread owns a client (the laser driver thread); nothing here is shared.
#include <array>
#include <cstdint>
#include <string>
#include <string_view>

#include "core/scan/laser_scan.hpp"
#include "drivers/scip/scip_codec.hpp"
#include "drivers/scip/urg_config.hpp"
#include "drivers/serial/serial_port.hpp"
#include "rt/clock.hpp"
#include "rt/time_domain.hpp"

namespace splam::drivers::scip {

enum class ClientState : std::uint8_t {
  kUnconfigured, kInactive, kActive, kRecovering, kDisconnected,
};
std::string_view client_state_text(ClientState s);

/// Why the last open or stream failed.
enum class UrgError : std::uint8_t {
  kNone,
  kOpenFailed,        // the device node could not be opened
  kDisconnected,      // the port went away
  kTimeout,           // no reply to a command
  kNotScip2,          // SCIP2.0 refused
  kBadParameters,     // PP unreadable or the configured steps outside what PP allows
  kCommandRefused,    // a command answered with an error status
  kHardwareTrouble,   // status 50..97
  kStalled,           // stream stopped
  kRepeatedErrors,    // too many bad frames in a row
  kWriteFailed,
};
std::string_view urg_error_text(UrgError e);

enum class ReadResult : std::uint8_t {
  kScan,          // *scan filled
  kNoScan,        // nothing complete yet
  kRecovering,    // trouble: stopping, resetting, retrying (see last_error())
  kDisconnected,  // port gone; reconnecting with back-off
  kInactive,      // not activated
};

/// Sensor identity and parameters read at open (VV, PP, II).
struct UrgInfo {
  std::string vendor, product, firmware, protocol, serial;
  std::string model;  // PP MODL
  int dmin_mm = 0, dmax_mm = 0, ares = 0, amin = 0, amax = 0, afrt = 0, scan_rpm = 0;
  std::string status;  // II STAT
};

/// 24-bit sensor ms counter -> monotonic ms; reset() after RS (the counter restarts at 0).
class TimestampUnwrapper {
 public:
  std::int64_t unwrap(std::uint32_t raw_ms);  // [rt]
  void reset() { have_ = false; wraps_ = 0; }
  std::int64_t wraps() const { return wraps_; }

 private:
  bool have_ = false;
  std::uint32_t last_ = 0;
  std::int64_t wraps_ = 0;
};

/// Host time of sensor time: offset from TM round trips at open, then a lower-envelope drift
/// filter on frame arrival times (arrival = stamp + fixed delay + positive jitter).
class SensorClockFilter {
 public:
  /// One TM1 round trip: host send/receive times and the sensor ms in the reply.
  void add_tm_sample(rt::TimeNs host_send_ns, rt::TimeNs host_recv_ns, std::int64_t sensor_ms);
  bool synced() const { return have_offset_; }
  /// [rt] Feeds one frame (sensor stamp of step 0, host arrival time); window and gain from config.
  void add_frame(std::int64_t sensor_ms, rt::TimeNs arrival_ns, int window, double gain);
  /// [rt] Host time of the start of sensor ms tick sensor_ms, plus half a tick.
  rt::TimeNs host_time_ns(std::int64_t sensor_ms) const;
  void reset();
  rt::TimeNs drift_correction_ns() const { return correction_ns_; }
  rt::TimeNs best_rtt_ns() const { return best_rtt_ns_; }

 private:
  bool have_offset_ = false;
  rt::TimeNs offset_ns_ = 0;
  rt::TimeNs best_rtt_ns_ = 0;
  bool have_baseline_ = false;
  rt::TimeNs baseline_ns_ = 0;
  rt::TimeNs correction_ns_ = 0;
  rt::TimeNs window_min_ns_ = 0;
  int window_count_ = 0;
};

struct UrgCounters {
  std::uint64_t scans = 0;
  std::uint64_t bad_frames = 0;        // dropped by the parser or not matching our MD
  std::uint64_t error_statuses = 0;
  std::uint64_t hardware_troubles = 0;  // status 50..97 (each followed by a recovery)
  std::uint64_t recoveries = 0;
  std::uint64_t disconnects = 0;
  std::uint64_t reconnects = 0;
  std::uint64_t open_attempts = 0;
  std::uint64_t time_adjust_exits = 0;  // sensor found in time-adjust mode (TM0 without TM2): TM2 sent
  int last_hardware_status = 0;
};

class UrgClient {
 public:
  explicit UrgClient(const rt::Clock& clock) : clock_(clock) {}

  /// Stores and checks the parameters. Unconfigured -> Inactive.
  ConfigError configure(const UrgConfig& config);
  /// Opens the port and runs the open sequence, then starts MD. On failure the client stays
  /// Inactive and last_error() says why (no retry here: activate() is the caller's decision).
  bool activate();
  /// Stops the stream (QT) and closes the port. Active/Recovering/Disconnected -> Inactive.
  void deactivate();

  /// [rt-ish] Waits up to wait_ms for data; on a complete scan fills *scan (no heap) and returns
  /// kScan. Handles recovery and reconnection with back-off on its own (those steps block for at
  /// most a few reply timeouts).
  ReadResult read(core::LaserScan* scan, int wait_ms);

  /// The port's waits go through `domain` (nullptr: real time); `tap` sees every byte (recorder).
  void attach_io(rt::TimeDomain* domain, drivers::IoTap* tap) {
    port_.attach(domain, tap);
    domain_ = domain;
  }
  ClientState state() const { return state_; }
  UrgError last_error() const { return last_error_; }
  const UrgInfo& info() const { return info_; }
  const UrgCounters& counters() const { return counters_; }
  const core::ScanGeometry& geometry() const { return geometry_; }
  /// The raw 24-bit and unwrapped sensor stamps of the last scan delivered.
  std::uint32_t last_raw_timestamp_ms() const { return last_raw_ms_; }
  std::int64_t last_unwrapped_timestamp_ms() const { return last_unwrapped_ms_; }
  const SensorClockFilter& clock_filter() const { return clock_filter_; }
  const ReplyParser::Counters& parser_counters() const { return parser_.counters(); }

 private:
  bool open_sequence();
  bool send(const Request& r);
  /// Waits for the reply to `c` (other replies are skipped); false on timeout or disconnect.
  bool await_reply(Command c, int timeout_ms, Reply* out);
  bool transact(const Request& r, Command c, Reply* out);
  void drain_stream();
  bool parse_parameters(const Reply& pp);
  bool time_sync();
  void enter_recovery(UrgError why);
  void on_disconnect();
  void try_restart();
  bool fill_scan(const Reply& r, rt::TimeNs arrival_ns, core::LaserScan* scan);
  /// Pulls bytes from the port into the parser until a reply completes or wait_ms passes.
  enum class Pull : std::uint8_t { kReply, kTimeout, kDisconnected };
  Pull pull(int wait_ms, Reply* out, rt::TimeNs* arrival_ns);

  const rt::Clock& clock_;
  rt::TimeDomain* domain_ = nullptr;  // back-off sleeps go through it when set
  UrgConfig config_;
  ClientState state_ = ClientState::kUnconfigured;
  UrgError last_error_ = UrgError::kNone;
  SerialPort port_;
  ReplyParser parser_;
  std::array<char, 512> rx_{};
  std::size_t rx_len_ = 0, rx_pos_ = 0;
  UrgInfo info_;
  core::ScanGeometry geometry_;
  int start_ = 0, end_ = 0;
  Request md_request_;
  std::array<std::uint32_t, core::kMaxBeams> values_{};
  TimestampUnwrapper unwrapper_;
  SensorClockFilter clock_filter_;
  UrgCounters counters_;
  std::uint32_t last_raw_ms_ = 0;
  std::int64_t last_unwrapped_ms_ = 0;
  rt::TimeNs last_frame_ns_ = 0;
  rt::TimeNs retry_at_ns_ = 0;
  int backoff_ms_ = 0;
  int consecutive_errors_ = 0;
  std::uint64_t sequence_ = 0;
};

}  // namespace splam::drivers::scip
