#pragma once
// The daemon's P3DX base driver over ARCOS, in the ros2_control lifecycle style:
// configure(params) -> activate(now) -> step(now) every cycle (read + safety + write) ->
// deactivate(now). Time always comes in as an argument, so every timeout (handshake, command
// timeout, keep-alive, link loss, reconnect) is tested deterministically on a simulated clock.
// Nothing in step() throws; problems are small enums, events and counters.
//
// Safety, as the protocol page's user reports demand (ARCOS.md §2.4):
//  - a velocity command older than cmd_timeout_ms is replaced by a stop (a dead planner can never
//    leave the robot running); a PULSE or the current command goes out at least every
//    pulse_period_ms, only while step() is being called, so the robot's own 2 s watchdog fires
//    when the daemon dies;
//  - a bumper hit or a wheel stall stops the robot at once and is reported; while a bumper is
//    pressed only motion away from it is allowed, after a stall a fresh command is needed;
//  - no SIP for link_loss_ms (or the port vanishing) is a link loss: reported, then reconnect
//    attempts every reconnect_period_ms with a fresh handshake; odometry continues from the last
//    pose (the counters of the new session may have been reset) and the gap is reported.
#include <array>
#include <cstdint>
#include <optional>
#include <span>
#include <string>
#include <string_view>
#include <utility>

#include "core/geometry/pose2.hpp"
#include "drivers/arcos/arcos_codec.hpp"
#include "drivers/arcos/arcos_params.hpp"
#include "rt/time_domain.hpp"
#include "drivers/serial/serial_port.hpp"

namespace splam::drivers::arcos {

using TimeNs = std::int64_t;

/// Conversion factors of one robot subclass (ARCOS.md §1.7).
struct ConvFactors {
  double dist_conv_mm = 1.0;        // mm per XPOS/YPOS count
  double angle_conv_rad = 0.001534; // rad per THPOS count
  double vel_conv_mmps = 1.0;
  double range_conv_mm = 1.0;
  double diff_conv = 0.0056;        // (R - L) / 2 * diff_conv = rad/s
  double vel2_divisor_mmps = 20.0;
};
/// The P3DX family: "p3dx" or "p3dx-sh" for a subclass that is one of them, in any case, with or
/// without accessory suffixes ("p3dx-sh-lms1xx", AMRISim's default P3DX; "p3dx-sh-lms200");
/// nullopt for any other robot ("p3at", "peoplebot", "box").
std::optional<std::string_view> p3dx_family_base(std::string_view subclass);
/// Factors of the subclass's base: "p3dx" (DistConvFactor 0.485) or "p3dx-sh" (1.0); false for
/// a robot that is not a P3DX.
bool factors_for_subclass(std::string_view subclass, ConvFactors& out);

enum class ClientState : std::uint8_t { kUnconfigured, kInactive, kConnecting, kActive, kLinkLost };
const char* to_string(ClientState s);

enum class ArcosStatus : std::uint8_t {
  kOk, kBadState, kBadParams, kPortError, kUnknownSubclass, kWriteFailed, kLinkLost
};
const char* to_string(ArcosStatus s);

/// Events since the last take_events(), as bits.
enum ArcosEvent : std::uint32_t {
  kEventConnected = 1u << 0,
  kEventLinkLost = 1u << 1,
  kEventReconnected = 1u << 2,
  kEventBumper = 1u << 3,
  kEventStall = 1u << 4,
  kEventCmdTimeout = 1u << 5,
  kEventEStop = 1u << 6,
  kEventOdomGap = 1u << 7,          // a new session whose counters started again: motion during the outage is lost
  kEventHandshakeRestart = 1u << 8,
  kEventUnknownSubclass = 1u << 9,
};

/// What the robot reported in its latest SIP, converted to SI units.
struct RobotState {
  TimeNs stamp_ns = 0;              // host receive time of this SIP
  std::uint64_t sip_count = 0;
  std::uint32_t session = 0;        // handshakes completed
  core::Pose2 odom;                 // T_odom_base, continuous over wraps and reconnects
  double v_mps = 0.0, w_radps = 0.0;
  double left_mps = 0.0, right_mps = 0.0;
  bool motors_enabled = false, estop_pressed = false;
  bool left_stall = false, right_stall = false;
  std::uint8_t front_bumpers = 0, rear_bumpers = 0;
  double battery_v = 0.0;
  std::uint8_t sonar_count = 0;     // sonars reported in this SIP
  std::array<double, kMaxSonars> sonar_range_m{};  // by sonar number, latest reading
  std::uint16_t flags = 0;
  std::uint16_t wire_bytes = 0;     // the SIP's size on the wire (its transmission time: 10 bits a byte)
};

struct ClientStats {
  std::uint64_t sips = 0, bad_checksums = 0, junk_bytes = 0;
  std::uint64_t implausible_sips = 0;  // good checksum, but a step the robot cannot have driven: dropped
  std::uint64_t bytes_tx = 0, frames_tx = 0, pulses_tx = 0, commands_tx = 0;
  std::uint64_t handshake_restarts = 0, link_losses = 0, reconnects = 0, port_open_failures = 0;
  std::uint64_t enable_retries = 0;  // ENABLE sent again: the session's SIPs still showed the motors off
  TimeNs last_sip_ns = 0;
  TimeNs link_lost_at_ns = 0;       // when loss was declared
  TimeNs reconnected_at_ns = 0;     // when the first SIP of the new session came
};

class ArcosClient {
 public:
  ArcosClient() = default;
  ~ArcosClient();
  ArcosClient(const ArcosClient&) = delete;
  ArcosClient& operator=(const ArcosClient&) = delete;

