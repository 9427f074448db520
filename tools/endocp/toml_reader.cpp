#include "tools/endocp/toml_reader.h"

#include <algorithm>
#include <cstdint>
#include <map>
#include <utility>

#include <fmt/format.h>

namespace endocp::cli {
namespace {

constexpr size_t kMaxSourceShown = 60;  // longer values are shortened in messages
constexpr size_t kMaxArrayElements = 1 << 16;  // far more than any option takes (H radii)

bool IsDigit(char c) { return c >= '0' && c <= '9'; }
bool IsAlpha(char c) { return (c >= 'a' && c <= 'z') || (c >= 'A' && c <= 'Z'); }
bool IsBareKeyChar(char c) { return IsAlpha(c) || IsDigit(c) || c == '_' || c == '-'; }
// Characters of an unquoted value: numbers, booleans, and enough of a date to name it.
bool IsTokenChar(char c) { return IsBareKeyChar(c) || c == '+' || c == '.' || c == ':'; }
bool IsControl(unsigned char c) { return (c < 0x20 && c != '\t') || c == 0x7f; }

int HexValue(char c) {
  if (IsDigit(c)) return c - '0';
  if (c >= 'a' && c <= 'f') return c - 'a' + 10;
  if (c >= 'A' && c <= 'F') return c - 'A' + 10;
  return -1;
}

void AppendUtf8(std::string& out, uint32_t cp) {
  if (cp < 0x80) {
    out += static_cast<char>(cp);
  } else if (cp < 0x800) {
    out += static_cast<char>(0xC0 | (cp >> 6));
    out += static_cast<char>(0x80 | (cp & 0x3F));
  } else if (cp < 0x10000) {
    out += static_cast<char>(0xE0 | (cp >> 12));
    out += static_cast<char>(0x80 | ((cp >> 6) & 0x3F));
    out += static_cast<char>(0x80 | (cp & 0x3F));
  } else {
    out += static_cast<char>(0xF0 | (cp >> 18));
    out += static_cast<char>(0x80 | ((cp >> 12) & 0x3F));
    out += static_cast<char>(0x80 | ((cp >> 6) & 0x3F));
    out += static_cast<char>(0x80 | (cp & 0x3F));
  }
}

// The value as written, on one line and at most kMaxSourceShown bytes.
std::string Shorten(std::string_view s) {
  std::string out;
  for (char c : s) {
    if (c == '\n' || c == '\r' || c == '\t' || c == ' ') {
      if (!out.empty() && out.back() != ' ') out += ' ';
    } else {
      out += c;
    }
  }
  if (out.size() > kMaxSourceShown) out = out.substr(0, kMaxSourceShown - 3) + "...";
  return out;
}

// 1979-05-27... or 07:32...
bool LooksLikeDate(std::string_view t) {
  auto digits = [&](size_t from, size_t n) {
    for (size_t i = from; i < from + n; ++i)
      if (i >= t.size() || !IsDigit(t[i])) return false;
    return true;
  };
  return (digits(0, 4) && t.size() > 4 && t[4] == '-') ||
         (digits(0, 2) && t.size() > 2 && t[2] == ':');
}

// Digits with single '_' between them, from t[i]; returns the end, or npos if a '_' is not
// between two digits. No digits at all returns i.
size_t DigitRun(std::string_view t, size_t i, int base) {
  const size_t start = i;
  while (i < t.size()) {
    const int d = HexValue(t[i]);
    if (d >= 0 && d < base) {
      ++i;
    } else if (t[i] == '_') {
      const bool between = i > start && i + 1 < t.size() && HexValue(t[i + 1]) >= 0 &&
                           HexValue(t[i + 1]) < base;
      if (!between) return std::string_view::npos;
      ++i;
    } else {
      break;
    }
  }
  return i;
}

std::string WithoutUnderscores(std::string_view t) {
  std::string out;
  for (char c : t)
    if (c != '_') out += c;
  return out;
}

// An unquoted value: a boolean, an integer or a float. Returns "" or what is wrong.
std::string ClassifyToken(std::string_view t, TomlValue& v) {
  if (t == "true" || t == "false") {
    v.type = TomlValue::Type::kBoolean;
    v.text = std::string(t);
    return "";
  }
  for (const char* special : {"inf", "+inf", "-inf", "nan", "+nan", "-nan"}) {
    if (t == special) {
      v.type = TomlValue::Type::kFloat;
      v.text = std::string(t);
      return "";
    }
  }
  if (LooksLikeDate(t)) return fmt::format("'{}': dates and times are not supported", t);
  const std::string invalid = fmt::format("invalid value '{}': expected a number, true, "
                                          "false, a \"string\" or an [array]", t);
  if (t.size() > 2 && t[0] == '0' && (t[1] == 'x' || t[1] == 'o' || t[1] == 'b')) {
    const int base = t[1] == 'x' ? 16 : t[1] == 'o' ? 8 : 2;
    const size_t end = DigitRun(t, 2, base);
    if (end != t.size()) return invalid;
    uint64_t value = 0;
    for (char c : t.substr(2)) {
      if (c == '_') continue;
      const auto d = static_cast<uint64_t>(HexValue(c));
      if (value > (UINT64_MAX - d) / static_cast<uint64_t>(base))
        return fmt::format("the integer {} does not fit in 64 bits", t);
      value = value * static_cast<uint64_t>(base) + d;
    }
    v.type = TomlValue::Type::kInteger;
    v.text = std::to_string(value);
    return "";
  }
  size_t i = 0;
  const bool negative = !t.empty() && t[0] == '-';
  if (!t.empty() && (t[0] == '+' || t[0] == '-')) i = 1;
  const size_t int_end = DigitRun(t, i, 10);
  if (int_end == std::string_view::npos || int_end == i) return invalid;
  if (t[i] == '0' && int_end - i > 1)
    return fmt::format("'{}': leading zeros are not allowed in a number", t);
  size_t j = int_end;
  bool is_float = false;
  if (j < t.size() && t[j] == '.') {
    const size_t frac_end = DigitRun(t, j + 1, 10);
    if (frac_end == std::string_view::npos || frac_end == j + 1) return invalid;
    j = frac_end;
    is_float = true;
  }
  if (j < t.size() && (t[j] == 'e' || t[j] == 'E')) {
    ++j;
    if (j < t.size() && (t[j] == '+' || t[j] == '-')) ++j;
    const size_t exp_end = DigitRun(t, j, 10);
    if (exp_end == std::string_view::npos || exp_end == j) return invalid;
    j = exp_end;
    is_float = true;
  }
  if (j != t.size()) return invalid;
  if (is_float) {
    v.type = TomlValue::Type::kFloat;
    v.text = WithoutUnderscores(t);
    return "";
  }
  std::string digits = WithoutUnderscores(t.substr(i, int_end - i));
  v.type = TomlValue::Type::kInteger;
  v.text = (negative && digits != "0" ? "-" : "") + digits;
  return "";
}

class Parser {
 public:
  explicit Parser(std::string_view s) : s_(s) {}

