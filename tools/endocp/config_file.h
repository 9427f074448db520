// --config: endocp's reader of TOML config files, installed in place of CLI11's (which
// ends values at a '#' inside quotes, does not unescape, accepts unterminated strings and
// names neither the file nor the line in its errors; docs/fuzzing.md, C1-C7).
//
// The file is standard TOML 1.0, read with toml++ (libtomlplusplus-dev), which refuses
// anything that is not TOML: bytes that are not UTF-8, integers beyond 64-bit signed, NUL
// and other control characters, duplicate keys. Every `key = value` must be in the
// [section] of a command and name an option that ConfigRegistry declared there, with a
// value of the option's type; it is then given to that option as the command line would
// give it, unless the command line already set the option (the command line wins), and the
// option's checks run at once. Every error, the checks' included, is a CLI::ConfigError
// (exit status 2) that starts "config file '<path>', line <n>: [<section>] <key> ...".
#pragma once

#include <istream>
#include <map>
#include <string>
#include <vector>

#include <CLI/CLI.hpp>

namespace endocp::cli {

// `s` as a TOML basic string: " and \ escaped, control characters as \t, \n, ... or
// \uXXXX, every other byte as it is. For UTF-8 text this is TOML that reads back to `s`.
// A value that is not UTF-8 (only the command line can give one) keeps its bytes, so the
// provenance stays exact; that line is then not TOML, and --config refuses it, naming the
// key. (toml++'s writer would turn such bytes into other characters, \u00FF for 0xFF.)
std::string TomlQuote(const std::string& s);

// A key path as TOML writes it: bare keys as they are, others quoted, joined by '.'.
std::string TomlPath(const std::vector<std::string>& path, size_t begin = 0,
                     size_t end = std::string::npos);

// The C++ type of an option, which decides the TOML values its key accepts.
enum class ConfigType { kBool, kInt, kInt64, kUint64, kDouble, kString, kDoubleList, kStringList };

// Adds --config to `app`, the main app, with a ConfigFileReader. Call it before adding
// subcommands: they share the main app's reader, and ConfigRegistry finds it through them.
void AddConfigOption(CLI::App& app);

class ConfigFileReader : public CLI::Config {
 public:
  explicit ConfigFileReader(CLI::App* app) : app_(app) {}

  // Makes `key` in [<sub's name>] set `option`. `empty_default`: the option's default is an
  // empty list, so `key = []` (what --print-config writes, commented out) means the default.
  void Declare(CLI::App* sub, const std::string& key, CLI::Option* option, ConfigType type,
               bool empty_default);

  // If `sub` uses a ConfigFileReader (AddConfigOption), declares the key there; else nothing.
  static void DeclareIn(CLI::App* sub, const std::string& key, CLI::Option* option,
                        ConfigType type, bool empty_default);

  // Where `option`'s value came from if this reader set it, for messages about the value:
  // "config file '<path>', line <n>: [<section>] <key> = <value as written>"; else "".
  std::string Origin(const CLI::Option* option) const;
  // The same through `sub`'s reader; "" if `sub` has none (AddConfigOption).
  static std::string OriginIn(const CLI::App* sub, const CLI::Option* option);

  // Reads the --config file CLI11 has opened, checks it and applies every value to its
  // option (see the top of this file), then returns no items for CLI11 to apply: the values
  // are applied here so that an error in any of them can name the file, line and key.
  std::vector<CLI::ConfigItem> from_config(std::istream& input) const override;

  // For callers that bind options without a command line (the Python module): the values
  // of a TOML config file applied as --config applies them (options already set win), and
  // one option of `sub` set by its key from `inputs` (as many words as the command line
  // would give it; "true"/"false" for a flag), with the option's checks and messages.
  // Errors: CLI::ConfigError for a bad file, CLI::ParseError for a value the option refuses
  // (as the command line's), std::invalid_argument naming `origin` for an unknown key.
  void ApplyFile(const std::string& path) const;
  void SetValue(const CLI::App* sub, const std::string& key, const std::vector<std::string>& inputs,
                const std::string& origin) const;

  // Not used: endocp prints its configuration with ConfigRegistry::ToToml.
  std::string to_config(const CLI::App*, bool, bool, std::string) const override { return ""; }

 private:
  struct Key {
    CLI::Option* option;
    ConfigType type;
    bool empty_default;
  };
  struct Section {
    CLI::App* app;
    std::map<std::string, Key> keys;
  };
  std::string NextPath() const;
  struct Item;  // one key or table of the document (config_file.cpp)
  void Apply(const std::string& path, const Item& item) const;
  void ApplyStream(const std::string& path, std::istream& input) const;
  std::string KnownSections() const;

  CLI::App* app_;
  std::map<std::string, Section> sections_;  // by subcommand name
  mutable size_t files_read_ = 0;
  mutable std::map<const CLI::Option*, std::string> origins_;  // of the values applied
};

}  // namespace endocp::cli
