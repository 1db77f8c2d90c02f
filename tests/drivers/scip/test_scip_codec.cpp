#include <catch2/catch.hpp>

#include <fstream>
#include <iterator>
#include <random>
#include <string>
#include <vector>

#include "drivers/scip/scip_codec.hpp"
#include "rt/alloc_counter.hpp"
#include "tests/support/shared_data.hpp"

using namespace splam::drivers::scip;

namespace {

// Golden replies of a real Classic URG-04LX (../shared/protocols/SCIP2.md §1.6), byte for byte.
const std::string kRealVV =
    "VV\n00P\n"
    "VEND:Hokuyo Automatic Co.,Ltd.;[\n"
    "PROD:SOKUIKI Sensor URG-04LX;[\n"
    "FIRM:3.1.00(18/Jan./2007);`\n"
    "PROT:SCIP 2.0;N\n"
    "SERI:H0614967;V\n\n";
const std::string kRealPP =
    "PP\n00P\n"
    "MODL:URG-04LX(Hokuyo Automatic Co.,Ltd.);N\n"
    "DMIN:20;4\n"
    "DMAX:5600;_\n"
    "ARES:1024;\\\n"
    "AMIN:44;7\n"
    "AMAX:725;o\n"
    "AFRT:384;6\n"
    "SCAN:600;e\n\n";
const std::string kRealII =
    "II\n00P\n"
    "MODL:URG-04LX(Hokuyo Automatic Co.,Ltd.);N\n"
    "LASR:OFF;7\n"
    "SCSP:Initial(600[rpm])<-Default setting by user;A\n"
    "MESM:IDLE;:\n"
    "SBPS:19200[bps]<-Default setting by user;A\n"
    "TIME:081615;N\n"
    "STAT:Sensor works well.;8\n\n";

std::string read_capture() {
  const auto path = splam::test::shared_file_or_skip("scip/urg04lx-ug01-gd-0044-0725-01.bin");
  std::ifstream f(path, std::ios::binary);
  return std::string(std::istreambuf_iterator<char>(f), {});
}

// The test's own frame builder (independent of the parser): echo, status, timestamp, 64-char lines.
std::string line_with_sum(const std::string& s) { return s + checksum(s) + "\n"; }
std::string status_line(const char* st) { return line_with_sum(st); }
std::string enc(std::uint32_t v, std::size_t n) {
  std::string s(n, '0');
  for (std::size_t i = 0; i < n; ++i) s[n - 1 - i] = static_cast<char>(((v >> (6 * i)) & 0x3F) + 0x30);
  return s;
}
std::string scan_frame(const std::string& echo, const char* st, std::uint32_t ts,
                       const std::vector<std::uint32_t>& values, std::size_t cpv) {
  std::string out = echo + "\n" + status_line(st) + line_with_sum(enc(ts, 4));
  std::string data;
  for (auto v : values) data += enc(v, cpv);
  for (std::size_t i = 0; i < data.size(); i += 64) out += line_with_sum(data.substr(i, 64));
  return out + "\n";
}

std::vector<Reply> parse_all(ReplyParser& p, const std::string& bytes, std::vector<std::string>* echoes,
                             std::size_t chunk = 1 << 20) {
  std::vector<Reply> out;
  std::size_t pos = 0;
  while (pos < bytes.size()) {
    const std::size_t n = std::min(chunk, bytes.size() - pos);
    std::span<const char> in(bytes.data() + pos, n);
    std::size_t used = 0;
    while (used < in.size()) {
      Reply r;
      bool got = false;
      used += p.push(in.subspan(used), &r, &got);
      if (got) {
        out.push_back(r);
        if (echoes) echoes->emplace_back(r.echo.text);
      }
    }
    pos += n;
  }
  return out;
}

}  // namespace

TEST_CASE("checksums and encodings match the specification examples", "[scip]") {
  CHECK(checksum("00") == 'P');
  CHECK(checksum("99") == 'b');
  CHECK(checksum("0E") == 'e');
  CHECK(checksum("02") == 'R');
  CHECK(checksum("Hokuyo") == 'o');
  std::uint32_t v = 0;
  REQUIRE(decode_chars("CB", &v));
  CHECK(v == 1234u);
  REQUIRE(decode_chars("1Dh", &v));
  CHECK(v == 5432u);
  REQUIRE(decode_chars("m2@0", &v));
  CHECK(v == 16000000u);
  REQUIRE(decode_chars("ZR3h", &v));
  CHECK(v == 11149560u);
  CHECK_FALSE(decode_chars("0p", &v));   // 'p' is above 0x6F
  CHECK_FALSE(decode_chars("/0", &v));   // below 0x30
  CHECK_FALSE(decode_chars("00000", &v));
  char out[4];
  REQUIRE(encode_chars(5432, 3, out));
  CHECK(std::string(out, 3) == "1Dh");
  CHECK_FALSE(encode_chars(4096, 2, out));
}

