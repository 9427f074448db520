// Registers command-line options and remembers how to print each one's current value,
// so the effective configuration (--print-config, and the provenance stored in output
// files) is generated from the very options that were parsed, in TOML that --config reads
// back byte for byte. Each option it adds is also a config key of its subcommand's
// section (ConfigFileReader::Declare, with the option's type), and gets the check its type
// needs: a finite number for doubles, an integer that fits for the integer types.
//
// Options bind to the fields of the library's settings structs, so a default lives once,
// in the struct, and --help shows it. A field's range lives there too: the option shows
// the field's Bounds, and Validate runs the struct's own Validate and reports a field it
// refuses as the option's error, as if the option had checked the value itself.
#pragma once

#include <cstdint>
#include <functional>
#include <memory>
#include <string>
#include <vector>

#include <CLI/CLI.hpp>

#include "common/bounds.h"
#include "tools/endocp/config_file.h"

namespace endocp::cli {

class ConfigRegistry;

// One subcommand as each Register* function builds it: its options object (shared with the
// callback that runs the command), its CLI11 app and the registry its options bind to.
template <class Options>
struct Subcommand {
  std::shared_ptr<Options> options;
  CLI::App* app;
  std::shared_ptr<ConfigRegistry> registry;
};
template <class Options>
Subcommand<Options> AddSubcommand(CLI::App& parent, const std::string& name,
                                  const std::string& help);

// --print-config: print the effective configuration as TOML and exit.
void AddPrintConfigFlag(CLI::App* app, bool& flag);

class ConfigRegistry {
 public:
  explicit ConfigRegistry(CLI::App* app) : app_(app) {}

  // Binds --name to `v`: int, int64_t, uint64_t, double, std::string or a std::vector of
  // int, double or std::string. `provenance` = false keeps an option (such as --threads) out of
  // the stored config, because it cannot change results.
  template <class T>
  CLI::Option* Add(const std::string& name, T& v, const std::string& help,
                   bool provenance = true);
  // The same for a settings field with a range, which --help shows (the settings' Validate
  // checks it: Validate below).
  template <class T>
  CLI::Option* Add(const std::string& name, T& v, const Bounds& bounds, const std::string& help,
                   bool provenance = true) {
    return Add(name, v, help, provenance)->check(CLI::Validator(bounds.Describe()));
  }
  CLI::Option* AddFlag(const std::string& name, bool& v, const std::string& help,
                       bool provenance = true);
  // Binds --name to the enum `v`, written as ToString(choice) for each of `choices`.
  template <class E>
  CLI::Option* AddChoice(const std::string& name, E& v, const std::vector<E>& choices,
                         const std::string& help);

  // Runs settings.Validate(). An InvalidSetting for a field bound to an option is thrown
  // again as that option's error (Refuse); any other exception passes through.
  template <class S>
  void Validate(const S& settings) const {
    try {
      settings.Validate();
    } catch (const InvalidSetting& e) {
      const Entry* entry = Find(e.field());
      if (entry == nullptr) throw;
      Refuse(*entry, e.problem());
    }
  }

  // Throws the error for a bad value of the option bound to `v`: a CLI::ValidationError
  // "--<name>: <problem>", or, for a value read from a config file, a CLI::ConfigError
  // "config file '<path>', line <n>: [<section>] <key> = <value>: <problem>". Both exit 2.
  [[noreturn]] void Refuse(const void* v, const std::string& problem) const;

  // TOML text with a [section] header; provenance_only drops the non-provenance keys.
  std::string ToToml(const std::string& section, bool provenance_only) const;

 private:
  struct Entry {
    std::string name;
    std::function<std::string()> value;  // the current value as TOML
    bool provenance;
    const void* field;                   // the bound variable
    const CLI::Option* option;
  };
  const Entry* Find(const void* field) const;
  [[noreturn]] void Refuse(const Entry& entry, const std::string& problem) const;

  CLI::App* app_;
  std::vector<Entry> entries_;
};

template <class E>
CLI::Option* ConfigRegistry::AddChoice(const std::string& name, E& v,
                                       const std::vector<E>& choices, const std::string& help) {
  std::vector<std::string> names;
  for (E c : choices) names.push_back(ToString(c));
  auto set = [&v, choices](const std::string& text) {
    for (E c : choices)
      if (text == ToString(c)) v = c;
  };
  CLI::Option* opt = app_->add_option_function<std::string>("--" + name, set, help)
                         ->default_str(ToString(v))
                         ->check(CLI::IsMember(names));
  ConfigFileReader::DeclareIn(app_, name, opt, ConfigType::kString, false);
  entries_.push_back({name, [&v] { return TomlQuote(ToString(v)); }, true, &v, opt});
  return opt;
}

template <class Options>
Subcommand<Options> AddSubcommand(CLI::App& parent, const std::string& name,
                                  const std::string& help) {
  CLI::App* app = parent.add_subcommand(name, help);
  return {std::make_shared<Options>(), app, std::make_shared<ConfigRegistry>(app)};
}

}  // namespace endocp::cli
