#include "tools/endocp/config_registry.h"

#include <fmt/format.h>

namespace endocp::cli {
namespace {

std::string Quote(const std::string& s) {
  std::string out = "\"";
  for (char c : s) {
    switch (c) {
      case '"': out += "\\\""; break;
      case '\\': out += "\\\\"; break;
      case '\n': out += "\\n"; break;
      case '\t': out += "\\t"; break;
      default: out += c;
    }
  }
  return out + "\"";
}

std::string Toml(int v) { return std::to_string(v); }
std::string Toml(int64_t v) { return std::to_string(v); }
std::string Toml(uint64_t v) { return std::to_string(v); }
std::string Toml(double v) {
  std::string s = fmt::format("{}", v);  // shortest text that reads back to the same double
  if (s.find_first_of(".eEn") == std::string::npos) s += ".0";
  return s;
}
std::string Toml(bool v) { return v ? "true" : "false"; }
std::string Toml(const std::string& v) { return Quote(v); }
std::string Toml(const std::vector<double>& v) {
  std::string s = "[";
  for (size_t i = 0; i < v.size(); ++i) s += (i ? ", " : "") + Toml(v[i]);
  return s + "]";
}
std::string Toml(const std::vector<std::string>& v) {
  std::string s = "[";
  for (size_t i = 0; i < v.size(); ++i) s += (i ? ", " : "") + Quote(v[i]);
  return s + "]";
}

}  // namespace

template <class T>
CLI::Option* ConfigRegistry::AddImpl(const std::string& name, T& v, const std::string& help,
                                     bool provenance) {
  CLI::Option* opt = app_->add_option("--" + name, v, help)->capture_default_str();
  entries_.push_back({name, [&v] { return Toml(v); }, provenance});
  return opt;
}

CLI::Option* ConfigRegistry::Add(const std::string& n, int& v, const std::string& h, bool p) { return AddImpl(n, v, h, p); }
CLI::Option* ConfigRegistry::Add(const std::string& n, int64_t& v, const std::string& h, bool p) { return AddImpl(n, v, h, p); }
CLI::Option* ConfigRegistry::Add(const std::string& n, uint64_t& v, const std::string& h, bool p) { return AddImpl(n, v, h, p); }
CLI::Option* ConfigRegistry::Add(const std::string& n, double& v, const std::string& h, bool p) { return AddImpl(n, v, h, p); }
CLI::Option* ConfigRegistry::Add(const std::string& n, std::string& v, const std::string& h, bool p) { return AddImpl(n, v, h, p); }
CLI::Option* ConfigRegistry::Add(const std::string& n, std::vector<double>& v, const std::string& h, bool p) { return AddImpl(n, v, h, p); }
CLI::Option* ConfigRegistry::Add(const std::string& n, std::vector<std::string>& v, const std::string& h, bool p) { return AddImpl(n, v, h, p); }

CLI::Option* ConfigRegistry::AddFlag(const std::string& name, bool& v, const std::string& help,
                                     bool provenance) {
  CLI::Option* opt = app_->add_flag("--" + name, v, help);
  entries_.push_back({name, [&v] { return Toml(v); }, provenance});
  return opt;
}

std::string ConfigRegistry::ToToml(const std::string& section, bool provenance_only) const {
  std::string out = "[" + section + "]\n";
  for (const Entry& e : entries_) {
    if (provenance_only && !e.provenance) continue;
    const std::string value = e.value();
    // CLI11 cannot read an empty list back, so an unset list is shown as a comment.
    out += (value == "[]" ? "# " : "") + e.name + " = " + value + "\n";
  }
  return out;
}

}  // namespace endocp::cli
