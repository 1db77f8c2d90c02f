#include "drivers/scip/scip_codec.hpp"

#include <algorithm>
#include <cstring>

namespace splam::drivers::scip {

namespace {

bool is_digit(char c) { return c >= '0' && c <= '9'; }
bool is_upper(char c) { return c >= 'A' && c <= 'Z'; }
bool is_printable(char c) { return c >= 0x20 && c <= 0x7E; }

bool parse_digits(std::string_view s, int* v) {
  if (s.empty()) return false;
  int r = 0;
  for (char c : s) {
    if (!is_digit(c)) return false;
    r = r * 10 + (c - '0');
  }
  *v = r;
  return true;
}

struct Writer {
  Request* r;
  bool ok = true;
  void put(char c) {
    if (r->size >= r->bytes.size()) { ok = false; return; }
    r->bytes[r->size++] = c;
  }
  void put(std::string_view s) { for (char c : s) put(c); }
  void digits(int v, int width) {
    char tmp[8];
    for (int i = width - 1; i >= 0; --i) { tmp[i] = static_cast<char>('0' + v % 10); v /= 10; }
    put(std::string_view(tmp, static_cast<std::size_t>(width)));
  }
  void tag(std::string_view t) {
    if (!t.empty()) { put(';'); put(t); }
  }
};

Command command_from(std::string_view two) {
  struct Entry { const char* name; Command c; };
  static constexpr Entry kTable[] = {
      {"VV", Command::kVV}, {"PP", Command::kPP}, {"II", Command::kII}, {"BM", Command::kBM},
      {"QT", Command::kQT}, {"RS", Command::kRS}, {"TM", Command::kTM}, {"SS", Command::kSS},
      {"CR", Command::kCR}, {"HS", Command::kHS}, {"DB", Command::kDB}, {"MD", Command::kMD},
      {"MS", Command::kMS}, {"GD", Command::kGD}, {"GS", Command::kGS},
  };
  for (const auto& e : kTable)
    if (two == e.name) return e.c;
  return Command::kUnknown;
}

// Splits block into lines (without LF); the block must end with the empty line.
std::size_t split_lines(std::string_view block, std::string_view* lines, std::size_t max_lines,
                        bool* overflow) {
  std::size_t n = 0, start = 0;
  *overflow = false;
  for (std::size_t i = 0; i < block.size(); ++i) {
    if (block[i] != '\n') continue;
    if (n == max_lines) { *overflow = true; return n; }
    lines[n++] = block.substr(start, i - start);
    start = i + 1;
  }
  return n;
}

bool line_sum_ok(std::string_view line_with_sum) {
  return line_with_sum.size() >= 2 &&
         checksum(line_with_sum.substr(0, line_with_sum.size() - 1)) == line_with_sum.back();
}

}  // namespace

char checksum(std::string_view bytes) {
  unsigned sum = 0;
  for (unsigned char c : bytes) sum += c;
  return static_cast<char>((sum & 0x3Fu) + 0x30u);
}

bool decode_chars(std::string_view chars, std::uint32_t* value) {
  if (chars.empty() || chars.size() > 4) return false;
  std::uint32_t v = 0;
  for (char c : chars) {
    if (c < 0x30 || c > 0x6F) return false;
    v = (v << 6) | static_cast<std::uint32_t>(c - 0x30);
  }
  *value = v;
  return true;
}

bool encode_chars(std::uint32_t value, std::size_t n, std::span<char> out) {
  if (n < 1 || n > 4 || out.size() < n) return false;
  if (n < 4 && value >= (1u << (6 * n))) return false;
  if (n == 4 && value >= (1u << 24)) return false;
  for (std::size_t i = 0; i < n; ++i) {
    const unsigned shift = static_cast<unsigned>(6 * (n - 1 - i));
    out[i] = static_cast<char>(((value >> shift) & 0x3Fu) + 0x30u);
  }
  return true;
}

std::string_view command_name(Command c) {
  switch (c) {
    case Command::kScip20: return "SCIP2.0";
    case Command::kVV: return "VV";
    case Command::kPP: return "PP";
    case Command::kII: return "II";
    case Command::kBM: return "BM";
    case Command::kQT: return "QT";
    case Command::kRS: return "RS";
    case Command::kTM: return "TM";
    case Command::kSS: return "SS";
    case Command::kCR: return "CR";
    case Command::kHS: return "HS";
    case Command::kDB: return "DB";
    case Command::kMD: return "MD";
    case Command::kMS: return "MS";
    case Command::kGD: return "GD";
    case Command::kGS: return "GS";
    case Command::kUnknown: break;
  }
  return "unknown";
}

bool is_scan_command(Command c) {
  return c == Command::kMD || c == Command::kMS || c == Command::kGD || c == Command::kGS;
}

std::size_t chars_per_value(Command c) {
  return (c == Command::kMS || c == Command::kGS) ? 2 : 3;
}

std::string_view encode_error_text(EncodeError e) {
  switch (e) {
    case EncodeError::kOk: return "ok";
    case EncodeError::kBadTag: return "tag longer than 16 chars or with chars SCIP does not allow";
    case EncodeError::kStepOutOfRange: return "step outside 0..9999";
    case EncodeError::kEndBeforeStart: return "end step before start step";
    case EncodeError::kBadCluster: return "cluster count outside 0..99";
    case EncodeError::kBadInterval: return "scan interval outside 0..9";
    case EncodeError::kBadCount: return "number of scans outside 0..99";
    case EncodeError::kBadArgument: return "command or mode not valid here";
  }
  return "?";
}

bool valid_tag(std::string_view tag) {
  if (tag.size() > kMaxTagChars) return false;
  for (char c : tag) {
    const bool ok = is_digit(c) || is_upper(c) || (c >= 'a' && c <= 'z') || c == ' ' || c == '.' ||
                    c == '_' || c == '+' || c == '@';
    if (!ok) return false;
  }
  return true;
}

EncodeError encode_simple(Command c, std::string_view tag, Request* out) {
  switch (c) {
    case Command::kScip20: case Command::kVV: case Command::kPP: case Command::kII:
    case Command::kBM: case Command::kQT: case Command::kRS: break;
    default: return EncodeError::kBadArgument;
  }
  if (!valid_tag(tag)) return EncodeError::kBadTag;
  *out = Request{};
  Writer w{out};
  w.put(command_name(c));
  w.tag(tag);
  w.put('\n');
  return w.ok ? EncodeError::kOk : EncodeError::kBadArgument;
}

EncodeError encode_tm(int mode, std::string_view tag, Request* out) {
  if (mode < 0 || mode > 2) return EncodeError::kBadArgument;
  if (!valid_tag(tag)) return EncodeError::kBadTag;
  *out = Request{};
  Writer w{out};
  w.put("TM");
  w.digits(mode, 1);
  w.tag(tag);
  w.put('\n');
  return w.ok ? EncodeError::kOk : EncodeError::kBadArgument;
}

namespace {
EncodeError check_range(int start, int end, int cluster) {
  if (start < 0 || start > 9999 || end < 0 || end > 9999) return EncodeError::kStepOutOfRange;
  if (end < start) return EncodeError::kEndBeforeStart;
  if (cluster < 0 || cluster > 99) return EncodeError::kBadCluster;
  return EncodeError::kOk;
}
}  // namespace

EncodeError encode_md(Command c, int start, int end, int cluster, int interval, int count,
                      std::string_view tag, Request* out) {
  if (c != Command::kMD && c != Command::kMS) return EncodeError::kBadArgument;
  if (auto e = check_range(start, end, cluster); e != EncodeError::kOk) return e;
  if (interval < 0 || interval > 9) return EncodeError::kBadInterval;
  if (count < 0 || count > 99) return EncodeError::kBadCount;
  if (!valid_tag(tag)) return EncodeError::kBadTag;
  *out = Request{};
  Writer w{out};
  w.put(command_name(c));
  w.digits(start, 4);
  w.digits(end, 4);
  w.digits(cluster, 2);
  w.digits(interval, 1);
  w.digits(count, 2);
  w.tag(tag);
  w.put('\n');
  return w.ok ? EncodeError::kOk : EncodeError::kBadArgument;
}

EncodeError encode_gd(Command c, int start, int end, int cluster, std::string_view tag, Request* out) {
  if (c != Command::kGD && c != Command::kGS) return EncodeError::kBadArgument;
  if (auto e = check_range(start, end, cluster); e != EncodeError::kOk) return e;
  if (!valid_tag(tag)) return EncodeError::kBadTag;
  *out = Request{};
  Writer w{out};
  w.put(command_name(c));
  w.digits(start, 4);
  w.digits(end, 4);
  w.digits(cluster, 2);
  w.tag(tag);
  w.put('\n');
  return w.ok ? EncodeError::kOk : EncodeError::kBadArgument;
}

int Status::number() const {
  if (single || !is_digit(c0) || !is_digit(c1)) return -1;
  return (c0 - '0') * 10 + (c1 - '0');
}

StatusKind classify_status(Command c, Status s) {
  if (s.single) return (c == Command::kScip20 && s.c0 == '0') ? StatusKind::kOk : StatusKind::kScip11;
  if (s.c0 == '0' && s.c1 >= 'A' && s.c1 <= 'I') {
    // Only in reply to SCIP2.0 does 0E mean "already in SCIP 2.0".
    return (c == Command::kScip20 && s.c1 == 'E') ? StatusKind::kAlreadyInState : StatusKind::kRejected;
  }
  const int n = s.number();
  if (n < 0) return StatusKind::kInvalid;
  if (n == 0) return StatusKind::kOk;
  if (n == 99) return (c == Command::kMD || c == Command::kMS) ? StatusKind::kScanFrame : StatusKind::kInvalid;
  if (n >= 1 && n <= 7) {
    const bool already = (c == Command::kBM && n == 2) || (c == Command::kTM && (n == 2 || n == 3)) ||
                         (c == Command::kSS && n == 3) || (c == Command::kCR && n == 3) ||
                         (c == Command::kHS && n == 2);
    return already ? StatusKind::kAlreadyInState : StatusKind::kParameterError;
  }
  if (n == 10) return StatusKind::kLaserOff;
  if (n >= 21 && n <= 49) return StatusKind::kVerifyStopped;
  if (n >= 50 && n <= 97) return StatusKind::kHardwareTrouble;
  if (n == 98) return StatusKind::kResumed;
  return StatusKind::kInvalid;
}

std::string_view status_kind_text(StatusKind k) {
  switch (k) {
    case StatusKind::kOk: return "ok";
    case StatusKind::kScanFrame: return "scan data frame";
    case StatusKind::kAlreadyInState: return "already in the requested state";
    case StatusKind::kParameterError: return "parameter error or command refused";
    case StatusKind::kLaserOff: return "laser is off";
    case StatusKind::kVerifyStopped: return "processing stopped to verify an error";
    case StatusKind::kHardwareTrouble: return "hardware trouble (laser or motor)";
    case StatusKind::kResumed: return "resumed after confirming normal laser operation";
    case StatusKind::kRejected: return "command rejected by the sensor (0A..0I)";
    case StatusKind::kScip11: return "sensor answered in SCIP 1.1";
    case StatusKind::kInvalid: return "invalid status";
  }
  return "?";
}

bool status_success(StatusKind k) {
  return k == StatusKind::kOk || k == StatusKind::kScanFrame || k == StatusKind::kAlreadyInState;
}

std::size_t ScanParams::value_count() const {
  if (end < start) return 0;
  const int c = std::max(cluster, 1);
  return static_cast<std::size_t>((end - start + 1 + c - 1) / c);
}

bool parse_echo(std::string_view line, Echo* out) {
  *out = Echo{};
  if (line.empty() || line.size() > 64) return false;
  for (char c : line)
    if (!is_printable(c)) return false;
  out->text = line;
  std::string_view body = line;
  if (const auto semi = line.find(';'); semi != std::string_view::npos) {
    out->tag = line.substr(semi + 1);
    body = line.substr(0, semi);
    out->tag_valid = valid_tag(out->tag);
  }
  if (body.size() < 2) {
    out->params = body;
    return true;  // kUnknown, not well formed: believable only with a rejection status
  }
  if (body.substr(0, 7) == "SCIP2.0") {
    out->command = Command::kScip20;
    out->params = body.substr(7);
    out->well_formed = out->params.empty();
    return true;
  }
  out->command = (is_upper(body[0]) && is_upper(body[1])) ? command_from(body.substr(0, 2)) : Command::kUnknown;
  out->params = body.substr(2);
  const auto p = out->params;
  if ((out->command == Command::kMD || out->command == Command::kMS) && p.size() == 13) {
    ScanParams s;
    out->has_scan_params = parse_digits(p.substr(0, 4), &s.start) && parse_digits(p.substr(4, 4), &s.end) &&
                           parse_digits(p.substr(8, 2), &s.cluster) && parse_digits(p.substr(10, 1), &s.interval) &&
                           parse_digits(p.substr(11, 2), &s.count);
    if (out->has_scan_params) out->scan = s;
  } else if ((out->command == Command::kGD || out->command == Command::kGS) && p.size() == 10) {
    ScanParams s;
    out->has_scan_params = parse_digits(p.substr(0, 4), &s.start) && parse_digits(p.substr(4, 4), &s.end) &&
                           parse_digits(p.substr(8, 2), &s.cluster);
    if (out->has_scan_params) out->scan = s;
  } else if (out->command == Command::kTM && p.size() == 1 && is_digit(p[0])) {
    out->tm_mode = p[0] - '0';
  }
  int ignored = 0;
  switch (out->command) {
    case Command::kMD: case Command::kMS: case Command::kGD: case Command::kGS:
      out->well_formed = out->has_scan_params; break;
    case Command::kTM: out->well_formed = out->tm_mode >= 0; break;
    case Command::kHS: out->well_formed = p.size() == 1 && parse_digits(p, &ignored); break;
    case Command::kCR: case Command::kDB: out->well_formed = p.size() == 2 && parse_digits(p, &ignored); break;
    case Command::kSS: out->well_formed = p.size() == 6 && parse_digits(p, &ignored); break;
    case Command::kUnknown: out->well_formed = false; break;
    default: out->well_formed = p.empty(); break;
  }
  return true;
}

std::string_view Reply::value(std::string_view key) const {
  for (std::size_t i = 0; i < line_count; ++i) {
    const auto l = lines[i];
    if (l.size() > key.size() && l.substr(0, key.size()) == key && l[key.size()] == ':') {
      auto v = l.substr(key.size() + 1);
      if (!v.empty() && v.back() == ';') v.remove_suffix(1);
      return v;
    }
  }
  return {};
}

std::string_view reply_error_text(ReplyError e) {
  switch (e) {
    case ReplyError::kOk: return "ok";
    case ReplyError::kNoEcho: return "first line is not a command echo";
    case ReplyError::kBadStatus: return "malformed status line";
    case ReplyError::kStatusChecksum: return "status line checksum mismatch";
    case ReplyError::kLineChecksum: return "data line checksum mismatch";
    case ReplyError::kBadTimestamp: return "malformed timestamp line";
    case ReplyError::kBadLength: return "scan data length does not match the echo";
    case ReplyError::kUnexpectedLines: return "lines where the reply has none";
    case ReplyError::kBadKeyValue: return "malformed key:value line";
    case ReplyError::kTooManyLines: return "too many lines";
  }
  return "?";
}

ReplyError parse_reply(std::string_view block, Reply* out) {
  if (block.size() < 2 || block[block.size() - 1] != '\n' || block[block.size() - 2] != '\n')
    return ReplyError::kNoEcho;
  std::array<std::string_view, kMaxReplyLines + 3> lines;
  bool overflow = false;
  // The final "\n\n" yields one empty line after the last data line: drop it.
  std::size_t n = split_lines(block, lines.data(), lines.size(), &overflow);
  if (overflow) return ReplyError::kTooManyLines;
  if (n < 2 || !lines[n - 1].empty()) return ReplyError::kBadStatus;
  --n;
  for (std::size_t i = 0; i < n; ++i)
    if (lines[i].empty()) return ReplyError::kUnexpectedLines;  // an empty line ends a reply

  Reply& r = *out;
  r = Reply{};
  r.raw_bytes = block.size();
  if (!parse_echo(lines[0], &r.echo)) return ReplyError::kNoEcho;

  const auto st = lines[1];
  if (st.size() == 3) {
    if (!((is_digit(st[0]) || is_upper(st[0])) && (is_digit(st[1]) || is_upper(st[1]))))
      return ReplyError::kBadStatus;
    if (checksum(st.substr(0, 2)) != st[2]) return ReplyError::kStatusChecksum;
    r.status = Status{st[0], st[1], false};
  } else if (st.size() == 1 && r.echo.command == Command::kScip20 && st[0] == '0') {
    r.status = Status{st[0], 0, true};
  } else {
    return ReplyError::kBadStatus;
  }
  r.kind = classify_status(r.echo.command, r.status);
  // An echo of a command we do not know is only believable with a rejection status.
  if (r.echo.command == Command::kUnknown && r.kind != StatusKind::kRejected) return ReplyError::kNoEcho;
  if (!r.echo.well_formed && r.kind != StatusKind::kRejected && r.kind != StatusKind::kParameterError)
    return ReplyError::kNoEcho;
  if (!r.echo.tag_valid && r.kind != StatusKind::kRejected) return ReplyError::kNoEcho;
  if (r.kind == StatusKind::kInvalid) return ReplyError::kBadStatus;

  const Command c = r.echo.command;
  std::size_t next = 2;
  const bool scan_frame = is_scan_command(c) &&
                          (((c == Command::kMD || c == Command::kMS) && r.kind == StatusKind::kScanFrame) ||
                           ((c == Command::kGD || c == Command::kGS) && r.kind == StatusKind::kOk));
  const bool tm_time = c == Command::kTM && r.echo.tm_mode == 1 && r.kind == StatusKind::kOk;
  if (scan_frame || tm_time) {
    if (next >= n) return ReplyError::kBadTimestamp;
    const auto ts = lines[next++];
    if (ts.size() != 5) return ReplyError::kBadTimestamp;
    if (!line_sum_ok(ts)) return ReplyError::kLineChecksum;
    if (!decode_chars(ts.substr(0, 4), &r.timestamp_ms)) return ReplyError::kBadTimestamp;
    r.has_timestamp = true;
  }
  if (scan_frame) {
    if (!r.echo.has_scan_params) return ReplyError::kNoEcho;
    const std::size_t want = r.echo.scan.value_count() * chars_per_value(c);
    std::size_t got = 0;
    for (std::size_t i = next; i < n; ++i) {
      const auto l = lines[i];
      if (l.size() < 2 || l.size() > kDataCharsPerLine + 1) return ReplyError::kBadLength;
      if (i + 1 < n && l.size() != kDataCharsPerLine + 1) return ReplyError::kBadLength;
      if (!line_sum_ok(l)) return ReplyError::kLineChecksum;
      r.lines[r.line_count++] = l.substr(0, l.size() - 1);
      got += l.size() - 1;
    }
    if (got != want || want == 0) return ReplyError::kBadLength;
    return ReplyError::kOk;
  }
  const bool key_values = (c == Command::kVV || c == Command::kPP || c == Command::kII) &&
                          r.kind == StatusKind::kOk;
  if (key_values) {
    for (std::size_t i = next; i < n; ++i) {
      const auto l = lines[i];
      // KEY:value;S where the sum covers KEY:value (the ';' excluded).
      if (l.size() < 4 || l[l.size() - 2] != ';' || l.find(':') == std::string_view::npos)
        return ReplyError::kBadKeyValue;
      if (checksum(l.substr(0, l.size() - 2)) != l.back()) return ReplyError::kLineChecksum;
      r.lines[r.line_count++] = l.substr(0, l.size() - 1);
    }
    return r.line_count > 0 ? ReplyError::kOk : ReplyError::kBadKeyValue;
  }
  if (next != n) return ReplyError::kUnexpectedLines;
  return ReplyError::kOk;
}

std::size_t decode_scan_values(const Reply& reply, std::span<std::uint32_t> out) {
  if (!is_scan_command(reply.echo.command) || !reply.echo.has_scan_params) return 0;
  const std::size_t cpv = chars_per_value(reply.echo.command);
  const std::size_t want = reply.echo.scan.value_count();
  if (out.size() < want) return 0;
  std::size_t count = 0, k = 0;
  std::uint32_t v = 0;
  for (std::size_t i = 0; i < reply.line_count; ++i) {
    for (char ch : reply.lines[i]) {
      const auto b = static_cast<unsigned char>(ch);
      if (b < 0x30 || b > 0x6F) return 0;
      v = (v << 6) | (b - 0x30u);
      if (++k == cpv) {
        if (count == want) return 0;
        out[count++] = v;
        v = 0;
        k = 0;
      }
    }
  }
  return (k == 0 && count == want) ? count : 0;
}

void ReplyParser::reset() { len_ = 0; }

bool ReplyParser::finish_block(Reply* reply) {
  const std::string_view block(buf_.data(), len_);
  bool checksum_seen = false;
  std::size_t start = 0, skipped = 0;
  while (start < block.size()) {
    const ReplyError e = parse_reply(block.substr(start), reply);
    if (e == ReplyError::kOk) {
      ++counters_.replies;
      counters_.garbage_lines += skipped;
      return true;
    }
    if (e == ReplyError::kStatusChecksum || e == ReplyError::kLineChecksum) checksum_seen = true;
    // Resync: try again from the next line, in case garbage preceded the echo.
    const auto lf = block.find('\n', start);
    if (lf == std::string_view::npos) break;
    start = lf + 1;
    ++skipped;
  }
  if (checksum_seen) ++counters_.checksum_errors;
  else ++counters_.malformed;
  return false;
}

std::size_t ReplyParser::push(std::span<const char> bytes, Reply* reply, bool* got_reply) {
  *got_reply = false;
  for (std::size_t i = 0; i < bytes.size(); ++i) {
    const char c = bytes[i];
    if (len_ == 0 && c == '\n') continue;  // stray empty line between replies
    if (len_ == buf_.size()) {
      // Over-long: keep only a short unfinished last line, which may be the next echo.
      ++counters_.overflows;
      const std::string_view held(buf_.data(), len_);
      const auto lf = held.rfind('\n');
      const std::size_t keep = (lf == std::string_view::npos) ? 0 : len_ - (lf + 1);
      if (keep > 0 && keep < buf_.size() / 2) std::memmove(buf_.data(), buf_.data() + lf + 1, keep);
      len_ = (keep < buf_.size() / 2) ? keep : 0;
      if (len_ == 0 && c == '\n') continue;
    }
    buf_[len_++] = c;
    if (c == '\n' && len_ >= 2 && buf_[len_ - 2] == '\n') {
      const bool ok = finish_block(reply);
      len_ = 0;
      if (ok) {
        *got_reply = true;
        return i + 1;
      }
    }
  }
  return bytes.size();
}

}  // namespace splam::drivers::scip
