#pragma once
// SCIP 2.0 (Hokuyo URG-04LX) codec: request encoding, reply validation and value decoding.
// Pure: no I/O, no heap. Requests go into a fixed buffer; replies are views into the parser's
// buffer, valid until the parser is fed again. Facts from ../shared/protocols/SCIP2.md.
#include <array>
#include <cstddef>
#include <cstdint>
#include <span>
#include <string_view>

namespace splam::drivers::scip {

/// The longest legal reply: an MD/GD frame over all 769 steps (2307 chars in 37 lines of 66 bytes)
/// plus echo, status and timestamp is ~2.5 kB; anything longer is garbage and dropped.
inline constexpr std::size_t kMaxReplyBytes = 4096;
/// Lines in one reply (37 data lines + echo/status/timestamp at most for this sensor).
inline constexpr std::size_t kMaxReplyLines = 64;
inline constexpr std::size_t kMaxTagChars = 16;
inline constexpr std::size_t kDataCharsPerLine = 64;
inline constexpr std::uint32_t kTimestampModulus = 1u << 24;  // 24-bit ms counter

/// The checksum char of a line: low 6 bits of the byte sum, plus 0x30.
char checksum(std::string_view bytes);

/// Decodes SCIP's 6-bit character encoding (2, 3 or 4 chars, most significant first). Returns
/// false for chars outside 0x30..0x6F or a length outside 1..4.
bool decode_chars(std::string_view chars, std::uint32_t* value);
/// Encodes value into n chars (n in 1..4); value must fit in 6n bits.
bool encode_chars(std::uint32_t value, std::size_t n, std::span<char> out);

enum class Command : std::uint8_t {
  kUnknown, kScip20, kVV, kPP, kII, kBM, kQT, kRS, kTM, kSS, kCR, kHS, kDB, kMD, kMS, kGD, kGS,
};
std::string_view command_name(Command c);
bool is_scan_command(Command c);  // MD, MS, GD, GS
/// Chars per value of a scan command: 3 for MD/GD, 2 for MS/GS.
std::size_t chars_per_value(Command c);

/// A request ready to send, LF included.
struct Request {
  std::array<char, 48> bytes{};
  std::uint8_t size = 0;
  std::string_view text() const { return {bytes.data(), size}; }
};

enum class EncodeError : std::uint8_t {
  kOk, kBadTag, kStepOutOfRange, kEndBeforeStart, kBadCluster, kBadInterval, kBadCount, kBadArgument,
};
std::string_view encode_error_text(EncodeError e);

/// Tag: up to 16 chars of letters, digits, space and ". _ + @" (without the leading ';'); empty = none.
bool valid_tag(std::string_view tag);

/// SCIP2.0, VV, PP, II, BM, QT, RS (commands without parameters).
EncodeError encode_simple(Command c, std::string_view tag, Request* out);
/// TM0 (adjust mode on), TM1 (time request), TM2 (adjust mode off).
EncodeError encode_tm(int mode, std::string_view tag, Request* out);
/// MD/MS: steps start..end (0..9999, end >= start), cluster 0..99, interval 0..9, count 0..99 (0 = until QT).
EncodeError encode_md(Command c, int start, int end, int cluster, int interval, int count,
                      std::string_view tag, Request* out);
/// GD/GS: steps start..end, cluster 0..99.
EncodeError encode_gd(Command c, int start, int end, int cluster, std::string_view tag, Request* out);

/// The two status chars. The SCIP2.0 switch reply has one char and no sum ("0"); the parser
/// accepts a one-char status only there, so random bytes cannot pass for SCIP 1.1 replies.
struct Status {
  char c0 = 0, c1 = 0;
  bool single = false;
  bool operator==(const Status&) const = default;
  /// 0..99 for two digits, -1 otherwise.
  int number() const;
};

/// What a status means to a caller; command-specific where the spec makes it so.
enum class StatusKind : std::uint8_t {
  kOk,               // 00 (and the single "0" of the SCIP2.0 switch)
  kScanFrame,        // 99: an MD/MS data frame
  kAlreadyInState,   // SCIP2.0 0E, BM 02, TM0 02, TM2 03, SS 03, CR 03, HS 02: nothing to do
  kParameterError,   // 01..07 otherwise: a bad parameter or command-specific refusal
  kLaserOff,         // 10 (GD/GS while the laser is off)
  kVerifyStopped,    // 21..49: processing stopped to verify an error
  kHardwareTrouble,  // 50..97 (laser, motor ...)
  kResumed,          // 98: resumed after confirming normal laser operation
  kRejected,         // 0A..0I: command rejected (unknown, buffer, params, tag, update mode)
  kScip11,           // a one-char status other than the SCIP2.0 switch: sensor in SCIP 1.1
  kInvalid,          // anything else
};
StatusKind classify_status(Command c, Status s);
std::string_view status_kind_text(StatusKind k);
/// True for kOk, kScanFrame and kAlreadyInState: the command had the effect asked for.
bool status_success(StatusKind k);

/// The parameters carried by an MD/MS/GD/GS echo (for MD/MS frames `count` is the remaining scans).
struct ScanParams {
  int start = 0, end = 0, cluster = 0, interval = 0, count = 0;
  /// Values in one frame: ceil((end - start + 1) / max(cluster, 1)).
  std::size_t value_count() const;
};

/// Splits an echo line into command, parameters and tag. Returns false if it is not a plausible
/// echo (non-printable chars, too long, malformed tag, scan parameters not numeric).
struct Echo {
  Command command = Command::kUnknown;
  std::string_view text;    // the whole echo line
  std::string_view params;  // between the command and the ';'
  std::string_view tag;     // after the ';' (empty if none)
  ScanParams scan;          // valid when has_scan_params
  bool has_scan_params = false;
  int tm_mode = -1;         // TM0/1/2
  bool tag_valid = true;    // false: the tag breaks SCIP's rules (only a 0G/0H reply echoes that)
  /// Parameters have exactly the command's format (MD 13 digits, GD 10, TM/HS 1, CR/DB 2, SS 6,
  /// none for the rest). Only a parameter-error or rejection reply may echo anything else.
  bool well_formed = false;
};
bool parse_echo(std::string_view line, Echo* out);

/// One whole, checked reply. Views point into the parser's buffer.
struct Reply {
  Echo echo;
  Status status;
  StatusKind kind = StatusKind::kInvalid;
  bool has_timestamp = false;
  std::uint32_t timestamp_ms = 0;  // raw 24-bit counter (MD/MS/GD/GS frames and TM1)
  /// Data lines after the status (and timestamp) line, each without its sum char and LF:
  /// key:value lines of VV/PP/II (';' included), or the encoded range chars of a scan frame.
  std::array<std::string_view, kMaxReplyLines> lines{};
  std::size_t line_count = 0;
  std::size_t raw_bytes = 0;  // length of the reply on the wire

