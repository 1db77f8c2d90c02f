#include <signal.h>
#include <sys/resource.h>
#include <unistd.h>
#include <zlib.h>

#include <catch2/catch.hpp>
#include <cerrno>
#include <cstdint>
#include <cstring>
#include <filesystem>
#include <fstream>
#include <iterator>
#include <random>
#include <string>
#include <vector>

#include "firmware_host/record/recording.hpp"

namespace fs = std::filesystem;
using namespace splam::host::record;
using Next = RecordingReader::Next;

namespace {

fs::path temp_file(const std::string& name) {
  const fs::path dir = fs::temp_directory_path() / ("splam_test_recording_" + std::to_string(::getpid()));
  fs::create_directories(dir);
  return dir / name;
}

std::vector<std::uint8_t> file_bytes(const fs::path& p) {
  std::ifstream f(p, std::ios::binary);
  return {std::istreambuf_iterator<char>(f), std::istreambuf_iterator<char>()};
}

void write_bytes(const fs::path& p, const std::vector<std::uint8_t>& b, std::size_t n) {
  std::ofstream f(p, std::ios::binary | std::ios::trunc);
  f.write(reinterpret_cast<const char*>(b.data()), static_cast<std::streamsize>(n));
}
void write_bytes(const fs::path& p, const std::vector<std::uint8_t>& b) { write_bytes(p, b, b.size()); }

Header sample_header() {
  Header h;
  h.seed = 0xDEADBEEFCAFEF00Dull;
  h.start_ns = 1'717'171'717'123'456'789;
  h.mode = "live";
  h.config_toml =
      "# splamd.toml\n[serial]\narcos = \"/dev/ttyUSB0\"\nscip = '/dev/ttyACM0'\n\n[log]\npath = \"C:\\\\x\"\n"
      "note = \"\"\"multi\nline \"quoted\" text\"\"\"\n";
  h.metadata_json = R"({"world":"config/worlds/corridors.json","devices":{"arcos":"/dev/ttyUSB0"},"q":"a\"b"})";
  return h;
}

struct Rec {
  Stream stream;
  std::int64_t t_ns;
  std::vector<std::uint8_t> bytes;
};

std::vector<std::uint8_t> text_bytes(const std::string& s) { return {s.begin(), s.end()}; }

// A small recording for the byte-by-byte tests. Record 3 holds the record magic inside its
// payload, so the resync search meets a false candidate.
std::vector<Rec> small_records() {
  std::vector<std::uint8_t> with_magic = {0x01, 0x9C, 'R', 'e', 'c', 0x02, 0x00, 0x10, 0x9C, 'R'};
  return {
      {kArcosTx, 1000, {0xFA, 0xFB, 0x03, 0x01, 0x00, 0x01}},
      {kArcosRx, 2000, {}},
      {kScipTx, 3000, text_bytes("MD0044072501000\n")},
      {kScipRx, 4000, with_magic},
      {kNote, 5000, text_bytes("graph correction applied at scan 1234")},
      {kArcosRx, 6000, {0x42}},
  };
}

struct Written {
  std::uint64_t header_bytes = 0;
  std::vector<std::uint64_t> offsets;  // of each record, then of the end marker
  std::uint64_t total = 0;
};

Written write_recording(const fs::path& p, const Header& h, const std::vector<Rec>& recs, bool finish = true) {
  Written w;
  RecordingWriter writer;
  std::string err;
  REQUIRE(writer.open(p.string(), h, &err));
  w.header_bytes = writer.bytes_written();
  for (const Rec& r : recs) {
    w.offsets.push_back(writer.bytes_written());
    REQUIRE(writer.append(r.stream, r.t_ns, r.bytes, &err));
  }
  w.offsets.push_back(writer.bytes_written());
  if (finish) {
    REQUIRE(writer.finish(&err));
  } else {
    REQUIRE(writer.flush(&err));
  }
  REQUIRE(writer.records() == recs.size());
  w.total = writer.bytes_written();
  return w;
}

struct Outcome {
  bool opened = false;
  std::string open_error;
  std::vector<Record> records;
  Next ending = Next::kRecord;
  std::string problem;
  std::uint64_t problem_offset = 0;
};

