// Lines for people on stderr (errors, warnings, notes, progress) that can never end a run:
// a write that fails (stderr closed, a full device such as `2>/dev/full`) is dropped, and
// no exception leaves these functions, so a failure path stays a failure path.
#pragma once

#include <cstdio>
#include <string>
#include <utility>

#include <fmt/format.h>

namespace endocp::cli {

// Writes `text` to stderr as it is, ignoring any failure.
void WriteStderr(const std::string& text) noexcept;

// fmt::print(stderr, …) that never throws (a bad format string is a bug the compiler
// catches: the format is checked at compile time).
template <class... T>
void PrintErr(fmt::format_string<T...> format, T&&... args) noexcept {
  try {
    WriteStderr(fmt::format(format, std::forward<T>(args)...));
  } catch (...) {  // out of memory while formatting: the line is lost, the run goes on
  }
}

// "endocp: warning: <text>\n" on stderr.
void Warn(const std::string& text) noexcept;

// Whether everything printed on stdout (fmt's FILE* stdout and std::cout, which CLI11's
// --help, --version and the tables use) reached it: flushes both. main turns a false into
// exit status 1 naming the cause, so `endocp calibrate > /dev/full` does not exit 0.
bool StdoutWritten(std::string* why);

}  // namespace endocp::cli
