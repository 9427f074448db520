// The processes a command runs on: one without mpirun, R MPI ranks under it (cluster/).
// Every rank parses the same command line and runs the same command; the commands that
// can run distributed (simulate, train) split their work here and rank 0 alone prints,
// holds the journal and writes the output.
#pragma once

#include <functional>
#include <memory>
#include <stdexcept>
#include <string>
#include <vector>

#include "common/collective.h"
#include "engine/journal.h"

namespace endocp::cli {

// An error that every rank of a distributed run meets at once (the journal refused by rank 0,
// a failure of one rank shared with all): every rank exits with `code`, rank 0 prints it.
struct AgreedError : std::runtime_error {
  AgreedError(int exit_code, const std::string& what) : std::runtime_error(what), code(exit_code) {}
  int code;
};

// The run's processes; SerialCollective unless main set others (the Python module and the
// tests call the commands in-process, serially).
Collective& Processes();
void SetProcesses(Collective* processes);  // not owned; null restores the serial default

// The journal of `out`, opened for a distributed run: rank 0 opens it as OpenJournal does
// (lock, identity, resume) and every other rank attaches to it. Then each rank checks that
// it sees the directory rank 0 opened, through a file rank 0 writes there with a fresh
// token, so an `<out>.parts/` on a filesystem the ranks do not share is refused (UsageError
// naming the ranks that cannot see it) before any work. An error of rank 0 is thrown on
// every rank (UsageError or std::invalid_argument, as OpenJournal throws it), so every rank
// ends with the same exit code; rank 0 prints it. Serial: exactly OpenJournal.
std::unique_ptr<RunJournal> OpenRunJournal(const std::string& out, const std::string& config_toml,
                                           bool resume,
                                           const std::vector<RunJournal::InputFile>& inputs = {});

// The outcome every rank must agree on after its share of the work: `failure` is this
// rank's error ("" if none), `cancelled` whether it was interrupted. Rank 0 gets every
// failure, each named by its rank; throws AgreedError (exit 1) on every rank if any rank
// failed; returns whether any rank was cancelled. Serial: rethrows nothing, returns
// `cancelled` (the caller has rethrown its own error already).
bool AgreeOnOutcome(const std::string& failure, bool cancelled);

}  // namespace endocp::cli