TEST_CASE("2, 3 and 4 char encodings round trip", "[scip]") {
  std::mt19937 rng(7);
  for (std::size_t n = 1; n <= 4; ++n) {
    const std::uint32_t limit = 1u << (6 * n);
    for (int i = 0; i < 2000; ++i) {
      const std::uint32_t v = rng() % limit;
      char buf[4];
      REQUIRE(encode_chars(v, n, buf));
      std::uint32_t back = 0;
      REQUIRE(decode_chars(std::string_view(buf, n), &back));
      REQUIRE(back == v);
    }
  }
}

TEST_CASE("the real URG-04LX-UG01 GD capture decodes to 682 values, 85 error codes", "[scip]") {
  const std::string bytes = read_capture();
  REQUIRE(bytes.size() == 2134u);
  Reply r;
  REQUIRE(parse_reply(bytes, &r) == ReplyError::kOk);
  CHECK(r.echo.command == Command::kGD);
  CHECK(r.echo.scan.start == 44);
  CHECK(r.echo.scan.end == 725);
  CHECK(r.echo.scan.cluster == 1);
  CHECK(r.kind == StatusKind::kOk);
  REQUIRE(r.has_timestamp);
  CHECK(r.timestamp_ms == 11149560u);
  CHECK(r.line_count == 32u);
  std::vector<std::uint32_t> values(r.echo.scan.value_count());
  REQUIRE(values.size() == 682u);
  REQUIRE(decode_scan_values(r, values) == 682u);
  int errors = 0, others = 0;
  for (auto v : values) {
    if (v < 20) {
      ++errors;
      if (v != 0 && v != 6 && v != 7) ++others;
    }
    CHECK(v <= 5600u);
  }
  CHECK(errors == 85);
  CHECK(others == 0);

  // The streaming parser gives the same reply, fed byte by byte.
  ReplyParser p;
  auto replies = parse_all(p, bytes, nullptr, 1);
  REQUIRE(replies.size() == 1u);
  CHECK(replies[0].timestamp_ms == 11149560u);
  CHECK(p.counters().checksum_errors == 0u);
}

TEST_CASE("a single corrupted byte in the real capture is caught by its line checksum", "[scip]") {
  std::string bytes = read_capture();
  Reply r;
  int caught = 0, tried = 0;
  // The echo line has no sum (the client compares it with what it sent): start after it.
  for (std::size_t i = bytes.find('\n') + 1; i < bytes.size(); ++i) {
    if (bytes[i] == '\n') continue;
    std::string bad = bytes;
    bad[i] = static_cast<char>(bad[i] ^ 0x01);  // changes the low bits, so the sum must notice
    ++tried;
    if (parse_reply(bad, &r) != ReplyError::kOk) ++caught;
  }
  CHECK(tried == 2134 - 13 - 35);  // minus the echo line and 35 LFs
  CHECK(caught == tried);
}

TEST_CASE("the real VV, PP and II replies parse with their checksums", "[scip]") {
  Reply r;
  REQUIRE(parse_reply(kRealVV, &r) == ReplyError::kOk);
  CHECK(r.echo.command == Command::kVV);
  CHECK(r.line_count == 5u);
  CHECK(r.value("SERI") == "H0614967");
  CHECK(r.value("FIRM") == "3.1.00(18/Jan./2007)");
  CHECK(r.value("PROT") == "SCIP 2.0");
  CHECK(r.value("NOPE").empty());

  REQUIRE(parse_reply(kRealPP, &r) == ReplyError::kOk);
  CHECK(r.line_count == 8u);
  CHECK(r.value("AMIN") == "44");
  CHECK(r.value("AMAX") == "725");
  CHECK(r.value("AFRT") == "384");
  CHECK(r.value("ARES") == "1024");
  CHECK(r.value("DMAX") == "5600");
  CHECK(r.value("SCAN") == "600");

  REQUIRE(parse_reply(kRealII, &r) == ReplyError::kOk);
  CHECK(r.line_count == 7u);
  CHECK(r.value("STAT") == "Sensor works well.");
  CHECK(r.value("SCSP") == "Initial(600[rpm])<-Default setting by user");

  // The sum excludes the ';': including it must fail.
  std::string with_semicolon = "VV\n00P\nSERI:H0614967;";
  with_semicolon += checksum("SERI:H0614967;");
  with_semicolon += "\n\n";
  CHECK(parse_reply(with_semicolon, &r) == ReplyError::kLineChecksum);
}

