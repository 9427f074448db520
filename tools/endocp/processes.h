// The processes a command runs on: one without mpirun, R MPI ranks under it (cluster/).
// Every rank parses the same command line and runs the same command; the commands that
// can run distributed (simulate, train) split their work here and rank 0 alone prints,
// holds the journal and writes the output.
#pragma once

#include <memory>
#include <string>
#include <utility>
#include <vector>

#include "common/collective.h"
#include "engine/journal.h"

namespace endocp::cli {

using endocp::AgreedError;  // common/collective.h

// The run's processes; SerialCollective unless main set others (the Python module and the
// tests call the commands in-process, serially).
Collective& Processes();
void SetProcesses(Collective* processes);  // not owned; null restores the serial default

// The journal of `out`, opened for a distributed run: rank 0 opens it as OpenJournal does
// (lock, identity, resume) and every other rank attaches to it. Then each rank checks that
// it sees the directory rank 0 opened, through a file rank 0 writes there with a fresh
// token, so an `<out>.parts/` on a filesystem the ranks do not share is refused before any
// work (AgreedError, exit 2, naming the ranks that cannot see it). An error of rank 0 is
// thrown on every rank as AgreedError with its exit code (2 for a UsageError or
// std::invalid_argument, 1 else), so every rank ends alike; rank 0 prints it. Serial:
// exactly OpenJournal.
std::unique_ptr<RunJournal> OpenRunJournal(const std::string& out, const std::string& config_toml,
                                           bool resume,
                                           const std::vector<RunJournal::InputFile>& inputs = {});

// The exit status main() gives an exception: 2 for bad input (UsageError,
// std::invalid_argument, an output that cannot be written), 1 for every other failure.
int CliExitCode(const std::exception& e);

// RunOnRoot (common/collective.h) over the run's processes, with CliExitCode: `work` on
// rank 0 (writing the output, committing, removing the journal), every rank ending alike.
template <class Work>
void OnRoot(Work&& work) {
  RunOnRoot(Processes(), std::forward<Work>(work), CliExitCode);
}

// AgreeOnOutcome (common/collective.h) over the run's processes.
inline bool AgreeOnOutcome(const std::string& failure, bool cancelled) {
  return endocp::AgreeOnOutcome(Processes(), failure, cancelled);
}

}  // namespace endocp::cli
