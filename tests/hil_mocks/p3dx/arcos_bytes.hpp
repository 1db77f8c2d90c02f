#pragma once
// The bytes of one ARCOS command frame, as a client puts them on the wire (the driver's codec),
// for the emulator tests of this folder.
#include <cstdint>
#include <vector>

#include "drivers/arcos/arcos_codec.hpp"

namespace splam::hil::test {

inline std::vector<std::uint8_t> arcos_bytes(drivers::arcos::Cmd c) {
  drivers::arcos::Frame f;
  drivers::arcos::encode(c, f);
  return {f.view().begin(), f.view().end()};
}

inline std::vector<std::uint8_t> arcos_bytes(drivers::arcos::Cmd c, int v) {
  drivers::arcos::Frame f;
  drivers::arcos::encode_int(c, v, f);
  return {f.view().begin(), f.view().end()};
}

}  // namespace splam::hil::test
