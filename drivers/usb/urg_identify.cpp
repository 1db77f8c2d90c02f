// identify_urg(): a minimal SCIP exchange (QT, SCIP2.0, VV) to learn which unit sits on a node.
#include <chrono>

#include "drivers/scip/scip_codec.hpp"
#include "drivers/serial/serial_port.hpp"
#include "drivers/usb/usb_discovery.hpp"

namespace splam::drivers::usb {

namespace {

using Clock = std::chrono::steady_clock;

bool write_request(SerialPort& port, const scip::Request& rq) {
  const auto t = rq.text();
  return port.write_all({reinterpret_cast<const std::uint8_t*>(t.data()), t.size()}, 200).status == IoStatus::kOk;
}

// Reads until a reply to `want` arrives; other replies (stream frames, SCIP 1.1 answers) are skipped.
bool await(SerialPort& port, scip::ReplyParser& parser, scip::Command want, int timeout_ms, scip::Reply* out,
           std::string* error) {
  const auto deadline = Clock::now() + std::chrono::milliseconds(timeout_ms);
  std::uint8_t buf[512];
  while (Clock::now() < deadline) {
    const int left = static_cast<int>(
        std::chrono::duration_cast<std::chrono::milliseconds>(deadline - Clock::now()).count());
    const IoResult r = port.read_some(buf, std::max(left, 1));
    if (r.status == IoStatus::kDisconnected || r.status == IoStatus::kError) {
      if (error) *error = std::string("read failed: ") + to_string(r.status);
      return false;
    }
    if (r.status != IoStatus::kOk) continue;
    std::span<const char> in(reinterpret_cast<const char*>(buf), r.bytes);
    while (!in.empty()) {
      bool got = false;
      const std::size_t used = parser.push(in, out, &got);
      in = in.subspan(used);
      if (got && out->echo.command == want) return true;
    }
  }
  if (error) *error = std::string("no reply to ") + std::string(scip::command_name(want));
  return false;
}

}  // namespace

bool identify_urg(const std::string& node, UrgIdentity* out, std::string* error, int timeout_ms) {
  SerialPort port;
  std::string err;
  if (!port.open(node, 115200, &err)) {
    if (error) *error = err;
    return false;
  }
  scip::ReplyParser parser;
  scip::Reply r;
  scip::Request rq;
  // QT stops a stream left running; SCIP2.0 is needed after every power-up of a Classic URG.
  scip::encode_simple(scip::Command::kQT, "", &rq);
  if (!write_request(port, rq)) {
    if (error) *error = node + ": write failed";
    return false;
  }
  std::string ignored;
  await(port, parser, scip::Command::kQT, 300, &r, &ignored);
  scip::encode_simple(scip::Command::kScip20, "", &rq);
  if (!write_request(port, rq) || !await(port, parser, scip::Command::kScip20, timeout_ms, &r, &err) ||
      !scip::status_success(r.kind)) {
    if (error) *error = node + ": not a SCIP 2.0 sensor (" + (err.empty() ? "SCIP2.0 refused" : err) + ")";
    return false;
  }
  scip::encode_simple(scip::Command::kVV, "", &rq);
  if (!write_request(port, rq) || !await(port, parser, scip::Command::kVV, timeout_ms, &r, &err) ||
      r.kind != scip::StatusKind::kOk) {
    if (error) *error = node + ": VV failed (" + (err.empty() ? "refused" : err) + ")";
    return false;
  }
  out->node = node;
  out->vendor = std::string(r.value("VEND"));
  out->product = std::string(r.value("PROD"));
  out->firmware = std::string(r.value("FIRM"));
  out->protocol = std::string(r.value("PROT"));
  out->serial = std::string(r.value("SERI"));
  return true;
}

}  // namespace splam::drivers::usb
