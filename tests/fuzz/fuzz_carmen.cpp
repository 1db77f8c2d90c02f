// libFuzzer target: the CARMEN log reader (FLASER, ROBOTLASER1, ODOM, PARAM lines, timestamps,
// the malformed-line share; plain text or gzip, as the reader tells them by content).
#include <cstddef>
#include <cstdint>
#include <cstdlib>
#include <string>

#include "firmware_host/io/carmen_log.hpp"
#include "tests/fuzz/memfd_input.hpp"

namespace io = splam::host::io;

extern "C" int LLVMFuzzerTestOneInput(const std::uint8_t* data, std::size_t size) {
  static splam::fuzz::MemfdInput input;
  const std::string& path = input.hold(data, size);
  // Both beam conventions and a strict share, chosen by the input, so each path is reachable.
  io::CarmenSettings settings;
  if (size > 0 && (data[size - 1] & 1)) settings.angles = io::BeamAngleConvention::kEvenSpread;
  if (size > 0 && (data[size - 1] & 2)) settings.max_bad_line_share = 1.0;
  io::CarmenReader reader(settings);
  if (!reader.open(path)) return 0;
  io::CarmenRecord r;
  std::uint64_t records = 0;
  while (reader.next(r)) {
    // A record is at least one line, and a line at least one byte of the decompressed stream.
    if (++records > reader.lines()) std::abort();
    if (r.pose_fields_end > r.line_length) std::abort();
    (void)r.ipc_timestamp.view();
  }
  return 0;
}
