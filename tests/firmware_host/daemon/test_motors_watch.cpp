// The robot's own motors button as the SIPs tell it (firmware_host/daemon/motors_watch.hpp).
#include <catch2/catch.hpp>

#include "firmware_host/daemon/motors_watch.hpp"

using splam::host::daemon::MotorsButtonWatch;

TEST_CASE("motors button: three SIPs with the motors off after they were on are a press, once") {
  MotorsButtonWatch w;
  for (int i = 0; i < 5; ++i) CHECK_FALSE(w.on_sip(1, true));
  CHECK_FALSE(w.on_sip(1, false));
  CHECK_FALSE(w.on_sip(1, false));
  CHECK(w.on_sip(1, false));
  for (int i = 0; i < 10; ++i) CHECK_FALSE(w.on_sip(1, false));  // said once
  CHECK_FALSE(w.on_sip(1, true));  // on again (ctl resume re-enables nothing; the user did)
  CHECK_FALSE(w.on_sip(1, false));
  CHECK_FALSE(w.on_sip(1, false));
  CHECK(w.on_sip(1, false));  // a second press
}

TEST_CASE("motors button: one or two SIPs saying off (errors that cancel in the checksum) are not a press") {
  MotorsButtonWatch w;
  CHECK_FALSE(w.on_sip(1, true));
  for (int k = 0; k < 20; ++k) {
    CHECK_FALSE(w.on_sip(1, false));
    if (k % 2 == 0) CHECK_FALSE(w.on_sip(1, false));
    CHECK_FALSE(w.on_sip(1, true));
  }
}

TEST_CASE("motors button: a new session starts with the motors off, which is not a press") {
  MotorsButtonWatch w;
  for (int i = 0; i < 5; ++i) w.on_sip(1, true);
  // A reconnect: the robot closed the old session and its motors are off until the new ENABLE.
  for (int i = 0; i < 8; ++i) CHECK_FALSE(w.on_sip(2, false));
  CHECK_FALSE(w.on_sip(2, true));
  CHECK_FALSE(w.on_sip(2, false));
  CHECK_FALSE(w.on_sip(2, false));
  CHECK(w.on_sip(2, false));  // within the session, after they were on: a press
}
