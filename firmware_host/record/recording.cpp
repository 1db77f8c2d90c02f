#include "firmware_host/record/recording.hpp"

#include <fcntl.h>
#include <sys/stat.h>
#include <unistd.h>

#include <algorithm>
#include <array>
#include <cerrno>
#include <cstdio>
#include <cstring>

namespace splam::host::record {

namespace {

// PNG-style: the high byte catches 7-bit transfers, \r\n and 0x1A catch text-mode conversions.
constexpr std::array<std::uint8_t, 8> kFileMagic = {0x89, 'S', 'P', 'L', 'R', '\r', '\n', 0x1A};
// Not ASCII-led and not ARCOS's 0xFA 0xFB sync, so device bytes rarely offer false candidates to
// the resync search.
constexpr std::array<std::uint8_t, 4> kRecordMagic = {0x9C, 'R', 'e', 'c'};
constexpr std::uint8_t kEndStream = 0xFF;
constexpr std::size_t kEndPayloadBytes = 8;
constexpr std::size_t kRecordHeadBytes = 15;  // magic, stream, length, t_ns: what the CRC covers before the payload
constexpr std::size_t kHeaderFixedBytes = 48;  // magic 8, version 4, length 4, seed 8, start 8, 3 lengths 12, CRC 4
constexpr std::uint64_t kMaxHeaderBytes = kHeaderFixedBytes + kMaxModeBytes + 2 * std::uint64_t{kMaxTextBytes};
constexpr std::size_t kWriteBufferBytes = 64u << 10;
// Holds the largest record whole, so one view() covers any record.
constexpr std::size_t kReadWindowBytes = 1u << 20;
static_assert(kReadWindowBytes >= kRecordOverheadBytes + kMaxPayloadBytes);

constexpr std::array<std::uint32_t, 256> make_crc_table() {
  std::array<std::uint32_t, 256> t{};
  for (std::uint32_t i = 0; i < 256; ++i) {
    std::uint32_t c = i;
    for (int k = 0; k < 8; ++k) c = (c & 1u) ? (c >> 1) ^ 0xEDB88320u : c >> 1;
    t[i] = c;
  }
  return t;
}
constexpr std::array<std::uint32_t, 256> kCrcTable = make_crc_table();

void put_u16(std::vector<std::uint8_t>& b, std::uint16_t v) {
  b.push_back(static_cast<std::uint8_t>(v));
  b.push_back(static_cast<std::uint8_t>(v >> 8));
}
void put_u32(std::vector<std::uint8_t>& b, std::uint32_t v) {
  for (int i = 0; i < 4; ++i) b.push_back(static_cast<std::uint8_t>(v >> (8 * i)));
}
void put_u64(std::vector<std::uint8_t>& b, std::uint64_t v) {
  for (int i = 0; i < 8; ++i) b.push_back(static_cast<std::uint8_t>(v >> (8 * i)));
}
void put_text(std::vector<std::uint8_t>& b, const std::string& s) {
  put_u32(b, static_cast<std::uint32_t>(s.size()));
  b.insert(b.end(), s.begin(), s.end());
}
std::uint16_t get_u16(const std::uint8_t* p) { return static_cast<std::uint16_t>(p[0] | (p[1] << 8)); }
std::uint32_t get_u32(const std::uint8_t* p) {
  std::uint32_t v = 0;
  for (int i = 3; i >= 0; --i) v = (v << 8) | p[i];
  return v;
}
std::uint64_t get_u64(const std::uint8_t* p) {
  std::uint64_t v = 0;
  for (int i = 7; i >= 0; --i) v = (v << 8) | p[i];
  return v;
}

std::string hex32(std::uint32_t v) {
  char s[16];
  std::snprintf(s, sizeof s, "0x%08x", v);
  return s;
}

/// Reads up to n bytes at offset; the count read (short only at end of file), or -1 with errno.
long long pread_all(int fd, std::uint64_t offset, std::uint8_t* dst, std::size_t n) {
  std::size_t got = 0;
  while (got < n) {
    const ssize_t r = ::pread(fd, dst + got, n - got, static_cast<off_t>(offset + got));
    if (r < 0) {
      if (errno == EINTR) continue;
      return -1;
    }
    if (r == 0) break;
    got += static_cast<std::size_t>(r);
  }
  return static_cast<long long>(got);
}

void set(std::string* error, const std::string& message) {
  if (error) *error = message;
}

}  // namespace

const char* stream_name(Stream s) {
  switch (s) {
    case kArcosRx: return "arcos-rx";
    case kArcosTx: return "arcos-tx";
    case kScipRx: return "scip-rx";
    case kScipTx: return "scip-tx";
    case kNote: return "note";
  }
  return "unknown";
}

std::uint32_t crc32_ieee(std::span<const std::uint8_t> bytes, std::uint32_t previous) {
  std::uint32_t c = previous ^ 0xFFFFFFFFu;
  for (const std::uint8_t b : bytes) c = kCrcTable[(c ^ b) & 0xFFu] ^ (c >> 8);
  return c ^ 0xFFFFFFFFu;
}

// ---------------------------------------------------------------------------------------------
// Writer

RecordingWriter::~RecordingWriter() {
  if (fd_ >= 0 && !failed_) write_out(nullptr);
  close_fd();
}

void RecordingWriter::close_fd() {
  if (fd_ >= 0) ::close(fd_);
  fd_ = -1;
}

bool RecordingWriter::fail(const std::string& message, std::string* error) {
  failed_ = true;
  failure_ = message;
  close_fd();
  set(error, message);
  return false;
}

bool RecordingWriter::usable(std::string* error) const {
  if (failed_) {
    set(error, failure_);
    return false;
  }
  if (fd_ < 0) {
    set(error, (path_.empty() ? std::string("recording") : path_) + ": not open");
    return false;
  }
  return true;
}

bool RecordingWriter::open(const std::string& path, const Header& h, std::string* error) {
  if (fd_ >= 0) {
    set(error, path + ": the writer already has " + path_ + " open");
    return false;
  }
  if (h.mode != "sim" && h.mode != "live" && h.mode != "replay") {
    set(error, path + ": mode '" + h.mode + "' is not sim, live or replay");
    return false;
  }
  if (h.config_toml.size() > kMaxTextBytes || h.metadata_json.size() > kMaxTextBytes) {
    set(error, path + ": the config or metadata text exceeds " + std::to_string(kMaxTextBytes) + " bytes");
    return false;
  }
  path_ = path;
  buf_.clear();
  ends_.clear();
  file_bytes_ = 0;
  whole_records_in_file_ = 0;
  records_ = 0;
  bytes_written_ = 0;
  last_t_ns_ = h.start_ns;
  failed_ = false;
  failure_.clear();

  fd_ = ::open(path.c_str(), O_WRONLY | O_CREAT | O_TRUNC | O_CLOEXEC, 0644);
  if (fd_ < 0) return fail(path + ": cannot create: " + std::strerror(errno), error);

  buf_.reserve(2 * kWriteBufferBytes);
  buf_.insert(buf_.end(), kFileMagic.begin(), kFileMagic.end());
  put_u32(buf_, kFormatVersion);
  const std::size_t length_at = buf_.size();
  put_u32(buf_, 0);  // header length, filled in below
  put_u64(buf_, h.seed);
  put_u64(buf_, static_cast<std::uint64_t>(h.start_ns));
  put_text(buf_, h.mode);
  put_text(buf_, h.config_toml);
  put_text(buf_, h.metadata_json);
  const auto total = static_cast<std::uint32_t>(buf_.size() + 4);
  for (int i = 0; i < 4; ++i) buf_[length_at + static_cast<std::size_t>(i)] = static_cast<std::uint8_t>(total >> (8 * i));
  put_u32(buf_, crc32_ieee(buf_));
  header_end_in_buf_ = buf_.size();
  bytes_written_ = buf_.size();
  return true;
}

void RecordingWriter::encode_record(std::uint8_t stream, std::int64_t t_ns, std::span<const std::uint8_t> bytes) {
  const std::size_t start = buf_.size();
  buf_.insert(buf_.end(), kRecordMagic.begin(), kRecordMagic.end());
  buf_.push_back(stream);
  put_u16(buf_, static_cast<std::uint16_t>(bytes.size()));
  put_u64(buf_, static_cast<std::uint64_t>(t_ns));
  buf_.insert(buf_.end(), bytes.begin(), bytes.end());
  put_u32(buf_, crc32_ieee(std::span<const std::uint8_t>(buf_.data() + start, buf_.size() - start)));
  if (stream != kEndStream) ends_.push_back(buf_.size());
}

bool RecordingWriter::write_out(std::string* error) {
  std::size_t w = 0;
  int err = 0;
  while (w < buf_.size()) {
    const ssize_t r = ::write(fd_, buf_.data() + w, buf_.size() - w);
    if (r < 0) {
      if (errno == EINTR) continue;
      err = errno;
      break;
    }
    if (r == 0) {
      err = EIO;
      break;
    }
    w += static_cast<std::size_t>(r);
  }
  if (err == 0) {
    file_bytes_ += buf_.size();
    whole_records_in_file_ += ends_.size();
    buf_.clear();
    ends_.clear();
    header_end_in_buf_ = 0;
    return true;
  }
  // Keep the file a readable prefix: cut it back to the last whole record that made it (the
  // reader would call a torn tail truncated anyway; this only tidies). Without the whole header
  // there is nothing to keep.
  std::size_t keep = 0;
  std::uint64_t kept_records = 0;
  if (w >= header_end_in_buf_) {
    keep = header_end_in_buf_;
    for (const std::size_t e : ends_) {
      if (e > w) break;
      keep = e;
      ++kept_records;
    }
  }
  if (w > keep) (void)::ftruncate(fd_, static_cast<off_t>(file_bytes_ + keep));  // a device refuses: no matter
  file_bytes_ += keep;
  whole_records_in_file_ += kept_records;
  buf_.clear();
  ends_.clear();
  return fail(path_ + ": write failed: " + std::strerror(err) + "; the recording stops after " +
                  std::to_string(whole_records_in_file_) + " whole records (" + std::to_string(file_bytes_) +
                  " bytes) and nothing more is written",
              error);
}

bool RecordingWriter::append(Stream s, std::int64_t t_ns, std::span<const std::uint8_t> bytes, std::string* error) {
  if (!usable(error)) return false;
  if (static_cast<std::uint8_t>(s) > kNote) {
    set(error, path_ + ": unknown stream " + std::to_string(static_cast<unsigned>(s)));
    return false;
  }
  if (bytes.size() > kMaxPayloadBytes) {
    set(error, path_ + ": a payload of " + std::to_string(bytes.size()) + " bytes exceeds " +
                   std::to_string(kMaxPayloadBytes));
    return false;
  }
  encode_record(s, t_ns, bytes);
  if (buf_.size() >= kWriteBufferBytes && !write_out(error)) return false;
  ++records_;
  bytes_written_ += kRecordOverheadBytes + bytes.size();
  last_t_ns_ = t_ns;
  return true;
}

bool RecordingWriter::flush(std::string* error, bool datasync) {
  if (!usable(error)) return false;
  if (!write_out(error)) return false;
  // EINVAL/EROFS: a special file (a pipe, /dev/null) that cannot sync; nothing was lost.
  if (datasync && ::fdatasync(fd_) != 0 && errno != EINVAL && errno != EROFS) {
    // Not retried: after a failed sync the kernel may have dropped the dirty pages.
    return fail(path_ + ": fdatasync failed: " + std::strerror(errno), error);
  }
  return true;
}

bool RecordingWriter::finish(std::string* error) {
  if (!usable(error)) return false;
  std::array<std::uint8_t, kEndPayloadBytes> count{};
  for (std::size_t i = 0; i < count.size(); ++i) count[i] = static_cast<std::uint8_t>(records_ >> (8 * i));
  encode_record(kEndStream, last_t_ns_, count);
  if (!flush(error, true)) return false;
  bytes_written_ += kRecordOverheadBytes + kEndPayloadBytes;
  const int fd = fd_;
  fd_ = -1;
  if (::close(fd) != 0 && errno != EINTR) {
    failed_ = true;
    failure_ = path_ + ": close failed: " + std::strerror(errno);
    set(error, failure_);
    return false;
  }
  return true;
}

// ---------------------------------------------------------------------------------------------
// Reader

RecordingReader::~RecordingReader() { close_fd(); }

void RecordingReader::close_fd() {
  if (fd_ >= 0) ::close(fd_);
  fd_ = -1;
}

bool RecordingReader::open(const std::string& path, std::string* error) {
  close_fd();
  path_ = path;
  header_ = Header{};
  size_ = pos_ = index_ = 0;
  ending_.reset();
  problem_.clear();
  problem_offset_ = 0;
  read_error_.clear();
  window_offset_ = 0;
  window_bytes_ = 0;

  auto refuse = [&](const std::string& what) {
    close_fd();
    set(error, path + ": " + what);
    return false;
  };
  fd_ = ::open(path.c_str(), O_RDONLY | O_CLOEXEC);
  if (fd_ < 0) return refuse(std::string("cannot open: ") + std::strerror(errno));
  struct stat st {};
  if (::fstat(fd_, &st) != 0) return refuse(std::string("cannot stat: ") + std::strerror(errno));
  if (!S_ISREG(st.st_mode)) return refuse("not a regular file");
  size_ = static_cast<std::uint64_t>(st.st_size);

  std::array<std::uint8_t, 16> fixed{};
  const long long got = pread_all(fd_, 0, fixed.data(), fixed.size());
  if (got < 0) return refuse(std::string("read failed: ") + std::strerror(errno));
  const auto n = static_cast<std::size_t>(got);
  if (!std::equal(fixed.begin(), fixed.begin() + static_cast<std::ptrdiff_t>(std::min(n, kFileMagic.size())),
                  kFileMagic.begin())) {
    return refuse("not a splamd recording (bad magic)");
  }
  if (n < 12) return refuse("truncated header: the file has only " + std::to_string(size_) + " bytes");
  const std::uint32_t version = get_u32(fixed.data() + 8);
  if (version != kFormatVersion) {
    return refuse("unsupported format version " + std::to_string(version) + " (this reader reads version " +
                  std::to_string(kFormatVersion) + ")");
  }
  if (n < 16) return refuse("truncated header: the file has only " + std::to_string(size_) + " bytes");
  const std::uint32_t header_bytes = get_u32(fixed.data() + 12);
  if (header_bytes < kHeaderFixedBytes || header_bytes > kMaxHeaderBytes) {
    return refuse("malformed header: header length " + std::to_string(header_bytes));
  }
  if (header_bytes > size_) {
    return refuse("truncated header: it declares " + std::to_string(header_bytes) + " bytes, the file has " +
                  std::to_string(size_));
  }
  std::vector<std::uint8_t> h(header_bytes);
  const long long got_h = pread_all(fd_, 0, h.data(), h.size());
  if (got_h != static_cast<long long>(h.size())) {
    return refuse(std::string("read failed: ") + (got_h < 0 ? std::strerror(errno) : "the file shrank"));
  }
  const std::uint32_t stored = get_u32(h.data() + header_bytes - 4);
  const std::uint32_t computed = crc32_ieee(std::span<const std::uint8_t>(h.data(), header_bytes - 4));
  if (stored != computed) {
    return refuse("header CRC mismatch (stored " + hex32(stored) + ", computed " + hex32(computed) + ")");
  }
  // The CRC holds, so a bad length below is a writer's bug, not damage; still never read past h.
  std::size_t at = 32;
  const std::size_t text_end = header_bytes - 4;
  auto take_text = [&](std::string& out, std::size_t max) {
    if (text_end - at < 4) return false;
    const std::uint32_t len = get_u32(h.data() + at);
    at += 4;
    if (len > max || len > text_end - at) return false;
    out.assign(reinterpret_cast<const char*>(h.data() + at), len);
    at += len;
    return true;
  };
  header_.version = version;
  header_.seed = get_u64(h.data() + 16);
  header_.start_ns = static_cast<std::int64_t>(get_u64(h.data() + 24));
  if (!take_text(header_.mode, kMaxModeBytes) || !take_text(header_.config_toml, kMaxTextBytes) ||
      !take_text(header_.metadata_json, kMaxTextBytes) || at != text_end) {
    return refuse("malformed header: the field lengths do not add up to the header length " +
                  std::to_string(header_bytes));
  }
  pos_ = header_bytes;
  window_.resize(kReadWindowBytes);
  return true;
}

const std::uint8_t* RecordingReader::view(std::uint64_t offset, std::size_t n) {
  if (offset > size_ || n > size_ - offset) return nullptr;
  if (offset >= window_offset_ && offset + n <= window_offset_ + window_bytes_) {
    return window_.data() + (offset - window_offset_);
  }
  const std::size_t want = static_cast<std::size_t>(std::min<std::uint64_t>(window_.size(), size_ - offset));
  if (want < n) return nullptr;
  const long long got = pread_all(fd_, offset, window_.data(), want);
  if (got < 0 || static_cast<std::size_t>(got) < n) {
    read_error_ = got < 0 ? std::strerror(errno) : "the file shrank while being read";
    window_bytes_ = 0;
    return nullptr;
  }
  window_offset_ = offset;
  window_bytes_ = static_cast<std::size_t>(got);
  return window_.data();
}

RecordingReader::Check RecordingReader::check_at(std::uint64_t offset, Parsed& out) {
  if (offset > size_ || size_ - offset < kRecordOverheadBytes) return Check::kShort;
  const std::uint8_t* p = view(offset, kRecordHeadBytes);
  if (!p) return Check::kReadError;
  if (!std::equal(kRecordMagic.begin(), kRecordMagic.end(), p)) return Check::kBadMagic;
  out.stream = p[4];
  if (out.stream > kNote && out.stream != kEndStream) return Check::kBadStream;
  out.length = get_u16(p + 5);
  out.t_ns = static_cast<std::int64_t>(get_u64(p + 7));
  const std::size_t whole = kRecordOverheadBytes + out.length;
  if (whole > size_ - offset) return Check::kPastEnd;
  p = view(offset, whole);
  if (!p) return Check::kReadError;
  const std::size_t covered = kRecordHeadBytes + out.length;
  if (get_u32(p + covered) != crc32_ieee(std::span<const std::uint8_t>(p, covered))) return Check::kBadCrc;
  out.payload = p + kRecordHeadBytes;
  return Check::kOk;
}

std::optional<std::uint64_t> RecordingReader::find_valid_record(std::uint64_t from) {
  std::uint64_t q = from;
  while (q <= size_ && size_ - q >= kRecordOverheadBytes) {
    const std::size_t n = static_cast<std::size_t>(std::min<std::uint64_t>(kReadWindowBytes, size_ - q));
    const std::uint8_t* w = view(q, n);
    if (!w) return std::nullopt;
    std::optional<std::uint64_t> candidate;
    for (std::size_t k = 0; k + kRecordMagic.size() <= n; ++k) {
      const void* hit = std::memchr(w + k, kRecordMagic[0], n - k);
      if (!hit) break;
      k = static_cast<std::size_t>(static_cast<const std::uint8_t*>(hit) - w);
      if (k + kRecordMagic.size() > n) break;
      if (std::equal(kRecordMagic.begin(), kRecordMagic.end(), w + k)) {
        candidate = q + k;
        break;
      }
    }
    if (!candidate) {
      q += n - (kRecordMagic.size() - 1);  // a magic may straddle the chunk's end
      continue;
    }
    Parsed r;
    const Check c = check_at(*candidate, r);
    if (c == Check::kOk) return candidate;
    if (c == Check::kReadError) return std::nullopt;
    q = *candidate + 1;
  }
  return std::nullopt;
}

std::string RecordingReader::kept_records() const {
  return "; the replay has the " + std::to_string(index_) + " whole records before it";
}

RecordingReader::Next RecordingReader::stop(Next how, const std::string& what) {
  ending_ = how;
  problem_offset_ = pos_;
  problem_ = path_ + ": record " + std::to_string(index_) + " at byte " + std::to_string(pos_) + ": " + what;
  return how;
}

RecordingReader::Next RecordingReader::next(Record& out) {
  if (ending_) return *ending_;
  if (fd_ < 0) return stop(Next::kCorrupt, "not open");
  if (pos_ == size_) return stop(Next::kTruncated, "the file ends here without an end marker" + kept_records());

  Parsed r;
  const Check c = check_at(pos_, r);
  if (c == Check::kReadError) return stop(Next::kCorrupt, "read failed: " + read_error_);
  if (c == Check::kOk) {
    if (r.stream == kEndStream) {
      if (r.length != kEndPayloadBytes) {
        return stop(Next::kCorrupt, "malformed end marker (" + std::to_string(r.length) + " payload bytes)");
      }
      const std::uint64_t count = get_u64(r.payload);
      if (count != index_) {
        return stop(Next::kCorrupt, "the end marker counts " + std::to_string(count) + " records, the file holds " +
                                        std::to_string(index_));
      }
      const std::uint64_t end = pos_ + kRecordOverheadBytes + kEndPayloadBytes;
      if (end != size_) {
        return stop(Next::kCorrupt, std::to_string(size_ - end) + " bytes follow the end marker");
      }
      ending_ = Next::kEnd;
      return Next::kEnd;
    }
    out.stream = static_cast<Stream>(r.stream);
    out.t_ns = r.t_ns;
    out.bytes.assign(r.payload, r.payload + r.length);
    out.index = index_++;
    out.offset = pos_;
    pos_ += kRecordOverheadBytes + r.length;
    return Next::kRecord;
  }

  std::string what;
  switch (c) {
    case Check::kShort: what = "the file ends " + std::to_string(size_ - pos_) + " bytes into the record"; break;
    case Check::kBadMagic: what = "bad record magic"; break;
    case Check::kBadStream: what = "unknown stream " + std::to_string(r.stream); break;
    case Check::kPastEnd:
      what = "its length " + std::to_string(r.length) + " runs past the end of the file";
      break;
    default: what = "CRC mismatch"; break;
  }
  // A bad record with a whole valid record anywhere after it is damage; with none, a torn tail.
  const std::optional<std::uint64_t> resync = find_valid_record(pos_ + 1);
  if (!read_error_.empty()) return stop(Next::kCorrupt, "read failed: " + read_error_);
  if (resync) return stop(Next::kCorrupt, what + "; a valid record follows at byte " + std::to_string(*resync));
  return stop(Next::kTruncated, "cut off (" + what + ", and no valid record follows)" + kept_records());
}

bool read_all(const std::string& path, Header& header, std::vector<Record>& records, RecordingReader::Next& ending,
              std::string* problem) {
  records.clear();
  RecordingReader reader;
  if (!reader.open(path, problem)) {
    ending = RecordingReader::Next::kCorrupt;
    return false;
  }
  header = reader.header();
  Record r;
  while ((ending = reader.next(r)) == RecordingReader::Next::kRecord) records.push_back(std::move(r));
  set(problem, reader.problem());
  return ending != RecordingReader::Next::kCorrupt;
}

}  // namespace splam::host::record