Outcome read_back(const fs::path& p) {
  Outcome o;
  RecordingReader reader;
  o.opened = reader.open(p.string(), &o.open_error);
  if (!o.opened) return o;
  Record r;
  // A bound, so a reader that loops would fail the test rather than hang it.
  for (int i = 0; i < 1'000'000 && (o.ending = reader.next(r)) == Next::kRecord; ++i) o.records.push_back(r);
  o.problem = reader.problem();
  o.problem_offset = reader.problem_offset();
  return o;
}

void require_same(const Record& got, const Rec& want, std::uint64_t index, std::uint64_t offset) {
  REQUIRE(got.stream == want.stream);
  REQUIRE(got.t_ns == want.t_ns);
  REQUIRE(got.bytes == want.bytes);
  REQUIRE(got.index == index);
  REQUIRE(got.offset == offset);
}

void put_u16_at(std::vector<std::uint8_t>& b, std::size_t at, std::uint16_t v) {
  b[at] = static_cast<std::uint8_t>(v);
  b[at + 1] = static_cast<std::uint8_t>(v >> 8);
}

// A record encoded by hand, as docs/recording.md describes it.
std::vector<std::uint8_t> encode_by_hand(std::uint8_t stream, std::int64_t t_ns, const std::vector<std::uint8_t>& payload) {
  std::vector<std::uint8_t> b = {0x9C, 'R', 'e', 'c', stream, 0, 0};
  put_u16_at(b, 5, static_cast<std::uint16_t>(payload.size()));
  for (int i = 0; i < 8; ++i) b.push_back(static_cast<std::uint8_t>(static_cast<std::uint64_t>(t_ns) >> (8 * i)));
  b.insert(b.end(), payload.begin(), payload.end());
  const std::uint32_t crc = crc32_ieee(b);
  for (int i = 0; i < 4; ++i) b.push_back(static_cast<std::uint8_t>(crc >> (8 * i)));
  return b;
}

}  // namespace

TEST_CASE("crc32_ieee gives the IEEE 802.3 check value and agrees with zlib") {
  const std::vector<std::uint8_t> check = text_bytes("123456789");
  REQUIRE(crc32_ieee(check) == 0xCBF43926u);
  REQUIRE(crc32_ieee({}) == 0u);
  std::mt19937_64 rng(7);
  for (int n : {1, 3, 64, 1000, 65554}) {
    std::vector<std::uint8_t> b(static_cast<std::size_t>(n));
    for (auto& x : b) x = static_cast<std::uint8_t>(rng());
    const auto z = static_cast<std::uint32_t>(::crc32(0L, b.data(), static_cast<uInt>(b.size())));
    REQUIRE(crc32_ieee(b) == z);
    const std::size_t half = b.size() / 2;
    const std::span<const std::uint8_t> all(b);
    REQUIRE(crc32_ieee(all.subspan(half), crc32_ieee(all.first(half))) == z);
  }
}

TEST_CASE("round trip: the header and records of every stream, empty and 65535-byte payloads, end kEnd") {
  const fs::path p = temp_file("roundtrip.rec");
  const Header h = sample_header();
  std::mt19937_64 rng(42);
  std::vector<Rec> recs;
  for (int i = 0; i < 600; ++i) {
    Rec r;
    r.stream = static_cast<Stream>(i % 5);
    r.t_ns = (i == 1) ? -5 : h.start_ns + std::int64_t{i} * 12'345'678;
    std::size_t n = 0;
    if (i % 7 == 3) n = 0;
    else if (i == 300) n = kMaxPayloadBytes;
    else if (i == 301) n = kMaxPayloadBytes - 1;
    else n = static_cast<std::size_t>(rng() % 1500);
    r.bytes.resize(n);
    for (auto& x : r.bytes) x = static_cast<std::uint8_t>(rng());
    recs.push_back(std::move(r));
  }
  recs.push_back({kNote, INT64_MAX, text_bytes("graph correction applied at scan 1234")});
  const Written w = write_recording(p, h, recs);
  REQUIRE(fs::file_size(p) == w.total);

  const Outcome o = read_back(p);
  REQUIRE(o.opened);
  REQUIRE(o.ending == Next::kEnd);
  REQUIRE(o.problem.empty());
  REQUIRE(o.records.size() == recs.size());
  for (std::size_t i = 0; i < recs.size(); ++i) require_same(o.records[i], recs[i], i, w.offsets[i]);

  RecordingReader reader;
  std::string err;
  REQUIRE(reader.open(p.string(), &err));
  const Header& g = reader.header();
  CHECK(g.version == kFormatVersion);
  CHECK(g.seed == h.seed);
  CHECK(g.start_ns == h.start_ns);
  CHECK(g.mode == h.mode);
  CHECK(g.config_toml == h.config_toml);
  CHECK(g.metadata_json == h.metadata_json);

  Header h2;
  std::vector<Record> all;
  Next ending = Next::kRecord;
  std::string problem = "unset";
  REQUIRE(read_all(p.string(), h2, all, ending, &problem));
  CHECK(ending == Next::kEnd);
  CHECK(problem.empty());
  CHECK(all.size() == recs.size());
  CHECK(h2.config_toml == h.config_toml);
}