TEST_CASE("every status has its meaning", "[scip]") {
  auto k = [](Command c, const char* s) { return classify_status(c, Status{s[0], s[1], false}); };
  CHECK(k(Command::kVV, "00") == StatusKind::kOk);
  CHECK(k(Command::kMD, "99") == StatusKind::kScanFrame);
  CHECK(k(Command::kGD, "99") == StatusKind::kInvalid);
  CHECK(k(Command::kScip20, "0E") == StatusKind::kAlreadyInState);
  CHECK(classify_status(Command::kScip20, Status{'0', 0, true}) == StatusKind::kOk);
  CHECK(classify_status(Command::kQT, Status{'E', 0, true}) == StatusKind::kScip11);
  CHECK(k(Command::kBM, "02") == StatusKind::kAlreadyInState);
  CHECK(k(Command::kBM, "01") == StatusKind::kParameterError);
  for (const char* s : {"01", "02", "03", "04", "05", "06", "07"})
    CHECK(k(Command::kMD, s) == StatusKind::kParameterError);
  CHECK(k(Command::kGD, "10") == StatusKind::kLaserOff);
  for (int n = 21; n <= 49; ++n) {
    const char s[3] = {static_cast<char>('0' + n / 10), static_cast<char>('0' + n % 10), 0};
    CHECK(k(Command::kMD, s) == StatusKind::kVerifyStopped);
  }
  for (int n = 50; n <= 97; ++n) {
    const char s[3] = {static_cast<char>('0' + n / 10), static_cast<char>('0' + n % 10), 0};
    CHECK(k(Command::kMD, s) == StatusKind::kHardwareTrouble);
    CHECK_FALSE(status_success(k(Command::kMD, s)));
  }
  CHECK(k(Command::kMD, "98") == StatusKind::kResumed);
  // Letter statuses are errors, never success, for every command but the SCIP2.0/0E case.
  for (char c1 = 'A'; c1 <= 'I'; ++c1) {
    const char s[3] = {'0', c1, 0};
    for (Command c : {Command::kVV, Command::kMD, Command::kGD, Command::kBM, Command::kQT, Command::kUnknown}) {
      CHECK(k(c, s) == StatusKind::kRejected);
      CHECK_FALSE(status_success(k(c, s)));
    }
  }
  CHECK(k(Command::kScip20, "0D") == StatusKind::kRejected);
  CHECK(k(Command::kMD, "1A") == StatusKind::kInvalid);
}

TEST_CASE("requests encode with parameters and tags and their echoes parse back", "[scip]") {
  Request rq;
  REQUIRE(encode_simple(Command::kScip20, "", &rq) == EncodeError::kOk);
  CHECK(rq.text() == "SCIP2.0\n");
  REQUIRE(encode_simple(Command::kVV, "abc", &rq) == EncodeError::kOk);
  CHECK(rq.text() == "VV;abc\n");
  for (Command c : {Command::kPP, Command::kII, Command::kBM, Command::kQT, Command::kRS}) {
    REQUIRE(encode_simple(c, "", &rq) == EncodeError::kOk);
    CHECK(rq.text() == std::string(command_name(c)) + "\n");
  }
  REQUIRE(encode_tm(1, "", &rq) == EncodeError::kOk);
  CHECK(rq.text() == "TM1\n");
  CHECK(encode_tm(3, "", &rq) == EncodeError::kBadArgument);
  REQUIRE(encode_md(Command::kMD, 44, 725, 1, 0, 0, "", &rq) == EncodeError::kOk);
  CHECK(rq.text() == "MD0044072501000\n");
  REQUIRE(encode_md(Command::kMS, 0, 768, 99, 9, 99, "x_1.@+ Z", &rq) == EncodeError::kOk);
  CHECK(rq.text() == "MS0000076899999;x_1.@+ Z\n");
  REQUIRE(encode_gd(Command::kGD, 44, 725, 1, "", &rq) == EncodeError::kOk);
  CHECK(rq.text() == "GD0044072501\n");
  CHECK(encode_md(Command::kMD, 10, 5, 1, 0, 0, "", &rq) == EncodeError::kEndBeforeStart);
  CHECK(encode_md(Command::kMD, 0, 10000, 1, 0, 0, "", &rq) == EncodeError::kStepOutOfRange);
  CHECK(encode_md(Command::kMD, 0, 10, 100, 0, 0, "", &rq) == EncodeError::kBadCluster);
  CHECK(encode_md(Command::kMD, 0, 10, 1, 10, 0, "", &rq) == EncodeError::kBadInterval);
  CHECK(encode_md(Command::kMD, 0, 10, 1, 0, 100, "", &rq) == EncodeError::kBadCount);
  CHECK(encode_md(Command::kMD, 0, 10, 1, 0, 0, "12345678901234567", &rq) == EncodeError::kBadTag);
  CHECK(encode_simple(Command::kVV, "a;b", &rq) == EncodeError::kBadTag);
  CHECK(encode_gd(Command::kMD, 0, 10, 1, "", &rq) == EncodeError::kBadArgument);

  std::mt19937 rng(3);
  for (int i = 0; i < 500; ++i) {
    const int s = static_cast<int>(rng() % 769), e = s + static_cast<int>(rng() % (769 - s));
    const int cl = static_cast<int>(rng() % 100), iv = static_cast<int>(rng() % 10);
    const int n = static_cast<int>(rng() % 100);
    REQUIRE(encode_md(Command::kMD, s, e, cl, iv, n, "t", &rq) == EncodeError::kOk);
    Echo echo;
    auto text = rq.text();
    text.remove_suffix(1);
    REQUIRE(parse_echo(text, &echo));
    REQUIRE(echo.has_scan_params);
    CHECK(echo.scan.start == s);
    CHECK(echo.scan.end == e);
    CHECK(echo.scan.cluster == cl);
    CHECK(echo.scan.interval == iv);
    CHECK(echo.scan.count == n);
    CHECK(echo.tag == "t");
  }
}

