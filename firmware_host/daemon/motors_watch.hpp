#pragma once
// The robot's own motors button, as the SIPs tell it: the motors going off while they were on,
// within one ARCOS session (a new session, after a reconnect, starts with them off until its
// ENABLE acts), and said by kOffSips SIPs in a row. One SIP is not enough: two bit errors of the
// same bit, in bytes of the same parity, cancel in its 16-bit checksum, and a corrupted SIP said
// "motors off" once in a 5 000 s exploration at 1 error in 1 000 bytes. Pure; one call a SIP.
#include <cstdint>

namespace splam::host::daemon {

class MotorsButtonWatch {
 public:
  static constexpr int kOffSips = 3;  // 300 ms at a SIP every 100 ms

  /// One SIP: its session (handshakes completed) and motors flag. True once, on the press.
  bool on_sip(std::uint32_t session, bool motors_enabled) {
    if (session != session_) {
      session_ = session;
      was_on_ = false;
      off_ = 0;
    }
    if (motors_enabled) {
      was_on_ = true;
      off_ = 0;
      return false;
    }
    if (!was_on_ || ++off_ < kOffSips) return false;
    was_on_ = false;
    return true;
  }

 private:
  std::uint32_t session_ = 0;
  bool was_on_ = false;
  int off_ = 0;
};

}  // namespace splam::host::daemon