TEST_CASE("an empty recording (no records) round-trips and ends kEnd") {
  const fs::path p = temp_file("empty.rec");
  Header h = sample_header();
  h.mode = "sim";
  h.config_toml.clear();
  h.metadata_json.clear();
  write_recording(p, h, {});
  const Outcome o = read_back(p);
  REQUIRE(o.opened);
  REQUIRE(o.records.empty());
  REQUIRE(o.ending == Next::kEnd);
}

TEST_CASE("every truncation point: the whole records before the cut, then kTruncated at the cut record") {
  const fs::path full = temp_file("trunc_full.rec");
  const fs::path cut = temp_file("trunc_cut.rec");
  const std::vector<Rec> recs = small_records();
  const Written w = write_recording(full, sample_header(), recs);
  const std::vector<std::uint8_t> bytes = file_bytes(full);
  REQUIRE(bytes.size() == w.total);

  for (std::size_t n = w.header_bytes; n < bytes.size(); ++n) {
    INFO("file cut to " << n << " of " << bytes.size() << " bytes");
    write_bytes(cut, bytes, n);
    std::size_t whole = 0;  // records that end at or before the cut
    while (whole < recs.size() && w.offsets[whole + 1] <= n) ++whole;
    const Outcome o = read_back(cut);
    REQUIRE(o.opened);
    REQUIRE(o.ending == Next::kTruncated);
    REQUIRE(o.records.size() == whole);
    for (std::size_t i = 0; i < whole; ++i) require_same(o.records[i], recs[i], i, w.offsets[i]);
    REQUIRE(o.problem_offset == w.offsets[whole]);
    REQUIRE(o.problem.find(cut.string()) == 0);
    REQUIRE(o.problem.find("record " + std::to_string(whole) + " at byte " + std::to_string(w.offsets[whole])) !=
            std::string::npos);
  }
  for (std::size_t n = 0; n < w.header_bytes; ++n) {
    INFO("file cut to " << n << " bytes, inside the header of " << w.header_bytes);
    write_bytes(cut, bytes, n);
    RecordingReader reader;
    std::string err;
    REQUIRE_FALSE(reader.open(cut.string(), &err));
    REQUIRE(err.find(cut.string()) == 0);
    REQUIRE(err.find("truncated header") != std::string::npos);
  }
}

TEST_CASE("a changed byte anywhere in a middle record gives the records before it, then kCorrupt naming it") {
  const fs::path full = temp_file("corrupt_full.rec");
  const fs::path bad = temp_file("corrupt_bad.rec");
  const std::vector<Rec> recs = small_records();
  const Written w = write_recording(full, sample_header(), recs);
  const std::vector<std::uint8_t> bytes = file_bytes(full);

  // Record 3 (payload holds a false magic) and record 1 (empty payload) in the middle; record 5,
  // the last, is followed by the end marker, so damage there is corrupt as well.
  for (const std::size_t m : {std::size_t{1}, std::size_t{3}, std::size_t{5}}) {
    for (std::uint64_t at = w.offsets[m]; at < w.offsets[m + 1]; ++at) {
      for (const std::uint8_t mask : {std::uint8_t{0x01}, std::uint8_t{0x80}, std::uint8_t{0xFF}}) {
        INFO("record " << m << ", byte " << at << " xor " << int(mask));
        std::vector<std::uint8_t> b = bytes;
        b[at] ^= mask;
        write_bytes(bad, b);
        const Outcome o = read_back(bad);
        REQUIRE(o.opened);
        REQUIRE(o.ending == Next::kCorrupt);
        REQUIRE(o.records.size() == m);
        for (std::size_t i = 0; i < m; ++i) require_same(o.records[i], recs[i], i, w.offsets[i]);
        REQUIRE(o.problem_offset == w.offsets[m]);
        REQUIRE(o.problem.find(bad.string() + ": record " + std::to_string(m) + " at byte " +
                               std::to_string(w.offsets[m]) + ":") == 0);
      }
    }
  }
}

