// [rt]: memory locking and per-thread scheduling.
#include "firmware_host/config/config.hpp"

namespace splam::host {
namespace {

void read_thread(TableReader& threads, std::string_view name, rt::ThreadRtParams& out) {
  TableReader t = threads.sub(name);
  t.get("priority", out.priority, 0, 99);
  t.get("cpu", out.cpu, -1, 1023);
}

}  // namespace

void read_section(TableReader& t, rt::RtConfig& out) {
  t.get("lock_memory", out.lock_memory);
  t.get("prefault_stack_kib", out.prefault_stack_kib, 0, 8192);
  TableReader threads = t.sub("threads");
  read_thread(threads, "arcos", out.arcos);
  read_thread(threads, "control", out.control);
  read_thread(threads, "localization", out.localization);
  read_thread(threads, "logger", out.logger);
  read_thread(threads, "planner", out.planner);
  read_thread(threads, "graph", out.graph);
  read_thread(threads, "scip", out.scip);
  read_thread(threads, "io", out.io);
  read_thread(threads, "supervisor", out.supervisor);
}

}  // namespace splam::host