  std::vector<TomlLine> Parse() {
    if (s_.substr(0, 3) == "\xEF\xBB\xBF") pos_ = 3;
    std::vector<std::string> table;
    std::vector<TomlLine> out;
    for (;;) {
      SkipSpaces();
      if (AtEnd()) break;
      if (Peek() == '#') {
        SkipComment();
        continue;
      }
      if (AtNewline()) {
        SkipNewline();
        continue;
      }
      TomlLine l;
      l.line = line_;
      if (Peek() == '[') {
        if (Peek(1) == '[')
          Fail("arrays of tables ([[...]]) are not supported; write one [section] per command");
        ++pos_;
        SkipSpaces();
        l.header = true;
        l.path = KeyPath();
        SkipSpaces();
        if (Peek() != ']')
          Fail(fmt::format("expected ']' to close the table header, found {}", Describe()));
        ++pos_;
        EndOfLine("after the table header");
        DefineHeader(l.path, l.line);
        table = l.path;
      } else {
        const std::vector<std::string> key = KeyPath();
        SkipSpaces();
        if (Peek() != '=')
          Fail(fmt::format("expected '=' after the key {}, found {}", TomlPath(key), Describe()));
        ++pos_;
        SkipSpaces();
        l.path = table;
        l.path.insert(l.path.end(), key.begin(), key.end());
        context_ = Context(l.path) + ": ";
        const size_t start = pos_;
        l.value = Value(false);
        l.source = Shorten(s_.substr(start, pos_ - start));
        EndOfLine("after the value");
        context_.clear();
        DefineValue(table.size(), l.path, l.line);
      }
      out.push_back(std::move(l));
    }
    return out;
  }

