// libFuzzer target: the ARCOS packet parser and the decoders of every server packet it yields.
// The first input byte picks the chunk size, so the same bytes also arrive split at every place a
// serial read could split them (the parser's state must carry a packet across feeds).
#include <cstddef>
#include <cstdint>
#include <cstdlib>
#include <span>

#include "drivers/arcos/arcos_codec.hpp"

namespace arcos = splam::drivers::arcos;

namespace {

// A packet the parser accepted must encode back to a frame that parses to the same packet.
void check_round_trip(const arcos::Packet& p) {
  arcos::Frame f;
  if (arcos::encode_raw(p.type, p.view(), f) != arcos::EncodeStatus::kOk) std::abort();
  arcos::PacketParser again;
  arcos::Packet q;
  bool got = false;
  const std::size_t used = again.feed(f.view(), q, got);
  if (!got || used != f.size || q.type != p.type || q.size != p.size) std::abort();
  for (std::size_t i = 0; i < p.size; ++i)
    if (q.data[i] != p.data[i]) std::abort();
}

void decode_all(const arcos::Packet& p) {
  arcos::Sip sip;
  (void)arcos::decode_sip(p, sip);
  arcos::EncoderPacket enc;
  (void)arcos::decode_encoder(p, enc);
  arcos::ConfigPacket cfg;
  (void)arcos::decode_config(p, cfg);
  arcos::SyncReply sync;
  (void)arcos::decode_sync_reply(p, sync);
}

}  // namespace

extern "C" int LLVMFuzzerTestOneInput(const std::uint8_t* data, std::size_t size) {
  if (size == 0) return 0;
  const std::size_t chunk = 1 + data[0] % 64;
  std::span<const std::uint8_t> in(data + 1, size - 1);
  arcos::PacketParser parser;
  arcos::Packet packet;
  while (!in.empty()) {
    std::span<const std::uint8_t> piece = in.first(std::min(chunk, in.size()));
    while (true) {
      bool got = false;
      const std::size_t used = parser.feed(piece, packet, got);
      if (used > piece.size()) std::abort();
      piece = piece.subspan(used);
      if (got) {
        decode_all(packet);
        check_round_trip(packet);
      } else if (used == 0) {
        break;
      }
    }
    in = in.subspan(std::min(chunk, in.size()));
  }
  if (parser.pending() > arcos::kMaxFrameBytes) std::abort();
  return 0;
}