  /// Validates and stores the parameters (kBadParams + message on error).
  ArcosStatus configure(const ArcosParams& params, std::string* error);
  /// Opens the port and starts the handshake; step() completes it (state kConnecting -> kActive).
  /// A port that cannot be opened yet is retried by step() (kPortError tells the caller why).
  ArcosStatus activate(TimeNs now_ns, std::string* error = nullptr);
  /// One cycle: read and decode what arrived, safety checks, then send what is due. [rt] once
  /// active (no allocation while active; the handshake allocates the identity strings).
  void step(TimeNs now_ns);
  /// Stop, motors off, CLOSE, port closed. Back to kInactive.
  ArcosStatus deactivate(TimeNs now_ns);

  /// The wanted velocity, clamped to the configured limits and stamped now. [rt]
  void set_velocity(double v_mps, double w_radps, TimeNs now_ns);

  ClientState state() const { return state_; }
  const RobotState& robot() const { return robot_; }
  const ClientStats& stats() const { return stats_; }
  const ArcosParams& params() const { return params_; }
  const ConvFactors& factors() const { return factors_; }
  const SyncReply& identity() const { return identity_; }
  const std::optional<ConfigPacket>& config_packet() const { return config_; }
  /// Why the client gave up (kEventUnknownSubclass: the robot's name, class and subclass), or "".
  const std::string& last_error() const { return last_error_; }
  /// The command actually sent last (after clamping, timeout and safety), SI units.
  double sent_v_mps() const { return sent_v_mps_; }
  double sent_w_radps() const { return sent_w_radps_; }
  /// Events since the last call, cleared.
  std::uint32_t take_events() { return std::exchange(events_, 0u); }
  /// The line speed in use now (0 over TCP: no transmission time).
  int baud() const { return port_.network() ? 0 : port_.baud(); }
  /// The port's waits go through `domain` (nullptr: real time); `tap` sees every byte (recorder).
  void attach_io(rt::TimeDomain* domain, drivers::IoTap* tap) { port_.attach(domain, tap); }
  /// The port's fd (tests wait on it), -1 when closed.
  int port_fd() const { return port_.fd(); }

 private:
  enum class Hs : std::uint8_t { kSync, kOpening };

  void start_handshake(TimeNs now_ns);
  void try_open_port(TimeNs now_ns);
  void step_handshake(TimeNs now_ns);
  void begin_settle(TimeNs now_ns);
  void on_handshake_packet(const Packet& p, TimeNs now_ns);
  void read_input(TimeNs now_ns);
  void on_packet(const Packet& p, TimeNs now_ns);
  void on_sip(const Sip& s, TimeNs now_ns);
  void lose_link(TimeNs now_ns);
  void write_output(TimeNs now_ns);
  bool send(const Frame& f);
  bool send_cmd(Cmd c);
  bool send_int(Cmd c, int v);
  bool send_velocity(double v_mps, double w_radps);
  /// The command as the wire carries it (VEL mm/s and RVEL deg/s, or VEL2's packed value).
  std::pair<int, int> wire_velocity(double v_mps, double w_radps) const;
  int baud_candidate(int index) const;

  ArcosParams params_;
  ConvFactors factors_;
  ClientState state_ = ClientState::kUnconfigured;
  SerialPort port_;
  PacketParser parser_;
  Packet packet_;
  Frame frame_;
  std::array<std::uint8_t, 512> rx_buf_{};
  Sip sip_;

  // Handshake.
  Hs hs_ = Hs::kSync;
  int sync_n_ = 0;
  int tries_ = 0;
  TimeNs hs_deadline_ns_ = 0;
  TimeNs hs_settle_until_ns_ = -1;  // >= 0: waiting for the line to go quiet before SYNC0
  static constexpr TimeNs kSettleMs = 150;  // > one SIP period: the stream stops after CLOSE
  TimeNs next_port_try_ns_ = 0;
  bool reconnecting_ = false;
  int baud_index_ = 0;  // autobaud: index into the rates tried
  int pending_baud_ = 0;  // HOSTBAUD sent: switch our side at the next step
  SyncReply identity_;
  std::optional<ConfigPacket> config_;
  std::string last_error_;

  // Odometry: counters unwrapped per session, mapped into a continuous frame by session_offset_.
  bool have_first_sip_ = false;
  // The session's ENABLE is confirmed by its SIPs: on a noisy line the one sent with OPEN can be
  // lost, and the robot would stand with its motors off. In the session's first second a SIP
  // with the motors off has it sent again (every 200 ms); later, motors off is the robot's own
  // button, and stays so.
  TimeNs enable_confirm_until_ns_ = 0, last_enable_tx_ns_ = 0;
  bool have_raw_ = false;  // a SIP's counters seen in an earlier session (continuity across them)
  std::uint16_t last_x_raw_ = 0, last_y_raw_ = 0;
  std::int16_t last_th_raw_ = 0;
  std::int64_t x_counts_ = 0, y_counts_ = 0, th_counts_ = 0;
  core::Pose2 session_offset_;

  // Commands.
  double cmd_v_mps_ = 0.0, cmd_w_radps_ = 0.0;
  TimeNs cmd_stamp_ns_ = 0;
  bool have_cmd_ = false, cmd_timed_out_ = false;
  TimeNs stall_latch_ns_ = -1;  // stall seen at this time; cleared by a newer command
  double sent_v_mps_ = 0.0, sent_w_radps_ = 0.0;
  bool sent_once_ = false;
  TimeNs last_tx_ns_ = 0;
  std::uint8_t prev_front_ = 0, prev_rear_ = 0;
  bool prev_stall_ = false, prev_estop_ = false;

  RobotState robot_;
  ClientStats stats_;
  std::uint32_t events_ = 0;
};

}  // namespace splam::drivers::arcos
