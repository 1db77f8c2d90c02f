// libFuzzer target: the TOML config loader (syntax, every section's reader and validation).
// ConfigError is the loader's documented way to refuse a config; any other exception escapes and
// libFuzzer reports it as a crash.
#include <cstddef>
#include <cstdint>
#include <string_view>

#include "firmware_host/config/config.hpp"

extern "C" int LLVMFuzzerTestOneInput(const std::uint8_t* data, std::size_t size) {
  const std::string_view text(reinterpret_cast<const char*>(data), size);
  try {
    (void)splam::host::load_config_string(text, "fuzz.toml");
  } catch (const splam::host::ConfigError&) {
  }
  return 0;
}
