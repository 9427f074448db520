// Command-line mistakes reported in the one style every other usage error has,
//   endocp CMD: error: MESSAGE
//   Run 'endocp CMD --help' for its options.
// with a "did you mean" for a mistyped option or command, as config files already give.
#pragma once

#include <string>
#include <vector>

#include <CLI/CLI.hpp>

namespace endocp::cli {

// The candidate at most 2 edits from `word` (and fewer edits than `word` has letters), the
// closest first in `candidates`' order; "" if there is none.
std::string Closest(const std::string& word, const std::vector<std::string>& candidates);

// Prints the error of a failed parse of `args` (the command line without argv[0]) on
// stderr and returns the exit status: 0 for --help and --version (CLI11 prints those), 2
// for every mistake.
int ReportParseError(CLI::App& app, const CLI::ParseError& e, const std::vector<std::string>& args);

}  // namespace endocp::cli
