// A strict reader for the part of TOML 1.0 that endocp's config files use, and the quoting
// --print-config writes, so that every printed string reads back byte for byte.
//
// Read: [table] and [a.b] headers; bare, quoted and dotted keys; basic strings with every
// TOML escape, literal strings, both multi-line forms; decimal, hex, octal and binary
// integers; floats (inf and nan included); booleans; arrays of those scalars, over several
// lines, with comments and a trailing comma; comments everywhere outside strings; LF and
// CRLF line ends; a UTF-8 byte order mark. Refused, with the line and what was expected:
// everything else TOML has (arrays of tables, inline tables, nested arrays, dates), and
// every malformed input (unterminated strings and arrays, bad escapes, \u0000, control
// characters, duplicate keys, tables defined twice, anything after a value on its line),
// and arrays of more than 65 536 elements.
//
// Two deliberate differences from TOML: bytes that are not UTF-8 are kept as they are in
// strings and comments, so a file path that is not UTF-8 can be configured and printed;
// and decimal integers are not limited to 64-bit signed values, as the option's type
// decides (a seed goes up to 2^64 - 1). These two are why this is not Debian's toml++
// (libtomlplusplus-dev 3.3) or toml11 (libtoml11-dev 3.7): both keep to TOML, which
// refuses non-UTF-8 strings and integers beyond int64, so `--print-config` output holding
// such a path or seed (and the provenance stored in every output file) would not read back.
#pragma once

#include <stdexcept>
#include <string>
#include <string_view>
#include <vector>

namespace endocp::cli {

struct TomlValue {
  enum class Type { kString, kInteger, kFloat, kBoolean, kArray };
  Type type = Type::kString;
  // kString: the decoded bytes. kInteger: canonical decimal ("-12", "0"), any length.
  // kFloat: as written without '_' (strtod reads it). kBoolean: "true" or "false".
  std::string text;
  std::vector<TomlValue> items;  // kArray: the elements, all scalars
};

// One header or one `key = value` line of a document, in file order.
struct TomlLine {
  bool header = false;            // a [table] header (no value)
  std::vector<std::string> path;  // header: the table; value: table path + dotted key
  TomlValue value;
  std::string source;  // the value as written, for messages (shortened if long)
  int line = 0;        // 1-based; where the header or key starts
};

// A malformed document. what() is the message without the file name.
class TomlError : public std::runtime_error {
 public:
  TomlError(int line, const std::string& message)
      : std::runtime_error(message), line_(line) {}
  int line() const { return line_; }

 private:
  int line_;
};

// Throws TomlError for anything malformed or outside the subset above.
std::vector<TomlLine> ParseToml(std::string_view text);

// `s` as a TOML basic string: " and \ escaped, control characters as \t, \n, ... or \uXXXX;
// every other byte as it is. ParseToml reads it back to exactly `s`.
std::string TomlQuote(const std::string& s);

// "what" of a value for messages: "a string", "an integer", "an array", ...
const char* TomlTypeName(TomlValue::Type type);

// A key path as TOML writes it: bare keys as they are, others quoted, joined by '.'.
std::string TomlPath(const std::vector<std::string>& path, size_t begin = 0,
                     size_t end = std::string::npos);

}  // namespace endocp::cli