  /// VV/PP/II value of KEY (e.g. "SERI"), without the ';'; empty view if absent.
  std::string_view value(std::string_view key) const;
};

enum class ReplyError : std::uint8_t {
  kOk, kNoEcho, kBadStatus, kStatusChecksum, kLineChecksum, kBadTimestamp, kBadLength,
  kUnexpectedLines, kBadKeyValue, kTooManyLines,
};
std::string_view reply_error_text(ReplyError e);

/// Validates one complete reply block (from the echo through the terminating empty line, "\n\n"
/// included). Every checksum is checked; scan frames must hold exactly the values their echo asks for.
ReplyError parse_reply(std::string_view block, Reply* out);

/// Decodes the values of a scan frame, joining lines (values straddle 64-char lines). out must hold
/// reply.echo.scan.value_count() values. Returns the count written, or 0 on a malformed frame.
std::size_t decode_scan_values(const Reply& reply, std::span<std::uint32_t> out);

/// Streaming parser: any bytes in, whole checked replies out. The state is this object (owned by
/// the caller, no heap). A reply failing a check is dropped and counted; the parser resyncs at the
/// next echo line it can validate; bytes beyond kMaxReplyBytes without an end are dropped.
class ReplyParser {
 public:
  struct Counters {
    std::uint64_t replies = 0;
    std::uint64_t checksum_errors = 0;   // replies dropped for a bad status/line/timestamp sum
    std::uint64_t malformed = 0;         // replies dropped for any other failed check
    std::uint64_t overflows = 0;         // over-long blocks dropped
    std::uint64_t garbage_lines = 0;     // lines skipped before a valid echo
  };

  /// [rt] Consumes bytes until one reply completes (then *reply is set and *got_reply true) or the
  /// input ends. Returns the number of bytes consumed; call again with the rest. The reply stays
  /// valid until the next call.
  std::size_t push(std::span<const char> bytes, Reply* reply, bool* got_reply);
  /// Forgets any unfinished reply (the counters stay).
  void reset();
  const Counters& counters() const { return counters_; }
  /// Bytes of an unfinished reply held.
  std::size_t pending_bytes() const { return len_; }

 private:
  bool finish_block(Reply* reply);

  std::array<char, kMaxReplyBytes> buf_{};
  std::size_t len_ = 0;
  Counters counters_{};
};

}  // namespace splam::drivers::scip
