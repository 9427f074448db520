// Registers command-line options and remembers how to print each one's current value,
// so the effective configuration (--print-config, and the provenance stored in output
// files) is generated from the very options that were parsed, in TOML that --config reads
// back byte for byte. Each option it adds is also a config key of its subcommand's
// section (ConfigFileReader::Declare, with the option's type), and gets the check its type
// needs: a finite number for doubles, an integer that fits for the integer types.
#pragma once

#include <cstdint>
#include <functional>
#include <string>
#include <vector>

#include <CLI/CLI.hpp>

namespace endocp::cli {

class ConfigRegistry {
 public:
  explicit ConfigRegistry(CLI::App* app) : app_(app) {}

  // `provenance` = false keeps an option (such as --threads) out of the stored config,
  // because it cannot change results.
  CLI::Option* Add(const std::string& name, int& v, const std::string& help, bool provenance = true);
  CLI::Option* Add(const std::string& name, int64_t& v, const std::string& help, bool provenance = true);
  CLI::Option* Add(const std::string& name, uint64_t& v, const std::string& help, bool provenance = true);
  CLI::Option* Add(const std::string& name, double& v, const std::string& help, bool provenance = true);
  CLI::Option* Add(const std::string& name, std::string& v, const std::string& help, bool provenance = true);
  CLI::Option* Add(const std::string& name, std::vector<double>& v, const std::string& help, bool provenance = true);
  CLI::Option* Add(const std::string& name, std::vector<std::string>& v, const std::string& help, bool provenance = true);
  CLI::Option* AddFlag(const std::string& name, bool& v, const std::string& help, bool provenance = true);

  // TOML text with a [section] header; provenance_only drops the non-provenance keys.
  std::string ToToml(const std::string& section, bool provenance_only) const;

 private:
  struct Entry {
    std::string name;
    std::function<std::string()> value;
    bool provenance;
  };
  template <class T>
  CLI::Option* AddImpl(const std::string& name, T& v, const std::string& help, bool provenance);
  CLI::App* app_;
  std::vector<Entry> entries_;
};

}  // namespace endocp::cli
