#include "firmware_host/config/toml_reader.hpp"

#include <algorithm>
#include <cmath>
#include <sstream>

namespace splam::host {
namespace {

const char* type_name(const toml::node& n) {
  switch (n.type()) {
    case toml::node_type::table: return "a table";
    case toml::node_type::array: return "an array";
    case toml::node_type::string: return "a string";
    case toml::node_type::integer: return "an integer";
    case toml::node_type::floating_point: return "a float";
    case toml::node_type::boolean: return "a boolean";
    case toml::node_type::date: return "a date";
    case toml::node_type::time: return "a time";
    case toml::node_type::date_time: return "a date-time";
    default: return "nothing";
  }
}

std::string fmt_num(double v) {
  std::ostringstream s;
  s << v;
  return s.str();
}

std::string location(const std::string& file, int line) {
  return line > 0 ? file + ":" + std::to_string(line) : file;
}

}  // namespace

ConfigError::ConfigError(const std::string& file, int line, const std::string& key,
                         const std::string& what)
    : std::runtime_error(location(file, line) + ": key '" + key + "': " + what),
      file_(file),
      line_(line),
      key_(key) {}

TableReader::TableReader(const toml::table& t, std::string file, std::string prefix)
    : TableReader(t, std::move(file), std::move(prefix), std::make_shared<Shared>()) {}

TableReader::TableReader(const toml::table& t, std::string file, std::string prefix,
                         std::shared_ptr<Shared> s)
    : table_(&t), file_(std::move(file)), prefix_(std::move(prefix)), shared_(std::move(s)) {}

std::string TableReader::full_key(std::string_view key) const {
  return prefix_.empty() ? std::string(key) : prefix_ + "." + std::string(key);
}

const toml::node* TableReader::lookup(std::string_view key) {
  shared_->consumed.insert(full_key(key));
  return table_->get(key);
}

bool TableReader::has(std::string_view key) const { return table_->get(key) != nullptr; }

std::vector<std::string> TableReader::keys() const {
  std::vector<std::string> out;
  for (const auto& [k, v] : *table_) out.emplace_back(k.str());
  // toml++ keeps keys ordered by name; the file's order (by line) is what users read.
  std::stable_sort(out.begin(), out.end(), [&](const std::string& a, const std::string& b) {
    return line_of(*table_->get(a)) < line_of(*table_->get(b));
  });
  return out;
}

int TableReader::line_of(const toml::node& n) const {
  return static_cast<int>(n.source().begin.line);
}

void TableReader::fail(std::string_view key, const std::string& why) const {
  const toml::node* n = table_->get(key);
  const int line = n ? line_of(*n) : static_cast<int>(table_->source().begin.line);
  throw ConfigError(file_, line, full_key(key), why);
}

void TableReader::type_error(std::string_view key, const toml::node& n, const char* expected) const {
  throw ConfigError(file_, line_of(n), full_key(key),
                    std::string("expected ") + expected + ", got " + type_name(n));
}

void TableReader::get(std::string_view key, double& out, double min, double max) {
  const toml::node* n = lookup(key);
  if (!n) return;
  double v;
  if (auto f = n->as_floating_point())
    v = f->get();
  else if (auto i = n->as_integer())
    v = static_cast<double>(i->get());
  else
    type_error(key, *n, "a number");
  if (!std::isfinite(v) || v < min || v > max)
    throw ConfigError(file_, line_of(*n), full_key(key),
                      "must be in [" + fmt_num(min) + ", " + fmt_num(max) + "], got " + fmt_num(v));
  out = v;
}

void TableReader::get(std::string_view key, std::int64_t& out, std::int64_t min, std::int64_t max) {
  const toml::node* n = lookup(key);
  if (!n) return;
  auto i = n->as_integer();
  if (!i) type_error(key, *n, "an integer");
  const std::int64_t v = i->get();
  if (v < min || v > max)
    throw ConfigError(file_, line_of(*n), full_key(key),
                      "must be in [" + std::to_string(min) + ", " + std::to_string(max) + "], got " +
                          std::to_string(v));
  out = v;
}

void TableReader::get(std::string_view key, int& out, int min, int max) {
  std::int64_t v = out;
  get(key, v, min, max);
  out = static_cast<int>(v);
}

void TableReader::get(std::string_view key, std::uint64_t& out) {
  std::int64_t v = 0;
  if (!has(key)) {
    lookup(key);
    return;
  }
  get(key, v, 0, INT64_MAX);
  out = static_cast<std::uint64_t>(v);
}

void TableReader::get(std::string_view key, bool& out) {
  const toml::node* n = lookup(key);
  if (!n) return;
  auto b = n->as_boolean();
  if (!b) type_error(key, *n, "a boolean (true/false)");
  out = b->get();
}

void TableReader::get(std::string_view key, std::string& out) {
  const toml::node* n = lookup(key);
  if (!n) return;
  auto s = n->as_string();
  if (!s) type_error(key, *n, "a string");
  out = s->get();
}

void TableReader::get_choice(std::string_view key, std::string& out,
                             const std::vector<std::string>& allowed) {
  std::string v = out;
  get(key, v);
  bool ok = false;
  std::string list;
  for (const auto& a : allowed) {
    ok = ok || a == v;
    list += (list.empty() ? "" : ", ") + a;
  }
  if (!ok) fail(key, "must be one of " + list + ", got '" + v + "'");
  out = v;
}

void TableReader::get(std::string_view key, std::vector<double>& out, double min, double max,
                      std::size_t min_size, std::size_t max_size) {
  const toml::node* n = lookup(key);
  if (!n) return;
  auto arr = n->as_array();
  if (!arr) type_error(key, *n, "an array of numbers");
  std::vector<double> v;
  for (std::size_t i = 0; i < arr->size(); ++i) {
    const toml::node& e = *arr->get(i);
    double x;
    if (auto f = e.as_floating_point())
      x = f->get();
    else if (auto k = e.as_integer())
      x = static_cast<double>(k->get());
    else
      throw ConfigError(file_, line_of(e), full_key(key) + "[" + std::to_string(i) + "]",
                        std::string("expected a number, got ") + type_name(e));
    if (!std::isfinite(x) || x < min || x > max)
      throw ConfigError(file_, line_of(e), full_key(key) + "[" + std::to_string(i) + "]",
                        "must be in [" + fmt_num(min) + ", " + fmt_num(max) + "], got " + fmt_num(x));
    v.push_back(x);
  }
  if (v.size() < min_size || v.size() > max_size)
    throw ConfigError(file_, line_of(*n), full_key(key),
                      "needs " + std::to_string(min_size) + ".." + std::to_string(max_size) +
                          " elements, got " + std::to_string(v.size()));
  out = std::move(v);
}

TableReader TableReader::sub(std::string_view key) {
  const toml::node* n = lookup(key);
  if (!n) return TableReader(shared_->empty, file_, full_key(key), shared_);
  auto t = n->as_table();
  if (!t) type_error(key, *n, "a table");
  return TableReader(*t, file_, full_key(key), shared_);
}

void TableReader::collect_unknown(const toml::table& t, const std::string& prefix,
                                  std::vector<Unknown>& out) const {
  for (auto&& [k, v] : t) {
    const std::string full = prefix.empty() ? std::string(k.str()) : prefix + "." + std::string(k.str());
    if (!shared_->consumed.count(full))
      out.push_back({full, static_cast<int>(k.source().begin.line)});
    else if (auto sub_table = v.as_table())
      collect_unknown(*sub_table, full, out);
  }
}

void TableReader::finish() const {
  std::vector<Unknown> unknown;
  collect_unknown(*table_, prefix_, unknown);
  if (unknown.empty()) return;
  std::string msg;
  for (const auto& u : unknown)
    msg += (msg.empty() ? "" : "\n") + location(file_, u.line) + ": unknown key '" + u.key + "'";
  throw ConfigError(msg, file_, unknown.front().line, unknown.front().key);
}

}  // namespace splam::host
