#include "hil_mocks/p3dx/p3dx_wire.hpp"

namespace splam::hil::p3dx {

std::uint16_t wire_checksum(const std::uint8_t* body, std::size_t len) {
  unsigned sum = 0;
  std::size_t left = len;
  const std::uint8_t* p = body;
  while (left > 1) {
    sum += static_cast<unsigned>(p[0]) * 256u + p[1];
    sum &= 0xFFFFu;
    p += 2;
    left -= 2;
  }
  if (left == 1) sum ^= *p;
  return static_cast<std::uint16_t>(sum);
}

std::vector<std::uint8_t> PacketWriter::finish() const {
  std::vector<std::uint8_t> out;
  out.reserve(body_.size() + 5);
  out.push_back(0xFA);
  out.push_back(0xFB);
  out.push_back(static_cast<std::uint8_t>(body_.size() + 2));
  out.insert(out.end(), body_.begin(), body_.end());
  const std::uint16_t ck = wire_checksum(body_.data(), body_.size());
  out.push_back(static_cast<std::uint8_t>(ck / 256));
  out.push_back(static_cast<std::uint8_t>(ck % 256));
  return out;
}

bool CommandReceiver::push(std::uint8_t b, Command& out) {
  switch (st_) {
    case St::kHunt0:
      if (b == 0xFA) st_ = St::kHunt1; else ++junk_;
      return false;
    case St::kHunt1:
      if (b == 0xFB) st_ = St::kLength;
      else if (b != 0xFA) { st_ = St::kHunt0; junk_ += 2; }
      else ++junk_;
      return false;
    case St::kLength:
      if (b < 3 || b > 249) {  // cannot be a packet: hunt again from this byte
        junk_ += 3;
        st_ = b == 0xFA ? St::kHunt1 : St::kHunt0;
        return false;
      }
      need_ = b;
      body_.clear();
      st_ = St::kBody;
      return false;
    case St::kBody:
      body_.push_back(b);
      if (body_.size() < need_) return false;
      st_ = St::kHunt0;
      {
        const std::size_t n = body_.size() - 2;
        const unsigned got = static_cast<unsigned>(body_[n]) * 256u + body_[n + 1];
        if (wire_checksum(body_.data(), n) != got) {
          ++bad_checksums_;
          return false;
        }
        out.number = body_[0];
        out.data.assign(body_.begin() + 1, body_.begin() + static_cast<long>(n));
        out.value = 0;
        if (out.data.empty()) {
          out.arg = Command::Arg::kNone;
        } else if ((out.data[0] == 0x3B || out.data[0] == 0x1B) && out.data.size() >= 3) {
          out.arg = Command::Arg::kInt;
          const int mag = out.data[1] + 256 * out.data[2];
          out.value = out.data[0] == 0x1B ? -mag : mag;
        } else if (out.data[0] == 0x2B) {
          out.arg = Command::Arg::kString;
        } else {
          out.arg = Command::Arg::kOther;
        }
        return true;
      }
  }
  return false;
}

}  // namespace splam::hil::p3dx
