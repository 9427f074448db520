#include "tools/endocp/config_registry.h"

#include <stdexcept>

#include <fmt/format.h>

#include "tools/endocp/validators.h"

namespace endocp::cli {
namespace {

std::string Toml(int v) { return std::to_string(v); }
std::string Toml(int64_t v) { return std::to_string(v); }
std::string Toml(uint64_t v) { return std::to_string(v); }
std::string Toml(double v) {
  std::string s = fmt::format("{}", v);  // shortest text that reads back to the same double
  if (s.find_first_of(".eEn") == std::string::npos) s += ".0";
  return s;
}
std::string Toml(bool v) { return v ? "true" : "false"; }
std::string Toml(const std::string& v) { return TomlQuote(v); }
std::string Toml(const std::vector<double>& v) {
  std::string s = "[";
  for (size_t i = 0; i < v.size(); ++i) s += (i ? ", " : "") + Toml(v[i]);
  return s + "]";
}
std::string Toml(const std::vector<int>& v) {
  std::string s = "[";
  for (size_t i = 0; i < v.size(); ++i) s += (i ? ", " : "") + Toml(v[i]);
  return s + "]";
}
std::string Toml(const std::vector<std::string>& v) {
  std::string s = "[";
  for (size_t i = 0; i < v.size(); ++i) s += (i ? ", " : "") + TomlQuote(v[i]);
  return s + "]";
}

// The TOML type a key takes, the check every option of the C++ type gets (NaN, Inf, "-1"
// for unsigned and the like are refused from the command line and config files alike),
// and whether the default is an empty list.
ConfigType TypeOf(const int&) { return ConfigType::kInt; }
ConfigType TypeOf(const int64_t&) { return ConfigType::kInt64; }
ConfigType TypeOf(const uint64_t&) { return ConfigType::kUint64; }
ConfigType TypeOf(const double&) { return ConfigType::kDouble; }
ConfigType TypeOf(const std::string&) { return ConfigType::kString; }
ConfigType TypeOf(const std::vector<double>&) { return ConfigType::kDoubleList; }
ConfigType TypeOf(const std::vector<std::string>&) { return ConfigType::kStringList; }
// A file's numbers reach the option's own integer check, which names the key on 1.5.
ConfigType TypeOf(const std::vector<int>&) { return ConfigType::kDoubleList; }

void AddTypeCheck(CLI::Option* opt, const int&) { opt->transform(IntegerOf<int>()); }
void AddTypeCheck(CLI::Option* opt, const int64_t&) { opt->transform(IntegerOf<int64_t>()); }
void AddTypeCheck(CLI::Option* opt, const uint64_t&) { opt->transform(IntegerOf<uint64_t>()); }
void AddTypeCheck(CLI::Option* opt, const double&) { opt->check(FiniteNumber()); }
void AddTypeCheck(CLI::Option* opt, const std::vector<double>&) { opt->check(FiniteNumber()); }
void AddTypeCheck(CLI::Option* opt, const std::vector<int>&) { opt->transform(IntegerOf<int>()); }
void AddTypeCheck(CLI::Option*, const std::string&) {}
void AddTypeCheck(CLI::Option*, const std::vector<std::string>&) {}

template <class T>
bool EmptyList(const T&) { return false; }
template <class T>
bool EmptyList(const std::vector<T>& v) { return v.empty(); }

}  // namespace

template <class T>
CLI::Option* ConfigRegistry::Add(const std::string& name, T& v, const std::string& help,
                                 bool provenance) {
  CLI::Option* opt = app_->add_option("--" + name, v, help)->capture_default_str();
  AddTypeCheck(opt, v);  // before the option's own checks, which then see a valid number
  ConfigFileReader::DeclareIn(app_, name, opt, TypeOf(v), EmptyList(v));
  entries_.push_back({name, [&v] { return Toml(v); }, provenance, &v, opt});
  return opt;
}

template CLI::Option* ConfigRegistry::Add(const std::string&, int&, const std::string&, bool);
template CLI::Option* ConfigRegistry::Add(const std::string&, int64_t&, const std::string&, bool);
template CLI::Option* ConfigRegistry::Add(const std::string&, uint64_t&, const std::string&, bool);
template CLI::Option* ConfigRegistry::Add(const std::string&, double&, const std::string&, bool);
template CLI::Option* ConfigRegistry::Add(const std::string&, std::string&, const std::string&, bool);
template CLI::Option* ConfigRegistry::Add(const std::string&, std::vector<double>&,
                                          const std::string&, bool);
template CLI::Option* ConfigRegistry::Add(const std::string&, std::vector<int>&,
                                          const std::string&, bool);
template CLI::Option* ConfigRegistry::Add(const std::string&, std::vector<std::string>&,
                                          const std::string&, bool);

CLI::Option* ConfigRegistry::AddFlag(const std::string& name, bool& v, const std::string& help,
                                     bool provenance) {
  CLI::Option* opt = app_->add_flag("--" + name, v, help);
  ConfigFileReader::DeclareIn(app_, name, opt, ConfigType::kBool, false);
  entries_.push_back({name, [&v] { return Toml(v); }, provenance, &v, opt});
  return opt;
}

const ConfigRegistry::Entry* ConfigRegistry::Find(const void* field) const {
  for (const Entry& e : entries_)
    if (e.field == field) return &e;
  return nullptr;
}

void ConfigRegistry::Refuse(const void* v, const std::string& problem) const {
  const Entry* entry = Find(v);
  if (entry == nullptr) throw std::logic_error("ConfigRegistry::Refuse: no option is bound there");
  Refuse(*entry, problem);
}

void ConfigRegistry::Refuse(const Entry& entry, const std::string& problem) const {
  const std::string origin = ConfigFileReader::OriginIn(app_, entry.option);
  if (!origin.empty()) throw CLI::ConfigError(origin + ": " + problem);
  throw CLI::ValidationError("--" + entry.name, problem);
}

std::string ConfigRegistry::ToToml(const std::string& section, bool provenance_only) const {
  std::string out = "[" + section + "]\n";
  for (const Entry& e : entries_) {
    if (provenance_only && !e.provenance) continue;
    const std::string value = e.value();
    // An empty list (only ever the default) is shown as a comment; `key = []` reads back
    // as that default.
    out += (value == "[]" ? "# " : "") + e.name + " = " + value + "\n";
  }
  return out;
}

void AddPrintConfigFlag(CLI::App* app, bool& flag) {
  app->add_flag("--print-config", flag,
                "Print the effective configuration as TOML (readable by --config) and exit");
}

}  // namespace endocp::cli