TEST_CASE("a damaged end marker with nothing after it reads as a torn end (every record, then kTruncated)") {
  const fs::path full = temp_file("endmark_full.rec");
  const fs::path bad = temp_file("endmark_bad.rec");
  const std::vector<Rec> recs = small_records();
  const Written w = write_recording(full, sample_header(), recs);
  const std::vector<std::uint8_t> bytes = file_bytes(full);
  for (std::uint64_t at = w.offsets.back(); at < bytes.size(); ++at) {
    INFO("byte " << at);
    std::vector<std::uint8_t> b = bytes;
    b[at] ^= 0x20;
    write_bytes(bad, b);
    const Outcome o = read_back(bad);
    REQUIRE(o.ending == Next::kTruncated);
    REQUIRE(o.records.size() == recs.size());
    REQUIRE(o.problem_offset == w.offsets.back());
  }
}

TEST_CASE("a changed byte in the header is refused by open() with a message naming the file") {
  const fs::path full = temp_file("header_full.rec");
  const fs::path bad = temp_file("header_bad.rec");
  const Written w = write_recording(full, sample_header(), small_records());
  const std::vector<std::uint8_t> bytes = file_bytes(full);
  for (std::uint64_t at = 0; at < w.header_bytes; ++at) {
    for (const std::uint8_t mask : {std::uint8_t{0x01}, std::uint8_t{0xFF}}) {
      INFO("header byte " << at << " xor " << int(mask));
      std::vector<std::uint8_t> b = bytes;
      b[at] ^= mask;
      write_bytes(bad, b);
      RecordingReader reader;
      std::string err;
      REQUIRE_FALSE(reader.open(bad.string(), &err));
      REQUIRE(err.find(bad.string() + ": ") == 0);
      if (at < 8) REQUIRE(err.find("bad magic") != std::string::npos);
      if (at >= 8 && at < 12) REQUIRE(err.find("unsupported format version") != std::string::npos);
      if (at >= 16) REQUIRE(err.find("header CRC mismatch") != std::string::npos);
    }
  }
}

TEST_CASE("a version this reader does not know is refused even with a valid header CRC") {
  const fs::path full = temp_file("version_full.rec");
  const Written w = write_recording(full, sample_header(), small_records());
  std::vector<std::uint8_t> b = file_bytes(full);
  b[8] = 2;
  const std::uint32_t crc = crc32_ieee(std::span<const std::uint8_t>(b.data(), w.header_bytes - 4));
  for (int i = 0; i < 4; ++i) b[w.header_bytes - 4 + static_cast<std::size_t>(i)] = static_cast<std::uint8_t>(crc >> (8 * i));
  write_bytes(full, b);
  RecordingReader reader;
  std::string err;
  REQUIRE_FALSE(reader.open(full.string(), &err));
  REQUIRE(err.find("unsupported format version 2 (this reader reads version 1)") != std::string::npos);
}

TEST_CASE("a file of whole records without an end marker is kTruncated at its end") {
  const std::vector<Rec> recs = small_records();
  SECTION("flushed, not finished") {
    const fs::path p = temp_file("noend.rec");
    const Written w = write_recording(p, sample_header(), recs, false);
    const Outcome o = read_back(p);
    REQUIRE(o.ending == Next::kTruncated);
    REQUIRE(o.records.size() == recs.size());
    REQUIRE(o.problem_offset == w.total);
    REQUIRE(o.problem_offset == fs::file_size(p));
    REQUIRE(o.problem.find("without an end marker") != std::string::npos);
  }
  SECTION("the writer destroyed without finish() keeps its buffered records") {
    const fs::path p = temp_file("noend_dtor.rec");
    {
      RecordingWriter writer;
      REQUIRE(writer.open(p.string(), sample_header(), nullptr));
      for (const Rec& r : recs) REQUIRE(writer.append(r.stream, r.t_ns, r.bytes, nullptr));
    }
    const Outcome o = read_back(p);
    REQUIRE(o.ending == Next::kTruncated);
    REQUIRE(o.records.size() == recs.size());
    REQUIRE(o.problem_offset == fs::file_size(p));
  }
}

