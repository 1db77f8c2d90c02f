// libFuzzer target: the world-file loader (JSON, validation, spline flattening, grid index), then
// a few ray casts and collision queries against whatever loaded. WorldError is the documented
// refusal; any other exception is reported as a crash.
#include <cstddef>
#include <cstdint>
#include <string_view>

#include "hil_mocks/world/world.hpp"

extern "C" int LLVMFuzzerTestOneInput(const std::uint8_t* data, std::size_t size) {
  const std::string_view text(reinterpret_cast<const char*>(data), size);
  try {
    const splam::hil::World w = splam::hil::World::load_string(text, "fuzz.json");
    const splam::core::Pose2 s = w.start();
    const splam::core::Vec2 at(s.x_m, s.y_m);
    for (int i = 0; i < 8; ++i) (void)w.ray_cast(at, s.th_rad + i * 0.785398, 30.0);
    (void)w.ray_cast(splam::core::Vec2(0.0, 0.0), 0.3, 1e6);
    (void)w.disk_collides(at);
    (void)w.clearance_m(at);
  } catch (const splam::hil::WorldError&) {
  }
  return 0;
}
