// `endocp simulate` run in-process for the Python module (python/module.cpp): the CLI's own
// command, registered on a fresh CLI::App as main() registers it and parsed from an
// argument list, so every option, check and message is the program's. Kept apart from
// main(), which also installs signal handlers and maps errors to exit codes.
#pragma once

#include <string>
#include <vector>

namespace endocp::python {

struct CliRun {
  int status = 0;    // what the command returned: 0 done, 130 stopped by SIGINT (g_cancel)
  bool ran = false;  // false when --help or --print-config only printed
  std::string out;   // the value of --out (the default when not given)
};

// Runs `endocp simulate` with `args` (the words after "endocp", "simulate" among them; a
// "--config FILE" pair must come first, as main() moves it). One call at a time runs
// (calls from several threads queue); each starts with endocp::cli::g_cancel false. With
// `cancel_on_sigint` (call it so only on the thread that handles signals), SIGINT sets
// g_cancel while the command runs, instead of calling the previous handler, which is put
// back afterwards: the command stops after the episodes in flight and returns 130.
// Throws what the command throws: CLI::ParseError (other than --help) and
// endocp::cli::UsageError and std::invalid_argument for usage errors, other exceptions for
// failures; main() would exit 2 for the first three and 1 for the others.
CliRun RunSimulate(const std::vector<std::string>& args, bool cancel_on_sigint);

}  // namespace endocp::python