TEST_CASE("MD/MS frames round trip with remaining scans, clusters and 2-char values", "[scip]") {
  std::mt19937 rng(11);
  for (int trial = 0; trial < 200; ++trial) {
    const bool two = trial % 2 == 1;
    const int s = static_cast<int>(rng() % 700), e = s + 1 + static_cast<int>(rng() % (768 - s));
    const int cl = static_cast<int>(rng() % 5);
    const int remaining = static_cast<int>(rng() % 100);
    char echo[32];
    std::snprintf(echo, sizeof echo, "%s%04d%04d%02d0%02d", two ? "MS" : "MD", s, e, cl, remaining);
    ScanParams sp{s, e, cl, 0, remaining};
    std::vector<std::uint32_t> values(sp.value_count());
    for (auto& v : values) v = rng() % (two ? 4096 : 5601);
    const std::uint32_t ts = rng() % (1u << 24);
    const std::string frame = scan_frame(echo, "99", ts, values, two ? 2 : 3);
    Reply r;
    REQUIRE(parse_reply(frame, &r) == ReplyError::kOk);
    CHECK(r.kind == StatusKind::kScanFrame);
    CHECK(r.echo.scan.count == remaining);
    CHECK(r.timestamp_ms == ts);
    std::vector<std::uint32_t> back(values.size());
    REQUIRE(decode_scan_values(r, back) == values.size());
    CHECK(back == values);
  }
  // A frame one value short of what its echo asks for is malformed.
  std::vector<std::uint32_t> v(681, 1000);
  Reply r;
  CHECK(parse_reply(scan_frame("MD0044072501000", "99", 5, v, 3), &r) == ReplyError::kBadLength);
}

TEST_CASE("every reply split at every byte parses the same", "[scip]") {
  std::vector<std::string> replies = {kRealVV, kRealPP, kRealII, "SCIP2.0\n0\n\n", "SCIP2.0\n0Ee\n\n",
                                      "BM\n02R\n\n", "QT\n00P\n\n", "MD0044072501000\n00P\n\n",
                                      "TM1\n00P\n" + line_with_sum(enc(123456, 4)) + "\n"};
  std::vector<std::uint32_t> v(682);
  for (std::size_t i = 0; i < v.size(); ++i) v[i] = static_cast<std::uint32_t>(i * 7 % 5600);
  replies.push_back(scan_frame("MD0044072501000", "99", 4242, v, 3));
  replies.push_back(scan_frame("GS0044072502", "00", 77, std::vector<std::uint32_t>(341, 4095), 2));
  for (const auto& rep : replies) {
    Reply whole;
    REQUIRE(parse_reply(rep, &whole) == ReplyError::kOk);
    for (std::size_t cut = 0; cut <= rep.size(); ++cut) {
      ReplyParser p;
      Reply r;
      bool got = false;
      std::size_t used = p.push(std::span<const char>(rep.data(), cut), &r, &got);
      REQUIRE(used == cut);
      if (cut < rep.size()) REQUIRE_FALSE(got);
      if (!got) {
        used = p.push(std::span<const char>(rep.data() + cut, rep.size() - cut), &r, &got);
        REQUIRE(used == rep.size() - cut);
      }
      REQUIRE(got);
      REQUIRE(r.echo.text == whole.echo.text);
      REQUIRE(r.timestamp_ms == whole.timestamp_ms);
      REQUIRE(r.line_count == whole.line_count);
    }
  }
}

