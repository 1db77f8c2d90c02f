// libFuzzer target: the SCIP 2.0 reply parser (streaming and one block at once), the echo
// parser and the scan value decoder. The first byte picks the chunk size of the stream.
#include <algorithm>
#include <cstddef>
#include <cstdint>
#include <cstdlib>
#include <span>
#include <string_view>
#include <vector>

#include "drivers/scip/scip_codec.hpp"

namespace scip = splam::drivers::scip;

namespace {

void use_reply(const scip::Reply& r) {
  for (std::size_t i = 0; i < r.line_count; ++i)
    if (r.lines[i].size() > scip::kMaxReplyBytes) std::abort();
  (void)r.value("SERI");
  (void)scip::classify_status(r.echo.command, r.status);
  if (scip::is_scan_command(r.echo.command) && r.echo.has_scan_params) {
    // value_count() is bounded by the 4-digit steps of a well-formed echo.
    std::vector<std::uint32_t> values(r.echo.scan.value_count());
    const std::size_t n = scip::decode_scan_values(r, values);
    if (n > values.size()) std::abort();
  }
}

}  // namespace

extern "C" int LLVMFuzzerTestOneInput(const std::uint8_t* data, std::size_t size) {
  if (size == 0) return 0;
  const std::size_t chunk = 1 + data[0] % 128;
  const std::string_view text(reinterpret_cast<const char*>(data + 1), size - 1);

  // The whole input as one reply block.
  scip::Reply block;
  if (scip::parse_reply(text, &block) == scip::ReplyError::kOk) use_reply(block);
  scip::Echo echo;
  (void)scip::parse_echo(text.substr(0, text.find('\n')), &echo);
  std::uint32_t v = 0;
  (void)scip::decode_chars(text.substr(0, 4), &v);

  // The same bytes as a stream in chunks.
  scip::ReplyParser parser;
  scip::Reply reply;
  std::span<const char> in(text.data(), text.size());
  while (!in.empty()) {
    std::span<const char> piece = in.first(std::min(chunk, in.size()));
    in = in.subspan(piece.size());
    while (true) {
      bool got = false;
      const std::size_t used = parser.push(piece, &reply, &got);
      if (used > piece.size()) std::abort();
      piece = piece.subspan(used);
      if (got) use_reply(reply);
      else if (used == 0) break;
    }
  }
  if (parser.pending_bytes() > scip::kMaxReplyBytes) std::abort();
  return 0;
}
