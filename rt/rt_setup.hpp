#pragma once
// Real-time set-up: lock memory (mlockall), prefault the stack, SCHED_FIFO priority and CPU
// affinity per thread. Without the privileges (not root, no CAP_SYS_NICE/CAP_IPC_LOCK, low
// RLIMIT_MEMLOCK/RTPRIO) the daemon runs unprivileged: RtSetup keeps the first failure as ONE
// warning for the caller to log, and later failures only count.
//
// The privileged calls go through RtOps so tests can force the failure even when run as root
// (CI is root), and SPLAM_RT_FORCE_UNPRIVILEGED=1 in the environment does the same for a whole
// executable.
#include <pthread.h>

#include <cstddef>
#include <mutex>
#include <string>

namespace splam::rt {

/// The privileged system calls, replaceable in tests. Each returns 0 or an errno value.
struct RtOps {
  int (*lock_all_memory)() = nullptr;                          // mlockall(MCL_CURRENT|MCL_FUTURE)
  int (*set_fifo_priority)(pthread_t, int priority) = nullptr;  // SCHED_FIFO at priority
  int (*set_cpu_affinity)(pthread_t, int cpu) = nullptr;        // pin to one CPU
};

/// The real calls.
const RtOps& system_rt_ops();
/// Calls that all fail with `error_number` (EPERM by default): "running without privileges".
const RtOps& failing_rt_ops();
/// failing_rt_ops() if SPLAM_RT_FORCE_UNPRIVILEGED=1 is set, else system_rt_ops().
const RtOps& rt_ops_from_env();

/// Scheduling wanted for one thread. priority 0 = normal (SCHED_OTHER); 1..99 = SCHED_FIFO.
/// cpu -1 = any CPU.
struct ThreadRtParams {
  int priority = 0;
  int cpu = -1;
};

/// Touches `bytes` of the calling thread's stack so later page faults do not hit a real-time loop.
void prefault_stack(std::size_t bytes = 256 * 1024);
/// This process's resident memory in KiB (/proc/self/statm), 0 if unknown. Reads a file: not for
/// real-time threads (the supervisor samples it).
std::size_t resident_kib();

class RtSetup {
 public:
  explicit RtSetup(const RtOps& ops = rt_ops_from_env()) : ops_(ops) {}

  /// mlockall(MCL_CURRENT|MCL_FUTURE) then prefaults this thread's stack. False if not permitted.
  bool lock_memory(std::size_t prefault_stack_bytes = 256 * 1024);
  /// Applies params to thread (priority, then affinity). False if any part failed; `name` goes
  /// into the warning. Safe to call from several threads.
  bool apply(pthread_t thread, const ThreadRtParams& params, const char* name);
  /// Applies params to the calling thread.
  bool apply_to_self(const ThreadRtParams& params, const char* name) {
    return apply(pthread_self(), params, name);
  }

  /// True until a privileged call failed.
  bool privileged() const;
  /// The one warning to log ("" if everything worked), e.g. "real-time set-up: mlockall failed
  /// (Operation not permitted); running unprivileged (no memory locking / SCHED_FIFO)".
  std::string warning() const;
  /// Failed privileged calls so far (the warning reports only the first).
  int failures() const;
  const RtOps& ops() const { return ops_; }

 private:
  void note_failure(const std::string& what, int error_number);

  const RtOps& ops_;
  mutable std::mutex mutex_;  // set-up path only, never on a cycle
  std::string warning_;
  int failures_ = 0;
};

}  // namespace splam::rt