 private:
  enum class Def { kValue, kHeader, kDotted, kImplicit };
  struct Defined {
    Def def;
    int line;
  };

  bool AtEnd() const { return pos_ >= s_.size(); }
  char Peek(size_t ahead = 0) const {
    return pos_ + ahead < s_.size() ? s_[pos_ + ahead] : '\0';
  }
  bool AtNewline() const {
    return !AtEnd() && (Peek() == '\n' || (Peek() == '\r' && Peek(1) == '\n'));
  }
  void SkipNewline() {
    pos_ += Peek() == '\r' ? 2 : 1;
    ++line_;
  }
  void SkipSpaces() {
    while (!AtEnd() && (Peek() == ' ' || Peek() == '\t')) ++pos_;
  }
  void SkipComment() {  // from '#' to the end of the line, the newline excluded
    ++pos_;
    while (!AtEnd() && !AtNewline()) {
      const auto c = static_cast<unsigned char>(Peek());
      if (IsControl(c)) Fail(fmt::format("control character U+{:04X} in a comment", c));
      ++pos_;
    }
  }
  // Spaces, comments and newlines, as between the elements of an array.
  void SkipBlank() {
    for (;;) {
      SkipSpaces();
      if (!AtEnd() && Peek() == '#') {
        SkipComment();
      } else if (AtNewline()) {
        SkipNewline();
      } else {
        return;
      }
    }
  }
  void EndOfLine(const char* after) {
    SkipSpaces();
    if (!AtEnd() && Peek() == '#') SkipComment();
    if (AtEnd()) return;
    if (AtNewline()) {
      SkipNewline();
      return;
    }
    Fail(fmt::format("expected the end of the line or a # comment {}, found {}", after,
                     Describe()));
  }

  std::string Describe() const {
    if (AtEnd()) return "the end of the file";
    if (AtNewline()) return "the end of the line";
    const auto c = static_cast<unsigned char>(Peek());
    if (IsControl(c)) return fmt::format("the control character U+{:04X}", c);
    if (c >= 0x80) return fmt::format("the byte 0x{:02X}", c);
    return fmt::format("'{}'", static_cast<char>(c));
  }

  [[noreturn]] void Fail(const std::string& what) const { Fail(line_, what); }
  [[noreturn]] void Fail(int line, const std::string& what) const {
    throw TomlError(line, context_ + what);
  }

  // "[simulate] out" for a key in a table, "out" for a key outside any.
  static std::string Context(const std::vector<std::string>& path) {
    if (path.size() < 2) return TomlPath(path);
    return "[" + TomlPath(path, 0, path.size() - 1) + "] " + TomlPath(path, path.size() - 1);
  }

  std::vector<std::string> KeyPath() {
    std::vector<std::string> path{SimpleKey()};
    for (;;) {
      SkipSpaces();
      if (AtEnd() || Peek() != '.') return path;
      ++pos_;
      SkipSpaces();
      path.push_back(SimpleKey());
    }
  }

