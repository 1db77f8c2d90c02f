#pragma once
// [rt] of the config: memory locking and the scheduling of each daemon thread.
#include "rt/rt_setup.hpp"

namespace splam::rt {

struct RtConfig {
  bool lock_memory = true;        // mlockall(MCL_CURRENT|MCL_FUTURE) at start
  int prefault_stack_kib = 256;   // stack touched per real-time thread before its loop
  // One entry per daemon thread; priority 1..99 = SCHED_FIFO, 0 = normal; cpu -1 = any.
  ThreadRtParams arcos{70, -1};         // P3DX serial link (SIPs in, commands out)
  ThreadRtParams scip{70, -1};          // URG-04LX serial link
  ThreadRtParams control{80, -1};       // motion control cycle
  ThreadRtParams localization{60, -1};  // per-scan feature extraction and localization
  ThreadRtParams planner{0, -1};        // SRT planning (not real-time)
  ThreadRtParams graph{0, -1};          // the pose graph's solves (not real-time)
  ThreadRtParams logger{0, -1};         // drains the log ring into spdlog
  ThreadRtParams supervisor{0, -1};     // health, deadlines, watchdog, status
  ThreadRtParams io{0, -1};             // outputs, recorder, control socket (file I/O: not real-time)
};

}  // namespace splam::rt
