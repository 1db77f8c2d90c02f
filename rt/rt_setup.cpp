#include "rt/rt_setup.hpp"

#include <sched.h>
#include <sys/mman.h>
#include <unistd.h>

#include <cerrno>
#include <cstdio>
#include <cstdlib>
#include <cstring>

namespace splam::rt {
namespace {

int sys_lock_all_memory() { return ::mlockall(MCL_CURRENT | MCL_FUTURE) == 0 ? 0 : errno; }

int sys_set_fifo_priority(pthread_t t, int priority) {
  sched_param sp{};
  sp.sched_priority = priority;
  return ::pthread_setschedparam(t, priority > 0 ? SCHED_FIFO : SCHED_OTHER, &sp);
}

int sys_set_cpu_affinity(pthread_t t, int cpu) {
  cpu_set_t set;
  CPU_ZERO(&set);
  CPU_SET(cpu, &set);
  return ::pthread_setaffinity_np(t, sizeof(set), &set);
}

int fail_lock_all_memory() { return EPERM; }
int fail_set_fifo_priority(pthread_t, int) { return EPERM; }
int fail_set_cpu_affinity(pthread_t, int) { return EPERM; }

}  // namespace

const RtOps& system_rt_ops() {
  static const RtOps ops{&sys_lock_all_memory, &sys_set_fifo_priority, &sys_set_cpu_affinity};
  return ops;
}

const RtOps& failing_rt_ops() {
  static const RtOps ops{&fail_lock_all_memory, &fail_set_fifo_priority, &fail_set_cpu_affinity};
  return ops;
}

const RtOps& rt_ops_from_env() {
  const char* v = std::getenv("SPLAM_RT_FORCE_UNPRIVILEGED");
  return (v && std::strcmp(v, "1") == 0) ? failing_rt_ops() : system_rt_ops();
}

// noinline + volatile: the compiler may neither drop the touches nor fold the array away.
std::size_t resident_kib() {
  std::FILE* f = std::fopen("/proc/self/statm", "r");
  if (f == nullptr) return 0;
  unsigned long size = 0, resident = 0;
  const int n = std::fscanf(f, "%lu %lu", &size, &resident);
  std::fclose(f);
  if (n != 2) return 0;
  return static_cast<std::size_t>(resident) * static_cast<std::size_t>(::sysconf(_SC_PAGESIZE)) / 1024;
}

__attribute__((noinline)) void prefault_stack(std::size_t bytes) {
  constexpr std::size_t kChunk = 16 * 1024;
  if (bytes == 0) return;
  volatile unsigned char chunk[kChunk];
  for (std::size_t i = 0; i < kChunk; i += 4096) chunk[i] = 0;
  if (bytes > kChunk) prefault_stack(bytes - kChunk);
  chunk[0] = chunk[0];
}

bool RtSetup::lock_memory(std::size_t prefault_stack_bytes) {
  const int e = ops_.lock_all_memory ? ops_.lock_all_memory() : ENOSYS;
  prefault_stack(prefault_stack_bytes);  // still useful unlocked: fewer faults in the first cycles
  if (e != 0) {
    note_failure("mlockall", e);
    return false;
  }
  return true;
}

bool RtSetup::apply(pthread_t thread, const ThreadRtParams& params, const char* name) {
  bool ok = true;
  if (params.priority > 0) {
    const int e = ops_.set_fifo_priority ? ops_.set_fifo_priority(thread, params.priority) : ENOSYS;
    if (e != 0) {
      note_failure(std::string("SCHED_FIFO priority ") + std::to_string(params.priority) +
                       " for thread '" + (name ? name : "?") + "'",
                   e);
      ok = false;
    }
  }
  if (params.cpu >= 0) {
    const int e = ops_.set_cpu_affinity ? ops_.set_cpu_affinity(thread, params.cpu) : ENOSYS;
    if (e != 0) {
      note_failure(std::string("CPU affinity ") + std::to_string(params.cpu) + " for thread '" +
                       (name ? name : "?") + "'",
                   e);
      ok = false;
    }
  }
  return ok;
}

bool RtSetup::privileged() const {
  std::lock_guard<std::mutex> lock(mutex_);
  return failures_ == 0;
}

std::string RtSetup::warning() const {
  std::lock_guard<std::mutex> lock(mutex_);
  return warning_;
}

int RtSetup::failures() const {
  std::lock_guard<std::mutex> lock(mutex_);
  return failures_;
}

void RtSetup::note_failure(const std::string& what, int error_number) {
  std::lock_guard<std::mutex> lock(mutex_);
  if (failures_++ == 0)
    warning_ = "real-time set-up: " + what + " failed (" + std::strerror(error_number) +
               "); running unprivileged (no memory locking / SCHED_FIFO guarantees)";
}

}  // namespace splam::rt
