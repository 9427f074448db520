#include "tools/endocp/config_file.h"

#include <algorithm>
#include <charconv>
#include <cstdint>
#include <limits>
#include <memory>

#include <fmt/format.h>

namespace endocp::cli {
namespace {

// A config file is a few KB; this only stops --config /dev/zero from filling the memory.
constexpr size_t kMaxConfigBytes = size_t{4} << 20;

[[noreturn]] void Fail(const std::string& path, int line, const std::string& what) {
  throw CLI::ConfigError(fmt::format("config file '{}', line {}: {}", path, line, what));
}

// what() of a CLI11 option error without its leading "--name: ".
std::string WithoutOptionName(const std::string& what, const std::string& name) {
  const std::string prefix = name + ": ";
  return what.rfind(prefix, 0) == 0 ? what.substr(prefix.size()) : what;
}

size_t EditDistance(const std::string& a, const std::string& b) {
  std::vector<size_t> row(b.size() + 1);
  for (size_t j = 0; j <= b.size(); ++j) row[j] = j;
  for (size_t i = 1; i <= a.size(); ++i) {
    size_t diagonal = row[0];
    row[0] = i;
    for (size_t j = 1; j <= b.size(); ++j) {
      const size_t above = row[j];
      row[j] = std::min({row[j] + 1, row[j - 1] + 1, diagonal + (a[i - 1] == b[j - 1] ? 0 : 1)});
      diagonal = above;
    }
  }
  return row[b.size()];
}

template <class T>
bool FitsIn(const std::string& decimal) {
  T value{};
  const char* end = decimal.data() + decimal.size();
  const auto [stop, error] = std::from_chars(decimal.data(), end, value);
  return error == std::errc() && stop == end;
}

template <class T>
std::string IntegerRange() {
  return fmt::format("an integer from {} to {}", std::numeric_limits<T>::min(),
                     std::numeric_limits<T>::max());
}

bool IsList(ConfigType t) { return t == ConfigType::kDoubleList || t == ConfigType::kStringList; }

}  // namespace

void AddConfigOption(CLI::App& app) {
  app.set_config("--config", "",
                 "Read options from a TOML file; keys go in a section named after the "
                 "subcommand, e.g. [simulate] (see configs/)",
                 false);
  app.config_formatter(std::make_shared<ConfigFileReader>(&app));
}

void ConfigFileReader::Declare(CLI::App* sub, const std::string& key, CLI::Option* option,
                               ConfigType type, bool empty_default) {
  Section& section = sections_[sub->get_name()];
  section.app = sub;
  section.keys[key] = Key{option, type, empty_default};
}

void ConfigFileReader::DeclareIn(CLI::App* sub, const std::string& key, CLI::Option* option,
                                 ConfigType type, bool empty_default) {
  if (auto reader = std::dynamic_pointer_cast<ConfigFileReader>(sub->get_config_formatter()))
    reader->Declare(sub, key, option, type, empty_default);
}

std::string ConfigFileReader::Origin(const CLI::Option* option) const {
  const auto found = origins_.find(option);
  return found == origins_.end() ? "" : found->second;
}

std::string ConfigFileReader::OriginIn(const CLI::App* sub, const CLI::Option* option) {
  const auto reader = std::dynamic_pointer_cast<ConfigFileReader>(sub->get_config_formatter());
  return reader ? reader->Origin(option) : "";
}

// CLI11 opens the --config files itself (Config::from_file is not virtual) and reads them
// last to first; --config takes one file, so this is the one given.
std::string ConfigFileReader::NextPath() const {
  const CLI::Option* option = app_->get_config_ptr();
  std::vector<std::string> files;
  if (option != nullptr && option->count() > 0) files = option->as<std::vector<std::string>>();
  if (files_read_ < files.size()) return files[files.size() - 1 - files_read_++];
  return "(stream)";
}

std::string ConfigFileReader::KnownSections() const {
  std::string out;
  size_t i = 0;
  for (const auto& [name, section] : sections_) {
    out += (i == 0 ? "" : i + 1 == sections_.size() ? " and " : ", ") + ("[" + name + "]");
    ++i;
  }
  return out;
}

std::vector<CLI::ConfigItem> ConfigFileReader::from_config(std::istream& input) const {
  const std::string path = NextPath();
  std::string text;
  char buffer[1 << 16];
  while (input.read(buffer, sizeof buffer), input.gcount() > 0) {
    text.append(buffer, static_cast<size_t>(input.gcount()));
    if (text.size() > kMaxConfigBytes)
      throw CLI::ConfigError(fmt::format("config file '{}': larger than {} MiB, so not a config "
                                         "file", path, kMaxConfigBytes >> 20));
  }
  if (input.bad()) throw CLI::ConfigError(fmt::format("config file '{}': read error", path));

  std::vector<TomlLine> lines;
  try {
    lines = ParseToml(text);
  } catch (const TomlError& e) {
    Fail(path, e.line(), e.what());
  }
  for (const TomlLine& line : lines) Apply(path, line);
  return {};
}

void ConfigFileReader::Apply(const std::string& path, const TomlLine& l) const {
  auto fail = [&](const std::string& what) { Fail(path, l.line, what); };
  const size_t n = l.path.size();
  const std::string table = TomlPath(l.path, 0, l.header ? n : n - 1);
  const auto section = sections_.find(l.path[0]);
  const bool known = section != sections_.end() && n == (l.header ? 1 : 2);
  if (l.header) {
    if (!known) fail(fmt::format("unknown section [{}]; the sections are {}", table, KnownSections()));
    return;
  }
  if (n == 1)
    fail(fmt::format("{}: a key outside any section; keys go in the section of their command, "
                     "e.g. [simulate]", TomlPath(l.path)));
  if (!known)
    fail(fmt::format("{}: unknown section [{}]; the sections are {}", TomlPath(l.path), table,
                     KnownSections()));

  const std::string& key = l.path[1];
  const std::string name = fmt::format("[{}] {}", table, TomlPath(l.path, 1));
  const auto found = section->second.keys.find(key);
  if (found == section->second.keys.end()) {
    CLI::App* sub = section->second.app;
    std::string hint = fmt::format(" (the keys are the options of 'endocp {} --help', without "
                                   "the --)", sub->get_name());
    std::string elsewhere;
    for (const auto& [other, s] : sections_)
      if (s.keys.count(key) > 0) elsewhere += (elsewhere.empty() ? "" : ", ") + ("[" + other + "]");
    const bool bare = TomlPath({key}) == key;
    if (bare && (sub->get_option_no_throw("--" + key) != nullptr ||
                 app_->get_option_no_throw("--" + key) != nullptr)) {
      hint = fmt::format(": --{} is a command-line option, not a config key", key);
    } else if (!elsewhere.empty()) {
      hint = fmt::format(": 'endocp {}' has no option --{} (it is a key of {})", sub->get_name(),
                         key, elsewhere);
    } else {
      size_t best = 3;  // suggest keys at most 2 edits away
      for (const auto& [candidate, unused] : section->second.keys) {
        const size_t d = EditDistance(key, candidate);
        if (d < best && d < key.size()) {
          best = d;
          hint = fmt::format("; did you mean {}?", candidate);
        }
      }
    }
    fail(fmt::format("{}: unknown key{}", name, hint));
  }
  const Key& k = found->second;
  const std::string written = name + " = " + l.source;

  // The value as CLI11 inputs: the text of each element.
  auto text = [&](const TomlValue& v) -> std::string {
    const bool number = v.type == TomlValue::Type::kInteger || v.type == TomlValue::Type::kFloat;
    const char* expected = nullptr;
    switch (k.type) {
      case ConfigType::kBool:
        if (v.type != TomlValue::Type::kBoolean) expected = "true or false";
        break;
      case ConfigType::kInt:
      case ConfigType::kInt64:
      case ConfigType::kUint64: {
        if (v.type != TomlValue::Type::kInteger) {
          expected = "an integer";
          break;
        }
        const bool fits = k.type == ConfigType::kInt     ? FitsIn<int>(v.text)
                          : k.type == ConfigType::kInt64 ? FitsIn<int64_t>(v.text)
                                                         : FitsIn<uint64_t>(v.text);
        if (!fits)
          fail(fmt::format("{}: expected {}", written,
                           k.type == ConfigType::kInt     ? IntegerRange<int>()
                           : k.type == ConfigType::kInt64 ? IntegerRange<int64_t>()
                                                          : IntegerRange<uint64_t>()));
        break;
      }
      case ConfigType::kDouble:
        if (!number) expected = "a number";
        break;
      case ConfigType::kDoubleList:
        if (!number) expected = "a number or an array of numbers";
        break;
      case ConfigType::kString:
        if (v.type != TomlValue::Type::kString) expected = "a \"string\"";
        break;
      case ConfigType::kStringList:
        if (v.type != TomlValue::Type::kString) expected = "a \"string\" or an array of strings";
        // CLI11 splits a list element written "[a,b]" into a and b.
        if (v.text.size() >= 2 && v.text.front() == '[' && v.text.back() == ']')
          fail(fmt::format("{}: a list element cannot be in [brackets]", written));
        break;
    }
    if (expected != nullptr)
      fail(fmt::format("{}: expected {}, found {}", written, expected, TomlTypeName(v.type)));
    return v.text;
  };
  std::vector<std::string> inputs;
  if (l.value.type == TomlValue::Type::kArray && IsList(k.type)) {
    if (l.value.items.empty()) {
      if (k.empty_default) return;  // the default, no values
      fail(fmt::format("{}: expected at least one value (leave the key out for the default)",
                       written));
    }
    for (const TomlValue& item : l.value.items) inputs.push_back(text(item));
  } else {
    inputs.push_back(text(l.value));
  }

  CLI::Option* option = k.option;
  if (!option->empty()) return;  // set on the command line, which wins
  try {
    option->add_result(inputs);
    option->run_callback();  // the checks and the conversion, as for the command line
  } catch (const CLI::ParseError& e) {
    fail(fmt::format("{}: {}", written, WithoutOptionName(e.what(), option->get_name())));
  }
  origins_[option] = fmt::format("config file '{}', line {}: {}", path, l.line, written);
}

}  // namespace endocp::cli