  std::string SimpleKey() {
    if (!AtEnd() && (Peek() == '"' || Peek() == '\'')) {
      const char q = Peek();
      if (Peek(1) == q && Peek(2) == q) Fail("a key cannot be a multi-line string");
      return q == '"' ? BasicString() : LiteralString();
    }
    const size_t start = pos_;
    while (!AtEnd() && IsBareKeyChar(Peek())) ++pos_;
    if (pos_ == start)
      Fail(fmt::format("expected a key (letters, digits, '-', '_', or a quoted string), found {}",
                       Describe()));
    return std::string(s_.substr(start, pos_ - start));
  }

  void CheckStringChar(unsigned char c) const {
    if (IsControl(c))
      Fail(fmt::format("control character U+{:04X} in a string (write it as \\u{:04X} in a "
                       "\"...\" string)", c, c));
  }

  // After a '\' in a basic string: appends the escaped character.
  void Escape(std::string& out) {
    ++pos_;
    if (AtEnd()) Fail("unterminated string: the file ends after a '\\'");
    const char e = Peek();
    switch (e) {
      case 'b': out += '\b'; break;
      case 't': out += '\t'; break;
      case 'n': out += '\n'; break;
      case 'f': out += '\f'; break;
      case 'r': out += '\r'; break;
      case '"': out += '"'; break;
      case '\\': out += '\\'; break;
      case 'u':
      case 'U': {
        const int digits = e == 'u' ? 4 : 8;
        ++pos_;
        uint32_t cp = 0;
        for (int i = 0; i < digits; ++i) {
          const int d = AtEnd() ? -1 : HexValue(Peek());
          if (d < 0)
            Fail(fmt::format("the escape \\{} needs {} hex digits, found {}", e, digits,
                             Describe()));
          cp = cp * 16 + static_cast<uint32_t>(d);
          ++pos_;
        }
        if (cp == 0) Fail("\\u0000 (NUL) is not allowed in a string");
        if (cp > 0x10FFFF || (cp >= 0xD800 && cp <= 0xDFFF))
          Fail(fmt::format("the escape \\{} gives U+{:X}, which is not a Unicode scalar value",
                           e, cp));
        AppendUtf8(out, cp);
        return;
      }
      default:
        Fail(fmt::format("invalid escape: '\\' followed by {} (TOML has \\b \\t \\n \\f \\r \\\" "
                         "\\\\ \\uXXXX \\UXXXXXXXX; write a backslash as \\\\ or use a "
                         "'literal string')", Describe()));
    }
    ++pos_;
  }

  std::string BasicString() {
    const int start_line = line_;
    ++pos_;
    std::string out;
    for (;;) {
      if (AtEnd() || AtNewline())
        Fail(start_line, "unterminated string: expected a closing '\"' before the end of the line");
      const auto c = static_cast<unsigned char>(Peek());
      if (c == '"') {
        ++pos_;
        return out;
      }
      if (c == '\\') {
        Escape(out);
        continue;
      }
      CheckStringChar(c);
      out += static_cast<char>(c);
      ++pos_;
    }
  }

  std::string LiteralString() {
    const int start_line = line_;
    ++pos_;
    std::string out;
    for (;;) {
      if (AtEnd() || AtNewline())
        Fail(start_line, "unterminated string: expected a closing \"'\" before the end of the line");
      const auto c = static_cast<unsigned char>(Peek());
      if (c == '\'') {
        ++pos_;
        return out;
      }
      CheckStringChar(c);
      out += static_cast<char>(c);
      ++pos_;
    }
  }