TEST_CASE("bad length: kCorrupt where a valid record follows, else kTruncated") {
  const fs::path full = temp_file("len_full.rec");
  const fs::path bad = temp_file("len_bad.rec");
  const std::vector<Rec> recs = small_records();

  SECTION("middle record, length 65535 past the end, records follow, gives kCorrupt") {
    const Written w = write_recording(full, sample_header(), recs);
    std::vector<std::uint8_t> b = file_bytes(full);
    REQUIRE(w.offsets[2] + kRecordOverheadBytes + 65535 > b.size());
    put_u16_at(b, w.offsets[2] + 5, 0xFFFF);
    write_bytes(bad, b);
    const Outcome o = read_back(bad);
    REQUIRE(o.ending == Next::kCorrupt);
    REQUIRE(o.records.size() == 2);
    REQUIRE(o.problem_offset == w.offsets[2]);
    REQUIRE(o.problem.find("runs past the end of the file") != std::string::npos);
    REQUIRE(o.problem.find("a valid record follows at byte " + std::to_string(w.offsets[3])) != std::string::npos);
  }
  SECTION("last data record, length too long, the end marker follows, gives kCorrupt") {
    const Written w = write_recording(full, sample_header(), recs);
    std::vector<std::uint8_t> b = file_bytes(full);
    put_u16_at(b, w.offsets[5] + 5, 0x1000);
    write_bytes(bad, b);
    const Outcome o = read_back(bad);
    REQUIRE(o.ending == Next::kCorrupt);
    REQUIRE(o.records.size() == 5);
    REQUIRE(o.problem_offset == w.offsets[5]);
  }
  SECTION("last record, no end marker, length too long, gives kTruncated (as a torn write)") {
    const Written w = write_recording(full, sample_header(), recs, false);
    std::vector<std::uint8_t> b = file_bytes(full);
    put_u16_at(b, w.offsets[5] + 5, 0xFFFF);
    write_bytes(bad, b);
    const Outcome o = read_back(bad);
    REQUIRE(o.ending == Next::kTruncated);
    REQUIRE(o.records.size() == 5);
    REQUIRE(o.problem_offset == w.offsets[5]);
  }
  SECTION("middle record, length shorter than written, gives kCorrupt") {
    const Written w = write_recording(full, sample_header(), recs);
    std::vector<std::uint8_t> b = file_bytes(full);
    put_u16_at(b, w.offsets[2] + 5, 3);
    write_bytes(bad, b);
    const Outcome o = read_back(bad);
    REQUIRE(o.ending == Next::kCorrupt);
    REQUIRE(o.records.size() == 2);
    REQUIRE(o.problem_offset == w.offsets[2]);
  }
}

