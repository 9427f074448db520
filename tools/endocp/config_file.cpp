#include "tools/endocp/config_file.h"

#include <algorithm>
#include <cstdint>
#include <cstring>
#include <fstream>
#include <limits>
#include <memory>
#include <optional>
#include <string_view>
#include <tuple>
#include <utility>

#include <fmt/format.h>
#include <toml++/toml.h>

#include "tools/endocp/usage_errors.h"
#include "tools/endocp/validators.h"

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

// "; did you mean K?" for the key of `keys` (a map by name) at most 2 edits from `key`,
// else "".
template <class Keys>
std::string DidYouMean(const std::string& key, const Keys& keys) {
  std::vector<std::string> names;
  for (const auto& [candidate, unused] : keys) names.push_back(candidate);
  const std::string near = Closest(key, names);
  return near.empty() ? "" : fmt::format("; did you mean {}?", near);
}

bool IsList(ConfigType t) { return t == ConfigType::kDoubleList || t == ConfigType::kStringList; }

bool IsBareKey(const std::string& key) {
  if (key.empty()) return false;
  for (const char c : key)
    if (!((c >= 'a' && c <= 'z') || (c >= 'A' && c <= 'Z') || (c >= '0' && c <= '9') ||
          c == '_' || c == '-'))
      return false;
  return true;
}

bool IsControl(unsigned char c) { return (c < 0x20 && c != '\t') || c == 0x7f; }

constexpr size_t kMaxSourceShown = 60;         // longer values are shortened in messages
constexpr size_t kMaxArrayElements = 1 << 16;  // far more than any option takes (H radii)
constexpr size_t kMaxLinesBack = 32;           // how far back a parse error looks for its key

// Byte offsets where each line of `text` starts; [0] is line 1.
std::vector<size_t> LineStarts(std::string_view text) {
  std::vector<size_t> starts{0};
  for (size_t i = 0; i < text.size(); ++i)
    if (text[i] == '\n') starts.push_back(i + 1);
  return starts;
}

// The byte offset of toml++'s (line, column): columns count code points.
size_t Offset(std::string_view text, const std::vector<size_t>& starts,
              const toml::source_position& p) {
  if (p.line == 0 || p.line > starts.size()) return text.size();
  size_t i = starts[p.line - 1];
  for (uint32_t column = 1; column < p.column && i < text.size(); ++column) {
    ++i;
    while (i < text.size() && (static_cast<unsigned char>(text[i]) & 0xC0) == 0x80) ++i;
  }
  return i;
}

// A value as written, on one line and at most kMaxSourceShown bytes.
std::string Shorten(std::string_view s) {
  std::string out;
  for (const char c : s) {
    if (c == '\n' || c == '\r' || c == '\t' || c == ' ') {
      if (!out.empty() && out.back() != ' ') out += ' ';
    } else {
      out += c;
    }
  }
  while (!out.empty() && out.back() == ' ') out.pop_back();
  if (out.size() > kMaxSourceShown) out = out.substr(0, kMaxSourceShown - 3) + "...";
  return out;
}

// "[simulate] out" for a key in a table, "out" for a key outside any.
std::string KeyName(const std::vector<std::string>& path) {
  if (path.size() < 2) return TomlPath(path);
  return "[" + TomlPath(path, 0, path.size() - 1) + "] " + TomlPath(path, path.size() - 1);
}

std::optional<toml::table> TryParse(std::string_view text) {
  try {
    return toml::parse(text);
  } catch (const toml::parse_error&) {
    return std::nullopt;
  }
}

// The path of the table holding the key `probe` (a table of `t` or of its arrays of tables).
bool FindKey(const toml::table& t, std::string_view probe, std::vector<std::string>& path) {
  for (const auto& [key, node] : t) {
    if (key.str() == probe) return true;
    path.emplace_back(key.str());
    if (const toml::table* sub = node.as_table(); sub != nullptr && FindKey(*sub, probe, path))
      return true;
    if (const toml::array* array = node.as_array(); array != nullptr && !array->empty())
      if (const toml::table* last = array->back().as_table(); last != nullptr &&
                                                              FindKey(*last, probe, path))
        return true;
    path.pop_back();
  }
  return false;
}

