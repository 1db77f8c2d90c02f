#include <pthread.h>
#include <sched.h>
#include <sys/mman.h>
#include <unistd.h>

#include <catch2/catch.hpp>
#include <cstdlib>
#include <string>

#include "rt/rt_setup.hpp"

using namespace splam::rt;

TEST_CASE("rt setup: forced failure gives one warning and runs unprivileged", "[rt]") {
  RtSetup setup(failing_rt_ops());
  CHECK(setup.privileged());
  CHECK(setup.warning().empty());
  CHECK_FALSE(setup.lock_memory(64 * 1024));
  const std::string first = setup.warning();
  CHECK(first.find("mlockall") != std::string::npos);
  CHECK(first.find("unprivileged") != std::string::npos);
  CHECK_FALSE(setup.apply_to_self({80, 0}, "control"));
  CHECK_FALSE(setup.privileged());
  CHECK(setup.failures() == 3);        // mlockall, priority, affinity
  CHECK(setup.warning() == first);     // still the one warning
  // The calling thread is untouched: still normal scheduling.
  int policy = -1;
  sched_param sp{};
  REQUIRE(pthread_getschedparam(pthread_self(), &policy, &sp) == 0);
  CHECK(policy == SCHED_OTHER);
}

TEST_CASE("rt setup: the warning names the thread that could not get its priority", "[rt]") {
  RtSetup setup(failing_rt_ops());
  CHECK_FALSE(setup.apply_to_self({42, -1}, "scip_io"));
  CHECK(setup.warning().find("scip_io") != std::string::npos);
  CHECK(setup.warning().find("42") != std::string::npos);
  CHECK(setup.failures() == 1);
}

TEST_CASE("rt setup: normal scheduling asks for nothing privileged", "[rt]") {
  RtSetup setup(failing_rt_ops());
  CHECK(setup.apply_to_self({0, -1}, "logger"));
  CHECK(setup.privileged());
  CHECK(setup.warning().empty());
}

TEST_CASE("rt setup: SPLAM_RT_FORCE_UNPRIVILEGED selects the failing calls", "[rt]") {
  ::setenv("SPLAM_RT_FORCE_UNPRIVILEGED", "1", 1);
  CHECK(&rt_ops_from_env() == &failing_rt_ops());
  RtSetup setup;  // default: from the environment
  CHECK_FALSE(setup.lock_memory(0));
  ::unsetenv("SPLAM_RT_FORCE_UNPRIVILEGED");
  CHECK(&rt_ops_from_env() == &system_rt_ops());
}

TEST_CASE("rt setup: with privileges SCHED_FIFO is really applied", "[rt]") {
  if (::geteuid() != 0) {
    WARN("not root: the privileged path is not exercised here");
    return;
  }
  RtSetup setup(system_rt_ops());
  pthread_t self = pthread_self();
  const bool ok = setup.apply(self, {10, -1}, "test");
  if (!ok) {
    // Root in a container without CAP_SYS_NICE: the fallback must still be a single warning.
    CHECK(setup.warning().find("unprivileged") != std::string::npos);
    return;
  }
  int policy = -1;
  sched_param sp{};
  REQUIRE(pthread_getschedparam(self, &policy, &sp) == 0);
  CHECK(policy == SCHED_FIFO);
  CHECK(sp.sched_priority == 10);
  sp.sched_priority = 0;
  REQUIRE(pthread_setschedparam(self, SCHED_OTHER, &sp) == 0);
  CHECK(setup.privileged());
#if !defined(SPLAM_SANITIZED)
  // mlockall for real (sanitizers intercept it), then give the memory back.
  if (setup.lock_memory(64 * 1024)) ::munlockall();
#endif
}

TEST_CASE("rt setup: prefault_stack touches deep stacks without crashing", "[rt]") {
  prefault_stack(0);
  prefault_stack(512 * 1024);
  SUCCEED("512 KiB of stack touched");
}