TEST_CASE("garbage, bad checksums and an II reply inside an MD stream", "[scip]") {
  std::vector<std::uint32_t> v(682, 1500);
  std::string stream = "\x01\x02junk without end";  // the tail of whatever was on the line
  stream += "\nmore junk\n\n";
  stream += "MD0044072501000\n00P\n\n";
  for (int i = 0; i < 3; ++i) stream += scan_frame("MD0044072501000", "99", 100 * i, v, 3);
  stream += kRealII;
  std::string bad = scan_frame("MD0044072501000", "99", 300, v, 3);
  bad[40] = static_cast<char>(bad[40] ^ 0x03);
  stream += bad;
  stream += "garbage line\n";  // garbage right before an echo, in the same block
  stream += scan_frame("MD0044072501000", "99", 400, v, 3);
  stream += std::string(6000, 'x');  // over-long: dropped, not buffered
  stream += "\n";
  stream += scan_frame("MD0044072501000", "99", 500, v, 3);
  stream += "QT\n00P\n\n";

  for (std::size_t chunk : {std::size_t{1}, std::size_t{7}, std::size_t{64}, std::size_t{100000}}) {
    ReplyParser p;
    std::vector<std::string> echoes;
    auto rs = parse_all(p, stream, &echoes, chunk);
    REQUIRE(rs.size() == 8u);
    CHECK(echoes[0] == "MD0044072501000");
    CHECK(rs[0].kind == StatusKind::kOk);
    CHECK(rs[3].timestamp_ms == 200u);
    CHECK(echoes[4] == "II");
    CHECK(rs[5].timestamp_ms == 400u);
    CHECK(rs[6].timestamp_ms == 500u);
    CHECK(echoes[7] == "QT");
    CHECK(p.counters().checksum_errors == 1u);
    CHECK(p.counters().overflows >= 1u);
    CHECK(p.counters().garbage_lines >= 1u);
  }
}

TEST_CASE("random bytes never crash the parser nor produce a reply", "[scip]") {
  std::mt19937 rng(1234);
  ReplyParser p;
  std::vector<char> buf(1 << 16);
  std::size_t replies = 0;
  for (int round = 0; round < 32; ++round) {
    for (auto& c : buf) c = static_cast<char>(rng());
    // Bias some rounds toward the protocol's own alphabet and many line ends.
    if (round % 2 == 1)
      for (auto& c : buf) c = "0123456789MDGSPQTVV:;\n\n\nabcP_`"[rng() % 30];
    std::size_t used = 0;
    while (used < buf.size()) {
      Reply r;
      bool got = false;
      used += p.push(std::span<const char>(buf.data() + used, buf.size() - used), &r, &got);
      if (got) ++replies;
    }
    CHECK(p.pending_bytes() <= kMaxReplyBytes);
  }
  CHECK(replies == 0u);
  // And it still works afterwards.
  Reply r;
  bool got = false;
  std::string tail = "\n\nVV\n00P\nSERI:H0614967;V\n\n";
  p.push(std::span<const char>(tail.data(), tail.size()), &r, &got);
  CHECK(got);
}

TEST_CASE("the streaming parser allocates nothing per reply", "[scip]") {
  std::vector<std::uint32_t> v(682, 1234);
  std::string stream;
  for (int i = 0; i < 20; ++i) stream += scan_frame("MD0044072501000", "99", i, v, 3);
  ReplyParser p;
  std::array<std::uint32_t, 800> values{};
  std::size_t frames = 0;
  splam::rt::AllocationScope scope;
  std::size_t used = 0;
  while (used < stream.size()) {
    Reply r;
    bool got = false;
    used += p.push(std::span<const char>(stream.data() + used, stream.size() - used), &r, &got);
    if (got && decode_scan_values(r, values) == 682u) ++frames;
  }
  CHECK(scope.count() == 0u);
  CHECK(frames == 20u);
}
