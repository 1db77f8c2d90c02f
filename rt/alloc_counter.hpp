#pragma once
// Counts heap allocations, so that tests and the daemon can show "no allocation on this path".
// The counting itself lives in the replaced global operator new (rt/alloc_hook.cpp, linked into
// every test binary and executable); without it the counters stay at zero and
// alloc_hook_installed() says so.
#include <cstdint>

namespace splam::rt {

/// Allocations made by the calling thread since it started.
std::uint64_t thread_allocations();
/// Allocations made by all threads.
std::uint64_t total_allocations();
bool alloc_hook_installed();

/// Counts the calling thread's allocations between construction and count().
class AllocationScope {
 public:
  AllocationScope() : start_(thread_allocations()) {}
  std::uint64_t count() const { return thread_allocations() - start_; }

 private:
  std::uint64_t start_;
};

namespace detail {
void note_allocation();
void mark_hook_installed();
}  // namespace detail

}  // namespace splam::rt
