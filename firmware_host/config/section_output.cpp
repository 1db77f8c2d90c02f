// [output]: where runs go without --out, and how much of them is kept (firmware_host/io/run_store.hpp).
#include "firmware_host/config/config.hpp"

namespace splam::host {

void read_section(TableReader& t, io::OutputConfig& out) {
  t.get("runs_dir", out.runs_dir);
  int keep = static_cast<int>(out.keep_mib);
  t.get("keep_mib", keep, 0, 1 << 24);
  out.keep_mib = static_cast<std::uint64_t>(keep);
}

}  // namespace splam::host