// The keys of a one-entry document: the dotted key of `x.y = 0` or the table of `[x.y]`.
std::vector<std::string> OnlyPath(const toml::table& t) {
  std::vector<std::string> path;
  for (const toml::table* table = &t; table != nullptr && table->size() == 1;) {
    path.emplace_back(table->begin()->first.str());
    table = table->begin()->second.as_table();
  }
  return path;
}

// The key of a `key = value` line: the dotted key before one of its '=' that toml++
// reads as a key. Empty if the line holds none.
std::vector<std::string> KeyOfLine(std::string_view line) {
  for (size_t eq = line.find('='); eq != std::string_view::npos; eq = line.find('=', eq + 1))
    if (const std::optional<toml::table> t = TryParse(std::string(line.substr(0, eq + 1)) + " 0"))
      return OnlyPath(*t);
  return {};
}

// The node at `path` in `t`, or nullptr.
const toml::node* At(const toml::table& t, const std::vector<std::string>& path) {
  const toml::node* node = &t;
  for (const std::string& key : path) {
    const toml::table* table = node->as_table();
    node = table == nullptr ? nullptr : table->get(key);
    if (node == nullptr) return nullptr;
  }
  return node;
}

// The entry of the document that a parse error is in.
struct ErrorPlace {
  std::string name;      // "[simulate] out", or "[simulate]" for a header; "" if not found
  uint32_t line = 0;     // the line the entry starts on
  uint32_t earlier = 0;  // the line that already set this key or table, if one did
};

// toml++ names only the line of an error, so this finds the entry that line is part of:
// the entry starts on the last line k before which the document parses (checked with
// toml++, plus a probe key that shows the table the entry is in), and its key or table
// header is at the start of line k.
ErrorPlace FindErrorPlace(std::string_view text, uint32_t error_line) {
  const std::vector<size_t> starts = LineStarts(text);
  if (error_line == 0 || error_line > starts.size()) return {};
  constexpr std::string_view kProbe = "endocp-probe-key-4f1c";
  for (uint32_t k = error_line; k >= 1 && error_line - k < kMaxLinesBack; --k) {
    const std::string head = std::string(text.substr(0, starts[k - 1])) + "\n" +
                             std::string(kProbe) + " = 0\n";
    const std::optional<toml::table> before = TryParse(head);
    if (!before) continue;
    const size_t end = k < starts.size() ? starts[k] : text.size();
    const std::string_view line = text.substr(starts[k - 1], end - starts[k - 1]);
    ErrorPlace place;
    place.line = k;
    std::vector<std::string> path;
    const size_t first = line.find_first_not_of(" \t");
    if (first != std::string_view::npos && line[first] == '[') {
      if (const std::optional<toml::table> header = TryParse(line)) path = OnlyPath(*header);
      if (path.empty()) return {};
      place.name = "[" + TomlPath(path) + "]";
    } else {
      const std::vector<std::string> key = KeyOfLine(line);
      if (key.empty()) return {};
      FindKey(*before, kProbe, path);
      path.insert(path.end(), key.begin(), key.end());
      place.name = KeyName(path);
    }
    if (const toml::node* node = At(*before, path)) place.earlier = node->source().begin.line;
    return place;
  }
  return {};
}

// A plain word on what toml++'s error means for endocp's users, or "".
std::string Hint(const std::string& description, std::string_view text, size_t offset) {
  if (description.find("not representable in 64 bits") != std::string::npos)
    return fmt::format("; TOML integers are 64-bit signed, at most {} (2^63 - 1), so a seed or "
                       "other unsigned option above that cannot be written in TOML",
                       kMaxTomlInteger);
  if (description.find("invalid utf-8") != std::string::npos)
    return "; a TOML file is UTF-8 text, so a path that is not valid UTF-8 cannot come from a "
           "config file: give it on the command line";
  if (description.find("end-of-file") != std::string::npos)
    return " (unterminated: the file ends before the value is closed)";
  const bool at_line_end = offset < text.size() && (text[offset] == '\n' || text[offset] == '\r');
  if (at_line_end && description.find("string") != std::string::npos)
    return " (an unterminated string: expected its closing quote before the end of the line)";
  return "";
}