TEST_CASE("a torn tail of zeros or garbage after whole records is kTruncated at the last whole record's end") {
  const fs::path p = temp_file("tail.rec");
  const std::vector<Rec> recs = small_records();
  const Written w = write_recording(p, sample_header(), recs, false);
  const std::vector<std::uint8_t> bytes = file_bytes(p);
  std::mt19937_64 rng(3);
  for (const int kind : {0, 1, 2}) {
    INFO("tail kind " << kind);
    std::vector<std::uint8_t> b = bytes;
    std::vector<std::uint8_t> tail(kind == 2 ? 200'000 : 4096, 0);
    if (kind >= 1) {
      for (auto& x : tail) x = static_cast<std::uint8_t>(rng());
    }
    if (kind == 2) {  // false magics spread through a tail longer than the read window
      for (std::size_t at = 0; at + 4 < tail.size(); at += 997) {
        tail[at] = 0x9C, tail[at + 1] = 'R', tail[at + 2] = 'e', tail[at + 3] = 'c';
      }
    }
    b.insert(b.end(), tail.begin(), tail.end());
    write_bytes(p, b);
    const Outcome o = read_back(p);
    REQUIRE(o.ending == Next::kTruncated);
    REQUIRE(o.records.size() == recs.size());
    REQUIRE(o.problem_offset == w.total);
  }
}

TEST_CASE("data after the end marker or a wrong count in it is kCorrupt (only a bug or tampering makes them)") {
  const fs::path p = temp_file("after_end.rec");
  const std::vector<Rec> recs = small_records();
  SECTION("bytes after the end marker") {
    const Written w = write_recording(p, sample_header(), recs);
    std::vector<std::uint8_t> b = file_bytes(p);
    b.push_back(0);
    write_bytes(p, b);
    const Outcome o = read_back(p);
    REQUIRE(o.ending == Next::kCorrupt);
    REQUIRE(o.records.size() == recs.size());
    REQUIRE(o.problem_offset == w.offsets.back());
    REQUIRE(o.problem.find("1 bytes follow the end marker") != std::string::npos);
  }
  SECTION("an end marker that counts other than the records") {
    const Written w = write_recording(p, sample_header(), recs, false);
    std::vector<std::uint8_t> b = file_bytes(p);
    const std::vector<std::uint8_t> end = encode_by_hand(0xFF, 0, {5, 0, 0, 0, 0, 0, 0, 0});
    b.insert(b.end(), end.begin(), end.end());
    write_bytes(p, b);
    const Outcome o = read_back(p);
    REQUIRE(o.ending == Next::kCorrupt);
    REQUIRE(o.problem_offset == w.total);
    REQUIRE(o.problem.find("counts 5 records, the file holds 6") != std::string::npos);
  }
  SECTION("a hand-made end marker with the right count is a clean end (the documented layout)") {
    write_recording(p, sample_header(), recs, false);
    std::vector<std::uint8_t> b = file_bytes(p);
    const std::vector<std::uint8_t> end = encode_by_hand(0xFF, 0, {6, 0, 0, 0, 0, 0, 0, 0});
    b.insert(b.end(), end.begin(), end.end());
    write_bytes(p, b);
    REQUIRE(read_back(p).ending == Next::kEnd);
  }
}

TEST_CASE("after kEnd, kTruncated or kCorrupt next() keeps returning it, and read_all refuses only kCorrupt") {
  const fs::path p = temp_file("sticky.rec");
  const std::vector<Rec> recs = small_records();
  const Written w = write_recording(p, sample_header(), recs);
  const std::vector<std::uint8_t> intact = file_bytes(p);
  std::vector<std::uint8_t> b = intact;
  b[w.offsets[2] + 16] ^= 0x04;
  write_bytes(p, b);
  RecordingReader reader;
  REQUIRE(reader.open(p.string(), nullptr));
  Record r;
  REQUIRE(reader.next(r) == Next::kRecord);
  REQUIRE(reader.next(r) == Next::kRecord);
  REQUIRE(reader.next(r) == Next::kCorrupt);
  REQUIRE(reader.next(r) == Next::kCorrupt);
  REQUIRE(reader.problem().find("CRC mismatch") != std::string::npos);

  Header h;
  std::vector<Record> all;
  Next ending = Next::kRecord;
  std::string problem;
  REQUIRE_FALSE(read_all(p.string(), h, all, ending, &problem));
  REQUIRE(ending == Next::kCorrupt);
  REQUIRE(all.size() == 2);
  REQUIRE(problem == reader.problem());

  write_bytes(p, intact, w.offsets[4] + 3);
  REQUIRE(read_all(p.string(), h, all, ending, &problem));
  REQUIRE(ending == Next::kTruncated);
  REQUIRE(all.size() == 4);
  REQUIRE(problem.find("record 4 at byte " + std::to_string(w.offsets[4])) != std::string::npos);

  REQUIRE_FALSE(read_all(temp_file("does_not_exist.rec").string(), h, all, ending, &problem));
  REQUIRE(problem.find("does_not_exist.rec: cannot open") != std::string::npos);
}

TEST_CASE("/dev/full: append, flush and finish report the error naming the file") {
  if (!fs::exists("/dev/full")) FAIL("/dev/full is missing");
  const std::vector<std::uint8_t> small = {1, 2, 3};
  SECTION("flush reports it, then append and finish repeat it") {
    RecordingWriter writer;
    std::string err;
    REQUIRE(writer.open("/dev/full", sample_header(), &err));  // the header is only buffered
    REQUIRE(writer.append(kArcosRx, 1, small, &err));
    REQUIRE_FALSE(writer.flush(&err));
    REQUIRE(err.find("/dev/full: write failed: ") == 0);
    REQUIRE(err.find(std::strerror(ENOSPC)) != std::string::npos);
    std::string err2;
    REQUIRE_FALSE(writer.append(kArcosRx, 2, small, &err2));
    REQUIRE(err2 == err);
    std::string err3;
    REQUIRE_FALSE(writer.finish(&err3));
    REQUIRE(err3 == err);
    REQUIRE(writer.records() == 1);
  }
  SECTION("append reports it once its buffer fills") {
    RecordingWriter writer;
    std::string err;
    REQUIRE(writer.open("/dev/full", sample_header(), &err));
    const std::vector<std::uint8_t> big(kMaxPayloadBytes, 0x55);
    bool failed = false;
    for (int i = 0; i < 4 && !failed; ++i) failed = !writer.append(kScipRx, i, big, &err);
    REQUIRE(failed);
    REQUIRE(err.find("/dev/full: write failed: ") == 0);
    REQUIRE_FALSE(writer.finish(&err));
    REQUIRE(err.find("/dev/full") == 0);
  }
  SECTION("finish reports it") {
    RecordingWriter writer;
    std::string err;
    REQUIRE(writer.open("/dev/full", sample_header(), &err));
    REQUIRE_FALSE(writer.finish(&err));
    REQUIRE(err.find("/dev/full: write failed: ") == 0);
    REQUIRE_FALSE(writer.is_open());
  }
}

TEST_CASE("a write that fails part way (file size limit) leaves every earlier whole record readable") {
  const fs::path p = temp_file("fsize.rec");
  fs::remove(p);
  rlimit old{};
  REQUIRE(::getrlimit(RLIMIT_FSIZE, &old) == 0);
  const auto old_handler = ::signal(SIGXFSZ, SIG_IGN);  // EFBIG instead of the signal
  rlimit lim = old;
  lim.rlim_cur = 150'000;  // not on a record boundary: the failing write is partial
  REQUIRE(::setrlimit(RLIMIT_FSIZE, &lim) == 0);

  std::vector<Rec> recs;
  std::string err;
  std::uint64_t accepted = 0;
  bool append_failed = false;
  {
    RecordingWriter writer;
    REQUIRE(writer.open(p.string(), sample_header(), &err));
    for (int i = 0; i < 100 && !append_failed; ++i) {
      Rec r{static_cast<Stream>(i % 4), i * 1000, std::vector<std::uint8_t>(7000 + static_cast<std::size_t>(i), static_cast<std::uint8_t>(i))};
      append_failed = !writer.append(r.stream, r.t_ns, r.bytes, &err);
      recs.push_back(std::move(r));
    }
    accepted = writer.records();
    std::string err2;
    REQUIRE_FALSE(writer.finish(&err2));
  }
  ::setrlimit(RLIMIT_FSIZE, &old);
  ::signal(SIGXFSZ, old_handler);

  REQUIRE(append_failed);
  REQUIRE(err.find(p.string() + ": write failed: ") == 0);
  REQUIRE(err.find("nothing more is written") != std::string::npos);
  const Outcome o = read_back(p);
  REQUIRE(o.opened);
  REQUIRE(o.ending == Next::kTruncated);
  REQUIRE(o.records.size() >= 1);
  REQUIRE(o.records.size() <= accepted);
  for (std::size_t i = 0; i < o.records.size(); ++i) {
    REQUIRE(o.records[i].bytes == recs[i].bytes);
    REQUIRE(o.records[i].t_ns == recs[i].t_ns);
  }
  // Cut back to the last whole record: the file ends exactly where the reader stops.
  REQUIRE(o.problem_offset == fs::file_size(p));
  REQUIRE(err.find("stops after " + std::to_string(o.records.size()) + " whole records") != std::string::npos);
}

TEST_CASE("the writer refuses bad input without harm to the recording") {
  const fs::path p = temp_file("refuse.rec");
  RecordingWriter writer;
  std::string err;
  Header h = sample_header();
  h.mode = "demo";
  REQUIRE_FALSE(writer.open(p.string(), h, &err));
  REQUIRE(err.find("mode 'demo'") != std::string::npos);
  REQUIRE_FALSE(writer.append(kNote, 0, {}, &err));
  REQUIRE(err.find("not open") != std::string::npos);

  h.mode = "replay";
  REQUIRE(writer.open(p.string(), h, &err));
  REQUIRE_FALSE(writer.open(p.string(), h, &err));
  const std::vector<std::uint8_t> too_big(kMaxPayloadBytes + 1, 0);
  REQUIRE_FALSE(writer.append(kScipRx, 1, too_big, &err));
  REQUIRE(err.find("65536 bytes exceeds 65535") != std::string::npos);
  REQUIRE_FALSE(writer.append(static_cast<Stream>(9), 1, {}, &err));
  REQUIRE(err.find("unknown stream 9") != std::string::npos);
  const std::vector<std::uint8_t> one = {7};
  REQUIRE(writer.append(kScipRx, 2, one, &err));
  REQUIRE(writer.flush(&err, true));
  REQUIRE(writer.finish(&err));
  REQUIRE(writer.records() == 1);
  REQUIRE(writer.bytes_written() == fs::file_size(p));

  const Outcome o = read_back(p);
  REQUIRE(o.ending == Next::kEnd);
  REQUIRE(o.records.size() == 1);
  REQUIRE(o.records[0].bytes == one);
}

TEST_CASE("random garbage files never crash the reader and never read as a clean end") {
  const fs::path p = temp_file("garbage.rec");
  const fs::path good = temp_file("garbage_good.rec");
  const Written w = write_recording(good, sample_header(), small_records());
  const std::vector<std::uint8_t> valid = file_bytes(good);
  const std::vector<std::uint8_t> header(valid.begin(), valid.begin() + static_cast<std::ptrdiff_t>(w.header_bytes));
  const std::vector<Rec> recs = small_records();

  std::mt19937_64 rng(20240611);
  int opened = 0;
  for (int i = 0; i < 400; ++i) {
    const int kind = i % 4;
    std::vector<std::uint8_t> b;
    if (kind == 0) {  // pure noise
      b.resize(rng() % 3000);
      for (auto& x : b) x = static_cast<std::uint8_t>(rng());
      if (i % 8 == 0 && b.size() >= 12) std::copy(valid.begin(), valid.begin() + 12, b.begin());  // magic and version
    } else if (kind == 1 || kind == 2) {  // a valid header, then noise (kind 2: studded with record magics)
      b = header;
      const std::size_t n = rng() % 5000;
      for (std::size_t k = 0; k < n; ++k) b.push_back(static_cast<std::uint8_t>(rng()));
      if (kind == 2) {
        for (std::size_t at = header.size() + rng() % 40; at + 7 < b.size(); at += 1 + rng() % 60) {
          b[at] = 0x9C, b[at + 1] = 'R', b[at + 2] = 'e', b[at + 3] = 'c';
          b[at + 4] = static_cast<std::uint8_t>(rng() % 2 ? 0xFF : rng() % 5);
          put_u16_at(b, at + 5, static_cast<std::uint16_t>(rng() % 64));
        }
      }
    } else {  // a valid recording with bytes overwritten and perhaps cut
      b = valid;
      const int changes = 1 + static_cast<int>(rng() % 4);
      for (int c = 0; c < changes; ++c) b[w.header_bytes + rng() % (b.size() - w.header_bytes)] = static_cast<std::uint8_t>(rng());
      if (rng() % 2) b.resize(w.header_bytes + rng() % (b.size() - w.header_bytes));
    }
    INFO("file " << i << " kind " << kind << " of " << b.size() << " bytes");
    write_bytes(p, b);
    const Outcome o = read_back(p);
    if (!o.opened) {
      REQUIRE(o.open_error.find(p.string()) == 0);
      continue;
    }
    ++opened;
    if (kind == 3) {
      // Every record returned is one that was written, at its place; a clean end only when
      // nothing was changed after all.
      REQUIRE(o.records.size() <= recs.size());
      for (std::size_t k = 0; k < o.records.size(); ++k) require_same(o.records[k], recs[k], k, w.offsets[k]);
      if (o.ending == Next::kEnd) REQUIRE(b == valid);
    } else {
      REQUIRE(o.ending != Next::kEnd);
    }
    if (o.ending != Next::kEnd) {
      REQUIRE(o.problem.find(p.string() + ": record ") == 0);
      REQUIRE(o.problem_offset <= b.size());
    }
  }
  REQUIRE(opened >= 300);  // kinds 1-3 pass open(): the body was exercised
}
