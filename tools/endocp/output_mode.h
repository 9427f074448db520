// How a command reports, decided in one place for every command by --json and --quiet.
// The default is for people: tables and notes on stdout, progress on stderr. --json puts
// one JSON document on stdout and nothing else (docs/json.md); --quiet prints nothing but
// errors and warnings. With both, stdout carries the document and stderr only errors.
#pragma once

#include <functional>
#include <string>

#include <nlohmann/json.hpp>

#include "tools/endocp/config_registry.h"

namespace endocp::cli {

struct OutputSettings {
  bool json = false;   // one JSON document on stdout (docs/json.md)
  bool quiet = false;  // no progress, no tables, no notes: errors and warnings only
};

// Registers --quiet and, when `json_help` (what the document holds) is not empty, --json.
// Neither is a provenance key: they change what is printed, never a result.
void RegisterOutputOptions(ConfigRegistry& reg, OutputSettings& out, const std::string& json_help);

// Where --json's document goes instead of stdout while a sink is set (the Python module,
// which returns it as a dict): the sink gets it, and stdout is left alone. One command runs
// at a time in a process that sets one.
using DocumentSink = std::function<void(const nlohmann::ordered_json& doc)>;
void SetDocumentSink(DocumentSink sink);  // empty: stdout again

// The command's stdout while it runs. With --json (or --quiet), file descriptor 1 points at
// stderr (or /dev/null) from construction to destruction, so every line printed for
// people, by the command, by the library or by a child process such as the report tool,
// goes there, and only Emit writes to the real stdout. Construct it after --print-config is
// handled, before any work. Throws std::runtime_error if the descriptors cannot be set up.
class CommandOutput {
 public:
  explicit CommandOutput(const OutputSettings& settings);
  ~CommandOutput();
  CommandOutput(const CommandOutput&) = delete;
  CommandOutput& operator=(const CommandOutput&) = delete;

  bool json() const { return settings_.json; }
  // The summary tables for people are wanted (neither --json, which holds them, nor --quiet).
  bool tables() const { return !settings_.json && !settings_.quiet; }
  // Progress lines and notes on stderr are wanted (not --quiet).
  bool progress() const { return !settings_.quiet; }

  // With --json: `doc`, indented by 2 and ended by a newline, on the real stdout. Bytes of
  // strings that are not UTF-8 (a path may hold them) become U+FFFD. Otherwise nothing.
  void Emit(const nlohmann::ordered_json& doc) const;

 private:
  OutputSettings settings_;
  int saved_stdout_ = -1;  // the real stdout while fd 1 is redirected, else -1
};

}  // namespace endocp::cli
