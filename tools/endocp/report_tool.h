// The report tool (tools/report/endocp_report.py, installed under share/endocp/report) and
// the Python interpreter that runs it. Nothing here bakes in a source path: the tool is
// found relative to the running binary, the interpreter from the user's choice.
#pragma once

#include <string>
#include <vector>

namespace endocp::cli {

// `relative` (e.g. "report/endocp_report.py") under the data directory beside the running
// binary: <binary dir>/../share/endocp for an installed binary (GNUInstallDirs' bindir and
// datadir) and for one in the build tree (which stages the files there). Empty when absent.
std::string FindDataFile(const std::string& relative);

// The interpreter for the report tool, first of: `flag` (--python), `env` (ENDOCP_PYTHON),
// then python3 on `path` (PATH). A name without '/' is looked up on `path`. `source` names
// where it came from; `error` (path empty) says why no interpreter was found.
struct PythonChoice {
  std::string path;    // executable to run
  std::string source;  // "--python", "ENDOCP_PYTHON" or "PATH"
  std::string error;   // set when path is empty
  bool fallback = false;  // FindReportPython chose its fallback (source says why)
  // FindReportPython: the first report module `path` cannot import, "" when it has all.
  std::string missing;
};
PythonChoice FindPython(const std::string& flag, const char* env, const char* path);

// The first of h5py, numpy, matplotlib that `python` cannot import; empty when all import.
std::string MissingReportModule(const std::string& python);

// The interpreter that runs the report tool: FindPython's choice, except that when nothing
// was chosen explicitly (no --python, no ENDOCP_PYTHON) and python3 on `path` is missing or
// cannot import the modules (a pyenv or virtualenv shim, say), `fallback` — the interpreter
// scripts/install-deps.sh equips, Debian's /usr/bin/python3 — is used if it can; `source`
// then says why. An explicit choice is never second-guessed.
PythonChoice FindReportPython(const std::string& flag, const char* env, const char* path,
                              const std::string& fallback = "/usr/bin/python3");

// Runs `argv` (argv[0] an executable path) and returns its exit status, -1 when it could
// not start or did not exit normally. `quiet` sends its stdout and stderr to /dev/null.
int RunProgram(const std::vector<std::string>& argv, bool quiet = false);

}  // namespace endocp::cli
