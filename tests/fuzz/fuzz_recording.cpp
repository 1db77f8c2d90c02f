// libFuzzer target: the recording reader of `splamd --replay` (header checks, record framing,
// CRCs, the truncated-versus-corrupt decision and the resync search), record by record to the end.
#include <cstddef>
#include <cstdint>
#include <cstdlib>
#include <string>

#include "firmware_host/record/recording.hpp"
#include "tests/fuzz/memfd_input.hpp"

namespace record = splam::host::record;

extern "C" int LLVMFuzzerTestOneInput(const std::uint8_t* data, std::size_t size) {
  static splam::fuzz::MemfdInput input;
  const std::string& path = input.hold(data, size);
  record::RecordingReader reader;
  std::string error;
  if (!reader.open(path, &error)) return 0;
  record::Record r;
  std::uint64_t records = 0;
  record::RecordingReader::Next how;
  while ((how = reader.next(r)) == record::RecordingReader::Next::kRecord) {
    // Every record holds at least its 19 bytes of framing, so there cannot be more than this.
    if (++records > size / record::kRecordOverheadBytes + 1) std::abort();
    if (r.bytes.size() > record::kMaxPayloadBytes || r.offset >= size) std::abort();
  }
  // The ending is sticky: asking again gives the same answer.
  if (reader.next(r) != how) std::abort();
  if (how != record::RecordingReader::Next::kEnd && reader.problem().empty()) std::abort();
  return 0;
}