// What is wrong at a parse error: where (FindErrorPlace), then toml++'s description and a
// plain word on what it means for endocp's users, or endocp's own words for a key or table
// set twice.
std::string ParseErrorMessage(const toml::parse_error& e, std::string_view text) {
  const std::string description(e.description());
  const ErrorPlace place = FindErrorPlace(text, e.source().begin.line);
  std::string where = place.name;
  if (!where.empty() && place.line != e.source().begin.line)
    where += fmt::format(" (from line {})", place.line);
  if (place.earlier != 0 && description.find("redefine") != std::string::npos)
    return fmt::format("{}: {} (first on line {})", where,
                       place.name.back() == ']' ? "the table is defined twice" : "duplicate key",
                       place.earlier);
  const size_t offset = Offset(text, LineStarts(text), e.source().begin);
  return (where.empty() ? "" : where + ": ") + description + Hint(description, text, offset);
}

const char* TypeName(const toml::node& n) {
  switch (n.type()) {
    case toml::node_type::string: return "a string";
    case toml::node_type::integer: return "an integer";
    case toml::node_type::floating_point: return "a float";
    case toml::node_type::boolean: return "a boolean";
    case toml::node_type::array: return "an array";
    case toml::node_type::table: return n.as_table()->is_inline() ? "an inline table" : "a table";
    case toml::node_type::date: return "a date";
    case toml::node_type::time: return "a time";
    case toml::node_type::date_time: return "a date-time";
    case toml::node_type::none: break;
  }
  return "a value";
}

// Every key of `root` (parsed from `text`) and every table the sections cannot hold, as
// Items.
template <class Item, class Known>
void Collect(const toml::table& root, std::string_view text, const Known& known,
             std::vector<Item>& items) {
  const std::vector<size_t> starts = LineStarts(text);
  auto add = [&](const toml::node& node, std::vector<std::string> path, const toml::node* value,
                 std::string what) {
    const toml::source_position begin = node.source().begin;
    const size_t from = Offset(text, starts, begin);
    const size_t to = std::max(from, Offset(text, starts, node.source().end));
    items.push_back(Item{begin.line, begin.column, std::move(path), value,
                         Shorten(text.substr(from, to - from)), std::move(what)});
  };
  for (const auto& [key, node] : root) {
    const std::string name(key.str());
    const toml::table* section = node.as_table();
    if (section == nullptr || section->is_inline()) {
      if (node.is_array_of_tables())
        add(node, {name}, nullptr,
            fmt::format("[[{}]]: an array of tables; endocp's sections are single tables, "
                        "e.g. [simulate]", TomlPath({name})));
      else
        add(node, {name}, nullptr,
            fmt::format("{}: a key outside any section; keys go in the section of their "
                        "command, e.g. [simulate]", TomlPath({name})));
      continue;
    }
    if (!known(name)) {
      add(node, {name}, nullptr, "");
      continue;
    }
    for (const auto& [sub_key, sub] : *section) {
      std::vector<std::string> path{name, std::string(sub_key.str())};
      const toml::table* table = sub.as_table();
      if (table != nullptr && !table->is_inline())
        add(sub, std::move(path), nullptr, "");
      else
        add(sub, std::move(path), &sub, "");
    }
  }
}

}  // namespace

std::string TomlQuote(const std::string& s) {
  std::string out = "\"";
  for (const char ch : s) {
    const auto c = static_cast<unsigned char>(ch);
    switch (c) {
      case '"': out += "\\\""; break;
      case '\\': out += "\\\\"; break;
      case '\b': out += "\\b"; break;
      case '\t': out += "\\t"; break;
      case '\n': out += "\\n"; break;
      case '\f': out += "\\f"; break;
      case '\r': out += "\\r"; break;
      default:
        // NUL cannot occur: argv cannot hold it and the reader refuses it.
        if (IsControl(c)) {
          out += fmt::format("\\u{:04X}", c);
        } else {
          out += ch;
        }
    }
  }
  return out + "\"";
}

std::string TomlPath(const std::vector<std::string>& path, size_t begin, size_t end) {
  std::string out;
  end = std::min(end, path.size());
  for (size_t i = begin; i < end; ++i) {
    if (i > begin) out += '.';
    out += IsBareKey(path[i]) ? path[i] : TomlQuote(path[i]);
  }
  return out;
}

