#pragma once
// Typed, validated reading of one TOML table. Every problem is a ConfigError naming the file, the
// line and the full dotted key: "splamd.toml:12: key 'features.cluster_c0_m': must be in [0, 2],
// got 5". A key that nobody reads is an error too (finish()), so a typo never passes silently.
//
// An absent key keeps the default already in the output variable.
#include <cstdint>
#include <memory>
#include <set>
#include <stdexcept>
#include <string>
#include <string_view>
#include <vector>

#include <toml++/toml.h>

namespace splam::host {

class ConfigError : public std::runtime_error {
 public:
  ConfigError(const std::string& file, int line, const std::string& key, const std::string& what);
  /// For several problems at once (each already formatted); file/line/key are the first one's.
  ConfigError(const std::string& message, std::string file, int line, std::string key)
      : std::runtime_error(message), file_(std::move(file)), line_(line), key_(std::move(key)) {}
  const std::string& file() const { return file_; }
  int line() const { return line_; }  // 0 if unknown
  const std::string& key() const { return key_; }

 private:
  std::string file_;
  int line_ = 0;
  std::string key_;
};

class TableReader {
 public:
  /// prefix: the dotted path of t in the file ("" for the root), used in messages.
  TableReader(const toml::table& t, std::string file, std::string prefix);

  void get(std::string_view key, double& out, double min, double max);
  void get(std::string_view key, int& out, int min, int max);
  void get(std::string_view key, std::int64_t& out, std::int64_t min, std::int64_t max);
  void get(std::string_view key, std::uint64_t& out);  // seeds: any non-negative integer
  void get(std::string_view key, bool& out);
  void get(std::string_view key, std::string& out);
  /// A string that must be one of `allowed`.
  void get_choice(std::string_view key, std::string& out, const std::vector<std::string>& allowed);
  /// An array of numbers, each in [min, max]; size in [min_size, max_size].
  void get(std::string_view key, std::vector<double>& out, double min, double max,
           std::size_t min_size = 0, std::size_t max_size = SIZE_MAX);

  /// Nested table (absent: an empty table, so every get keeps its default).
  TableReader sub(std::string_view key);
  bool has(std::string_view key) const;
  /// The table's own keys, in the file's order (named entries such as keep-out zones).
  std::vector<std::string> keys() const;
  /// Throws a ConfigError about key (its line if present, else the table's), e.g. for a check
  /// across several keys: fail("max_speed_mps", "must be >= min_speed_mps").
  [[noreturn]] void fail(std::string_view key, const std::string& why) const;

  /// Throws one ConfigError naming every key under this table that no get()/sub() consumed.
  void finish() const;

  const std::string& file() const { return file_; }
  std::string full_key(std::string_view key) const;

 private:
  struct Shared {
    std::set<std::string> consumed;  // full dotted keys read or entered with sub()
    toml::table empty;
  };
  TableReader(const toml::table& t, std::string file, std::string prefix, std::shared_ptr<Shared> s);
  const toml::node* lookup(std::string_view key);  // marks consumed
  int line_of(const toml::node& n) const;
  [[noreturn]] void type_error(std::string_view key, const toml::node& n, const char* expected) const;
  struct Unknown {
    std::string key;
    int line;
  };
  void collect_unknown(const toml::table& t, const std::string& prefix,
                       std::vector<Unknown>& out) const;

  const toml::table* table_;
  std::string file_;
  std::string prefix_;
  std::shared_ptr<Shared> shared_;
};

}  // namespace splam::host
