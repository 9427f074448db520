#include "tools/endocp/validators.h"

#include <charconv>
#include <cmath>
#include <cstdint>
#include <cstdlib>
#include <limits>
#include <string>
#include <type_traits>

#include <fmt/format.h>

#include "common/atomic_file.h"
#include "tools/endocp/commands.h"

namespace endocp::cli {

void CheckOutputPath(const char* option, const std::string& out,
                     const std::vector<std::string>& inputs) {
  std::string problem = OutputTargetProblem(out);
  for (size_t i = 0; i < inputs.size() && problem.empty(); ++i)
    problem = SameFileProblem(out, inputs[i]);
  if (!problem.empty()) throw UsageError(fmt::format("{}: {}; nothing was written", option, problem));
}

namespace {

// The whole text as a double; false if it is not a number.
bool ParseNumber(const std::string& text, double& value) {
  if (text.empty()) return false;
  char* end = nullptr;
  value = std::strtod(text.c_str(), &end);
  return end == text.c_str() + text.size();
}

// A check that `text` is a number with `accept(value)`; `expected` completes "expected ...".
template <class Accept>
CLI::Validator NumberCheck(const std::string& description, const std::string& expected,
                           Accept accept) {
  return CLI::Validator(
      [expected, accept](std::string& text) -> std::string {
        double value = 0;
        if (!ParseNumber(text, value) || !accept(value))
          return fmt::format("expected {}, got {}", expected, text);
        return "";
      },
      description);
}

}  // namespace

CLI::Validator FiniteNumber() {
  return NumberCheck("", "a finite number", [](double v) { return std::isfinite(v); });
}

template <class T>
CLI::Validator IntegerOf() {
  constexpr T kMax = std::is_unsigned_v<T> ? static_cast<T>(kMaxTomlInteger)
                                           : std::numeric_limits<T>::max();
  const std::string expected =
      fmt::format("an integer from {} to {}", std::numeric_limits<T>::min(), kMax);
  return CLI::Validator(
      [expected](std::string& text) -> std::string {
        const char* begin = text.c_str();
        const char* end = begin + text.size();
        if (begin != end && *begin == '+') ++begin;  // from_chars takes '-' only
        T value{};
        const auto [stop, error] = std::from_chars(begin, end, value);
        if (begin == end || error != std::errc() || stop != end || value > kMax) {
          // A number with a fraction (1.5, 2e-1) is not rounded: say that a whole number
          // was expected, without a range it may well be inside.
          // Text that is no number at all ("ten") gets no range either: the option's own
          // bounds, not the type's, are what the user needs, and --help shows them.
          double number = 0;
          if (!ParseNumber(text, number) ||
              (std::isfinite(number) && number != std::trunc(number)))
            return fmt::format("expected an integer, got {}", text);
          return fmt::format("expected {}, got {}", expected, text);
        }
        text = std::to_string(value);
        return "";
      },
      "");
}

template CLI::Validator IntegerOf<int>();
template CLI::Validator IntegerOf<int64_t>();
template CLI::Validator IntegerOf<uint64_t>();

CLI::Validator InputFile() {
  return CLI::Validator([](std::string& path) { return InputFileProblem(path); }, "FILE");
}

CLI::Validator Within(const Bounds& bounds) {
  return NumberCheck(bounds.Describe(), bounds.Expected(),
                     [bounds](double v) { return bounds.Contains(v); });
}

}  // namespace endocp::cli