  // """...""" (escapes) or '''...''' (none). A newline right after the opening delimiter is
  // dropped, CRLF becomes LF, and in """ a '\' at the end of a line removes the line break and
  // the white space after it.
  std::string MultiLineString(char q) {
    const int start_line = line_;
    pos_ += 3;
    if (AtNewline()) SkipNewline();
    std::string out;
    for (;;) {
      if (AtEnd())
        Fail(start_line, fmt::format("unterminated multi-line string: expected a closing {0}{0}{0}", q));
      if (Peek() == q && Peek(1) == q && Peek(2) == q) {
        size_t n = 3;
        while (Peek(n) == q) ++n;
        if (n > 5) Fail(fmt::format("more than five {} in a row in a multi-line string", q));
        out.append(n - 3, q);  // up to two quotes just inside the closing delimiter
        pos_ += n;
        return out;
      }
      if (AtNewline()) {
        SkipNewline();
        out += '\n';
        continue;
      }
      const auto c = static_cast<unsigned char>(Peek());
      if (c == '\\' && q == '"') {
        size_t p = pos_ + 1;
        while (p < s_.size() && (s_[p] == ' ' || s_[p] == '\t')) ++p;
        const bool line_end = p < s_.size() && (s_[p] == '\n' || (s_[p] == '\r' &&
                                                                 p + 1 < s_.size() && s_[p + 1] == '\n'));
        if (line_end) {
          pos_ = p;
          for (;;) {
            if (AtNewline()) {
              SkipNewline();
            } else if (!AtEnd() && (Peek() == ' ' || Peek() == '\t')) {
              ++pos_;
            } else {
              break;
            }
          }
        } else {
          Escape(out);
        }
        continue;
      }
      CheckStringChar(c);
      out += static_cast<char>(c);
      ++pos_;
    }
  }

  TomlValue Array() {
    const int start_line = line_;
    ++pos_;
    TomlValue v;
    v.type = TomlValue::Type::kArray;
    for (;;) {
      SkipBlank();
      if (AtEnd()) Fail(start_line, "unterminated array: expected ']'");
      if (Peek() == ']') break;
      if (v.items.size() == kMaxArrayElements)
        Fail(fmt::format("an array of more than {} elements", kMaxArrayElements));
      v.items.push_back(Value(true));
      SkipBlank();
      if (AtEnd()) Fail(start_line, "unterminated array: expected ']'");
      if (Peek() == ',') {
        ++pos_;
        continue;
      }
      if (Peek() == ']') break;
      Fail(fmt::format("expected ',' or ']' after an element of the array, found {}", Describe()));
    }
    ++pos_;
    return v;
  }

  TomlValue Value(bool in_array) {
    TomlValue v;
    const char c = AtEnd() ? '\0' : Peek();
    if (c == '"' || c == '\'') {
      v.type = TomlValue::Type::kString;
      const bool multi_line = Peek(1) == c && Peek(2) == c;
      v.text = multi_line ? MultiLineString(c) : c == '"' ? BasicString() : LiteralString();
      return v;
    }
    if (c == '[') {
      if (in_array) Fail("arrays of arrays are not supported: expected a number, string or boolean");
      return Array();
    }
    if (c == '{')
      Fail("inline tables ({...}) are not supported: write each key on its own line in the "
           "section");
    const size_t start = pos_;
    while (!AtEnd() && IsTokenChar(Peek())) ++pos_;
    if (pos_ == start)
      Fail(fmt::format("expected a value (a number, true, false, a \"string\" or an [array]), "
                       "found {}", Describe()));
    const std::string error = ClassifyToken(s_.substr(start, pos_ - start), v);
    if (!error.empty()) Fail(error);
    return v;
  }

