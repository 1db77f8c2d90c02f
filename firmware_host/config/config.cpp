#include "firmware_host/config/config.hpp"

#include <fstream>
#include <sstream>

namespace splam::host {
namespace {

template <typename Section>
void read_into(TableReader& root, std::string_view name, Section& out) {
  TableReader t = root.sub(name);
  read_section(t, out);
}

SplamConfig read_all(const toml::table& doc, const std::string& name) {
  SplamConfig c;
  TableReader root(doc, name, "");
  read_into(root, "arcos", c.arcos);
  read_into(root, "carmen", c.carmen);
  read_into(root, "control", c.control);
  read_into(root, "features", c.features);
  read_into(root, "graph", c.graph);
  read_into(root, "localization", c.localization);
  read_into(root, "log", c.log);
  read_into(root, "map", c.map);
  read_into(root, "output", c.output);
  read_into(root, "planner", c.planner);
  read_into(root, "relocalization", c.relocalization);
  read_into(root, "rt", c.rt);
  read_into(root, "scip", c.scip);
  read_into(root, "serial", c.serial);
  read_into(root, "sim", c.sim);
  root.finish();  // every key of every section was read by someone
  return c;
}

toml::table parse(std::string_view text, const std::string& name) {
  try {
    return toml::parse(text, name);
  } catch (const toml::parse_error& e) {
    const auto& b = e.source().begin;
    throw ConfigError(name + ":" + std::to_string(b.line) + ":" + std::to_string(b.column) +
                          ": TOML syntax error: " + std::string(e.description()),
                      name, static_cast<int>(b.line), "");
  }
}

}  // namespace

SplamConfig load_config_string(std::string_view toml, std::string name) {
  return read_all(parse(toml, name), name);
}

SplamConfig load_config(const std::filesystem::path& file) {
  std::ifstream in(file, std::ios::binary);
  if (!in) throw ConfigError(file.string() + ": cannot read the config file", file.string(), 0, "");
  std::ostringstream text;
  text << in.rdbuf();
  return load_config_string(text.str(), file.string());
}

}  // namespace splam::host
