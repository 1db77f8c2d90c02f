// Writes the seed of corpus/recording/: a tiny valid recording (header, a few records of each
// stream, end marker) made by the project's own RecordingWriter, so the seed follows the format
// exactly. Usage: write_recording_seed OUT_FILE
#include <cstdint>
#include <cstdio>
#include <string>
#include <vector>

#include "firmware_host/record/recording.hpp"

namespace record = splam::host::record;

int main(int argc, char** argv) {
  if (argc != 2) {
    std::fprintf(stderr, "usage: %s OUT_FILE\n", argv[0]);
    return 2;
  }
  record::Header h;
  h.seed = 7;
  h.start_ns = 1'000'000'000;
  h.mode = "sim";
  h.config_toml = "[scip]\nbaud = 115200\n";
  h.metadata_json = R"({"world":"corridors"})";
  record::RecordingWriter w;
  std::string error;
  const std::vector<std::uint8_t> sync0 = {0xFA, 0xFB, 0x03, 0x00, 0x00, 0x00};
  const std::string gd = "GD0044072501\n";
  const std::string note = "seed";
  bool ok = w.open(argv[1], h, &error) &&
            w.append(record::kArcosTx, 1'000'100'000, sync0, &error) &&
            w.append(record::kArcosRx, 1'000'200'000, sync0, &error) &&
            w.append(record::kScipTx, 1'000'300'000,
                     {reinterpret_cast<const std::uint8_t*>(gd.data()), gd.size()}, &error) &&
            w.append(record::kNote, 1'000'400'000,
                     {reinterpret_cast<const std::uint8_t*>(note.data()), note.size()}, &error) &&
            w.finish(&error);
  if (!ok) {
    std::fprintf(stderr, "%s\n", error.c_str());
    return 1;
  }
  return 0;
}