  void DefineHeader(const std::vector<std::string>& path, int line) {
    for (size_t n = 1; n < path.size(); ++n) {
      const std::vector<std::string> prefix(path.begin(), path.begin() + static_cast<long>(n));
      const auto it = defined_.find(prefix);
      if (it == defined_.end()) {
        defined_.emplace(prefix, Defined{Def::kImplicit, line});
      } else if (it->second.def == Def::kValue) {
        Fail(line, fmt::format("table [{}]: {} already has a value (line {}), so it cannot be a "
                               "table", TomlPath(path), TomlPath(prefix), it->second.line));
      }
    }
    const auto it = defined_.find(path);
    if (it == defined_.end()) {
      defined_.emplace(path, Defined{Def::kHeader, line});
      return;
    }
    switch (it->second.def) {
      case Def::kImplicit:
        it->second = Defined{Def::kHeader, line};
        return;
      case Def::kHeader:
        Fail(line, fmt::format("table [{}] is defined twice (first on line {})", TomlPath(path),
                               it->second.line));
      case Def::kDotted:
        Fail(line, fmt::format("table [{}] was already defined by dotted keys on line {}",
                               TomlPath(path), it->second.line));
      case Def::kValue:
        Fail(line, fmt::format("table [{}]: {} already has a value (line {})", TomlPath(path),
                               TomlPath(path), it->second.line));
    }
  }

  // `path` = the current table's `table_size` keys + the dotted key.
  void DefineValue(size_t table_size, const std::vector<std::string>& path, int line) {
    for (size_t n = table_size + 1; n < path.size(); ++n) {
      const std::vector<std::string> prefix(path.begin(), path.begin() + static_cast<long>(n));
      const auto it = defined_.find(prefix);
      if (it == defined_.end()) {
        defined_.emplace(prefix, Defined{Def::kDotted, line});
      } else if (it->second.def == Def::kValue) {
        Fail(line, fmt::format("{}: {} already has a value (line {}), so it cannot hold keys",
                               Context(path), TomlPath(prefix), it->second.line));
      } else if (it->second.def == Def::kHeader) {
        Fail(line, fmt::format("{}: table [{}] has its own header (line {}); set its keys there",
                               Context(path), TomlPath(prefix), it->second.line));
      } else {
        it->second.def = Def::kDotted;
      }
    }
    const auto it = defined_.find(path);
    if (it == defined_.end()) {
      defined_.emplace(path, Defined{Def::kValue, line});
    } else if (it->second.def == Def::kValue) {
      Fail(line, fmt::format("{}: duplicate key (first set on line {})", Context(path),
                             it->second.line));
    } else {
      Fail(line, fmt::format("{}: this key is already a table (line {})", Context(path),
                             it->second.line));
    }
  }

  std::string_view s_;
  size_t pos_ = 0;
  int line_ = 1;
  std::string context_;  // "[table] key: " while a value is read
  std::map<std::vector<std::string>, Defined> defined_;
};

}  // namespace

std::vector<TomlLine> ParseToml(std::string_view text) { return Parser(text).Parse(); }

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
        // Other control characters as \uXXXX. (NUL cannot occur: neither argv nor the reader
        // can produce it.) Bytes >= 0x80 stay as they are, UTF-8 or not.
        if (IsControl(c)) {
          out += fmt::format("\\u{:04X}", c);
        } else {
          out += ch;
        }
    }
  }
  return out + "\"";
}

const char* TomlTypeName(TomlValue::Type type) {
  switch (type) {
    case TomlValue::Type::kString: return "a string";
    case TomlValue::Type::kInteger: return "an integer";
    case TomlValue::Type::kFloat: return "a float";
    case TomlValue::Type::kBoolean: return "a boolean";
    case TomlValue::Type::kArray: return "an array";
  }
  return "a value";
}

std::string TomlPath(const std::vector<std::string>& path, size_t begin, size_t end) {
  std::string out;
  end = std::min(end, path.size());
  for (size_t i = begin; i < end; ++i) {
    const std::string& key = path[i];
    bool bare = !key.empty();
    for (char c : key) bare = bare && IsBareKeyChar(c);
    if (i > begin) out += '.';
    out += bare ? key : TomlQuote(key);
  }
  return out;
}

}  // namespace endocp::cli