void AddConfigOption(CLI::App& app) {
  app.set_config("--config", "",
                 "Read options from a TOML 1.0 file; keys go in a section named after the "
                 "subcommand, e.g. [simulate], and are the option names without -- "
                 "(see configs/ and docs/file_format.md)",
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

struct ConfigFileReader::Item {
  uint32_t line = 0, column = 0;  // where it starts in the file, 1-based
  std::vector<std::string> path;  // from the document's root
  const toml::node* value = nullptr;  // a key of a known section; else a table or key
  std::string source;                 // the value as written (Shorten)
  std::string what;                   // that the sections cannot hold: why, if not unknown
};

std::vector<CLI::ConfigItem> ConfigFileReader::from_config(std::istream& input) const {
  ApplyStream(NextPath(), input);
  return {};
}

void ConfigFileReader::ApplyFile(const std::string& path) const {
  std::ifstream input(path, std::ios::binary);
  if (!input) throw CLI::FileError::Missing(path);  // the command line's message for --config
  ApplyStream(path, input);
}

void ConfigFileReader::SetValue(const CLI::App* sub, const std::string& key,
                                const std::vector<std::string>& inputs,
                                const std::string& origin) const {
  const auto section = sections_.find(sub->get_name());
  if (section == sections_.end())
    throw std::invalid_argument(fmt::format("{}: 'endocp {}' has no options", origin, sub->get_name()));
  const auto found = section->second.keys.find(key);
  if (found == section->second.keys.end()) {
    const std::string hint = DidYouMean(key, section->second.keys);
    throw std::invalid_argument(fmt::format("{}: '{}' is not an option of 'endocp {}'{}", origin,
                                            key, sub->get_name(), hint));
  }
  const Key& k = found->second;
  if (!IsList(k.type) && inputs.size() != 1)
    throw std::invalid_argument(fmt::format("{}: {} takes one value, got {}", origin, key,
                                            inputs.size()));
  if (IsList(k.type) && inputs.empty()) return;  // the default: an empty list
  CLI::Option* option = k.option;
  option->clear();
  option->add_result(inputs);
  // The checks and the conversion, as for the command line, with its messages; the value
  // counts as the command line's (a later config file does not override it).
  option->run_callback();
}

void ConfigFileReader::ApplyStream(const std::string& path, std::istream& input) const {
  std::string text;
  char buffer[1 << 16];
  while (input.read(buffer, sizeof buffer), input.gcount() > 0) {
    text.append(buffer, static_cast<size_t>(input.gcount()));
    if (text.size() > kMaxConfigBytes)
      throw CLI::ConfigError(fmt::format("config file '{}': larger than {} MiB, so not a config "
                                         "file", path, kMaxConfigBytes >> 20));
  }
  if (input.bad()) throw CLI::ConfigError(fmt::format("config file '{}': read error", path));

  toml::table document;
  try {
    document = toml::parse(text);
  } catch (const toml::parse_error& e) {
    Fail(path, static_cast<int>(e.source().begin.line), ParseErrorMessage(e, text));
  }
  std::vector<Item> items;
  Collect(document, text, [&](const std::string& name) { return sections_.count(name) > 0; },
          items);
  // In file order, so that the first error of the file is the one reported.
  std::sort(items.begin(), items.end(), [](const Item& a, const Item& b) {
    return std::tie(a.line, a.column) < std::tie(b.line, b.column);
  });
  for (const Item& item : items) Apply(path, item);
}

void ConfigFileReader::Apply(const std::string& path, const Item& item) const {
  auto fail = [&](const std::string& what) { Fail(path, static_cast<int>(item.line), what); };
  if (!item.what.empty()) fail(item.what);
  const std::string table = TomlPath(item.path, 0, item.value == nullptr ? item.path.size() : 1);
  const auto section = sections_.find(item.path[0]);
  if (item.value == nullptr)
    fail(fmt::format("unknown section [{}]; the sections are {}", table, KnownSections()));

  const std::string& key = item.path[1];
  const std::string name = KeyName(item.path);
  const auto found = section->second.keys.find(key);
  if (found == section->second.keys.end()) {
    CLI::App* sub = section->second.app;
    std::string hint = fmt::format(" (the keys are the options of 'endocp {} --help', without "
                                   "the --)", sub->get_name());
    std::string elsewhere;
    for (const auto& [other, s] : sections_)
      if (s.keys.count(key) > 0) elsewhere += (elsewhere.empty() ? "" : ", ") + ("[" + other + "]");
    if (IsBareKey(key) && (sub->get_option_no_throw("--" + key) != nullptr ||
                           app_->get_option_no_throw("--" + key) != nullptr)) {
      hint = fmt::format(": --{} is a command-line option, not a config key", key);
    } else if (!elsewhere.empty()) {
      hint = fmt::format(": 'endocp {}' has no option --{} (it is a key of {})", sub->get_name(),
                         key, elsewhere);
    } else {
      hint = DidYouMean(key, section->second.keys);
    }
    fail(fmt::format("{}: unknown key{}", name, hint));
  }
  const Key& k = found->second;
  const toml::node& value = *item.value;
  const std::string written = name + " = " + item.source;

  // The value as CLI11 inputs: the text of each element, as the command line would give it.
  auto input = [&](const toml::node& v, bool in_array) -> std::string {
    const char* expected = nullptr;
    std::string out;
    switch (k.type) {
      case ConfigType::kBool:
        if (v.is_boolean()) out = *v.value<bool>() ? "true" : "false";
        else expected = "true or false";
        break;
      case ConfigType::kInt:
      case ConfigType::kInt64:
      case ConfigType::kUint64: {
        if (!v.is_integer()) {
          expected = "an integer";
          break;
        }
        const int64_t i = *v.value<int64_t>();
        const int64_t lo = k.type == ConfigType::kInt     ? std::numeric_limits<int>::min()
                           : k.type == ConfigType::kInt64 ? std::numeric_limits<int64_t>::min()
                                                          : 0;
        const int64_t hi = k.type == ConfigType::kInt ? std::numeric_limits<int>::max()
                                                      : static_cast<int64_t>(kMaxTomlInteger);
        if (i < lo || i > hi)
          fail(fmt::format("{}: expected an integer from {} to {}", written, lo, hi));
        out = std::to_string(i);
        break;
      }
      case ConfigType::kDouble:
      case ConfigType::kDoubleList:
        if (v.is_integer()) out = std::to_string(*v.value<int64_t>());
        else if (v.is_floating_point()) out = fmt::format("{}", *v.value<double>());
        else expected = k.type == ConfigType::kDouble ? "a number" : "a number or an array of numbers";
        break;
      case ConfigType::kString:
      case ConfigType::kStringList:
        if (!v.is_string()) {
          expected = k.type == ConfigType::kString ? "a \"string\"" : "a \"string\" or an array of strings";
          break;
        }
        out = *v.value<std::string>();
        if (out.find('\0') != std::string::npos)
          fail(fmt::format("{}: a string cannot hold U+0000 (NUL)", written));
        // CLI11 splits a list element written "[a,b]" into a and b.
        if (k.type == ConfigType::kStringList && out.size() >= 2 && out.front() == '[' &&
            out.back() == ']')
          fail(fmt::format("{}: a list element cannot be in [brackets]", written));
        break;
    }
    if (expected != nullptr)
      fail(fmt::format("{}: expected {}, found {}", written, expected,
                       in_array && v.is_array() ? "an array of arrays" : TypeName(v)));
    return out;
  };
  std::vector<std::string> inputs;
  const toml::array* array = value.as_array();
  if (array != nullptr && IsList(k.type)) {
    if (array->empty()) {
      if (k.empty_default) return;  // the default, no values
      fail(fmt::format("{}: expected at least one value (leave the key out for the default)",
                       written));
    }
    if (array->size() > kMaxArrayElements)
      fail(fmt::format("{}: an array of more than {} elements", written, kMaxArrayElements));
    for (const toml::node& element : *array) inputs.push_back(input(element, true));
  } else {
    inputs.push_back(input(value, false));
  }

  CLI::Option* option = k.option;
  if (!option->empty()) return;  // set on the command line, which wins
  try {
    option->add_result(inputs);
    option->run_callback();  // the checks and the conversion, as for the command line
  } catch (const CLI::ParseError& e) {
    fail(fmt::format("{}: {}", written, WithoutOptionName(e.what(), option->get_name())));
  }
  origins_[option] = fmt::format("config file '{}', line {}: {}", path, item.line, written);
}

}  // namespace endocp::cli
