#pragma once
// The recording of `splamd --record FILE`: every byte read from and written to each device (the
// P3DX over ARCOS, the URG-04LX over SCIP 2.0) with its timestamp, so `splamd --replay FILE` can
// feed the same bytes through the same drivers. The byte layout, the truncated-versus-corrupt
// rule and the version policy are in docs/recording.md; this is the pure codec (no threads).
// Every function that can fail returns false and, where `error` is not null, sets it to a message
// naming the file and the reason.
#include <cstddef>
#include <cstdint>
#include <optional>
#include <span>
#include <string>
#include <vector>

namespace splam::host::record {

inline constexpr std::uint32_t kFormatVersion = 1;
inline constexpr std::size_t kMaxPayloadBytes = 65535;       // the record's length is a uint16
inline constexpr std::size_t kMaxModeBytes = 64;
inline constexpr std::size_t kMaxTextBytes = 16u << 20;      // config and metadata, each
inline constexpr std::size_t kRecordOverheadBytes = 19;      // magic 4, stream 1, length 2, t_ns 8, CRC 4

/// Rx: bytes the host read from the device; Tx: bytes the host wrote to it.
enum Stream : std::uint8_t { kArcosRx = 0, kArcosTx = 1, kScipRx = 2, kScipTx = 3, kNote = 4 };

/// "arcos-rx", ..., "note"; "unknown" for any other value.
const char* stream_name(Stream s);

struct Header {
  std::uint32_t version = kFormatVersion;  // as read; the writer always writes kFormatVersion
  std::uint64_t seed = 0;
  std::int64_t start_ns = 0;
  std::string mode;           // "sim", "live" or "replay"
  std::string config_toml;    // the full text of the config the run used
  std::string metadata_json;  // free: world path, device paths, ...
};

struct Record {
  Stream stream = kNote;
  std::int64_t t_ns = 0;
  std::vector<std::uint8_t> bytes;
  std::uint64_t index = 0;   // 0-based among the data records (the end marker is not one)
  std::uint64_t offset = 0;  // byte offset of the record's magic in the file
};

/// CRC-32 of IEEE 802.3 (reflected, polynomial 0xEDB88320), chained as zlib's crc32():
/// crc32_ieee(b, crc32_ieee(a)) == crc32_ieee(a followed by b).
std::uint32_t crc32_ieee(std::span<const std::uint8_t> bytes, std::uint32_t previous = 0);

/// Writes a recording. Records are encoded whole into a buffer and written whole; after the
/// first failed write nothing more is written (the file stays a readable prefix, cut back to its
/// last whole record where the system allows) and every later call fails with the same message.
/// Not thread-safe: one thread (the daemon's io thread) owns it.
class RecordingWriter {
 public:
  RecordingWriter() = default;
  RecordingWriter(const RecordingWriter&) = delete;
  RecordingWriter& operator=(const RecordingWriter&) = delete;
  /// Without finish() the buffered records are written but no end marker: the file reads as
  /// truncated, which is what it is.
  ~RecordingWriter();

  /// Creates (or truncates) the file and buffers the header; nothing reaches the disk before the
  /// buffer fills or flush(). Refuses a mode other than "sim", "live", "replay" and oversize texts.
  bool open(const std::string& path, const Header& h, std::string* error);
  /// Refuses (without harm to the recording) a payload over kMaxPayloadBytes or an unknown stream.
  bool append(Stream s, std::int64_t t_ns, std::span<const std::uint8_t> bytes, std::string* error);
  /// Writes the buffer out; with datasync also fdatasync()s, so the records survive power loss.
  bool flush(std::string* error, bool datasync = false);
  /// Appends the end marker, writes, fdatasync()s and closes. Closed afterwards even on failure.
  bool finish(std::string* error);

  bool is_open() const { return fd_ >= 0; }
  /// Records accepted by append (the end marker is not counted).
  std::uint64_t records() const { return records_; }
  /// Bytes of header, records and end marker accepted so far: the file's size once flushed.
  std::uint64_t bytes_written() const { return bytes_written_; }

 private:
  void encode_record(std::uint8_t stream, std::int64_t t_ns, std::span<const std::uint8_t> bytes);
  bool usable(std::string* error) const;
  bool write_out(std::string* error);
  bool fail(const std::string& message, std::string* error);
  void close_fd();

  int fd_ = -1;
  std::string path_;
  std::vector<std::uint8_t> buf_;
  std::vector<std::size_t> ends_;  // end of each whole data record in buf_
  std::size_t header_end_in_buf_ = 0;  // the header's end while it is still buffered, else 0
  std::uint64_t file_bytes_ = 0;   // bytes known to be in the file
  std::uint64_t whole_records_in_file_ = 0;
  std::uint64_t records_ = 0;
  std::uint64_t bytes_written_ = 0;
  std::int64_t last_t_ns_ = 0;
  bool failed_ = false;
  std::string failure_;
};

/// Reads a recording record by record. See docs/recording.md for when a bad record is kTruncated
/// (the replay keeps what came before) and when kCorrupt (the replay is refused).
class RecordingReader {
 public:
  enum class Next { kRecord, kEnd, kTruncated, kCorrupt };

  RecordingReader() = default;
  RecordingReader(const RecordingReader&) = delete;
  RecordingReader& operator=(const RecordingReader&) = delete;
  ~RecordingReader();

  /// Opens and checks the header: magic, version, length, CRC, field lengths.
  bool open(const std::string& path, std::string* error);
  const Header& header() const { return header_; }

  /// The next record into `out`. After kEnd, kTruncated or kCorrupt it returns the same again.
  Next next(Record& out);
  /// After kTruncated or kCorrupt: "<path>: record <index> at byte <offset>: <what>".
  const std::string& problem() const { return problem_; }
  /// Offset of the first byte of the record that is cut off or bad.
  std::uint64_t problem_offset() const { return problem_offset_; }
  std::uint64_t file_bytes() const { return size_; }

 private:
  enum class Check { kOk, kShort, kBadMagic, kBadStream, kPastEnd, kBadCrc, kReadError };
  struct Parsed {
    std::uint8_t stream = 0;
    std::uint16_t length = 0;
    std::int64_t t_ns = 0;
    const std::uint8_t* payload = nullptr;  // valid until the next view()
  };

  const std::uint8_t* view(std::uint64_t offset, std::size_t n);
  Check check_at(std::uint64_t offset, Parsed& out);
  std::optional<std::uint64_t> find_valid_record(std::uint64_t from);
  Next stop(Next how, const std::string& what);
  std::string kept_records() const;
  void close_fd();

  int fd_ = -1;
  std::string path_;
  Header header_;
  std::uint64_t size_ = 0;
  std::uint64_t pos_ = 0;
  std::uint64_t index_ = 0;
  std::optional<Next> ending_;
  std::string problem_;
  std::uint64_t problem_offset_ = 0;
  std::string read_error_;
  std::vector<std::uint8_t> window_;
  std::uint64_t window_offset_ = 0;
  std::size_t window_bytes_ = 0;
};

/// Reads a whole recording. True when it is usable for a replay (ends kEnd or kTruncated; for
/// kTruncated `problem` says where it was cut); false when open() fails or it ends kCorrupt
/// (`ending` is kCorrupt then and `problem` says why). `records` holds every whole record read.
bool read_all(const std::string& path, Header& header, std::vector<Record>& records,
              RecordingReader::Next& ending, std::string* problem);

}  // namespace splam::host::record
