#include "rt/alloc_counter.hpp"

#include <atomic>

namespace splam::rt {
namespace {
std::atomic<std::uint64_t> g_total{0};
std::atomic<bool> g_installed{false};
thread_local std::uint64_t t_count = 0;
}  // namespace

std::uint64_t thread_allocations() { return t_count; }
std::uint64_t total_allocations() { return g_total.load(std::memory_order_relaxed); }
bool alloc_hook_installed() { return g_installed.load(std::memory_order_relaxed); }

namespace detail {
void note_allocation() {
  ++t_count;
  g_total.fetch_add(1, std::memory_order_relaxed);
}
void mark_hook_installed() { g_installed.store(true, std::memory_order_relaxed); }
}  // namespace detail

}  // namespace splam::rt
