// An endocp command run in-process for the Python module (python/module.cpp): the CLI's own
// command, registered on a fresh CLI::App as main() registers it, with its options set one
// by one from the caller's values (ConfigFileReader::SetValue, with each option's own
// checks and messages) instead of parsed from a command line, so every default, check,
// message, provenance and file is the program's. Kept apart from main(), which also
// installs signal handlers and maps errors to exit codes.
#pragma once

#include <string>
#include <utility>
#include <vector>

#include <nlohmann/json.hpp>

namespace endocp::python {

struct CommandCall {
  std::string command;      // "simulate", "train" or "reproduce"
  std::string config_file;  // a TOML config file applied as --config applies it; "" = none
  // Options by their long name without "--", each with the words the command line would
  // give it ("true" for a flag). They win over the file, as the command line does.
  std::vector<std::pair<std::string, std::vector<std::string>>> options;
  bool cancel_on_sigint = false;  // SIGINT stops the run (call it so only on the main thread)
};

struct CommandRun {
  int status = 0;                  // what the command returned: 0 done, 130 stopped by SIGINT
  std::string out;                 // the value of --out, its bytes as given (the default when
                                   // not given)
  nlohmann::ordered_json document; // its --json document; null when it only printed
                                   // (print_config, help)
};

// Runs the command of `call` with --json given to a sink, so that the document comes back
// instead of being printed (the tables for people are then not printed; progress and notes
// go to stderr and stdout as the program's do). One call at a time runs (calls from several
// threads queue); each starts with endocp::cli::g_cancel false. Throws what the command
// throws: CLI::ParseError and std::invalid_argument (an unknown option or a bad value, with
// the option's message) and endocp::cli::UsageError for usage errors, other exceptions for
// failures; main() would exit 2 for the first three and 1 for the others.
CommandRun RunCommand(const CommandCall& call);

}  // namespace endocp::python
