#include "tools/endocp/processes.h"

#include <unistd.h>

#include <chrono>

#include <fmt/format.h>

#include "common/atomic_file.h"
#include "tools/endocp/commands.h"

namespace endocp::cli {
namespace {

SerialCollective g_serial;
Collective* g_processes = &g_serial;

std::string FreshToken() {
  char host[256] = {};
  gethostname(host, sizeof host - 1);
  const auto now = std::chrono::steady_clock::now().time_since_epoch().count();
  return fmt::format("endocp journal of pid {} on {} at {}", getpid(), host, now);
}

}  // namespace

Collective& Processes() { return *g_processes; }

int CliExitCode(const std::exception& e) {
  if (dynamic_cast<const UsageError*>(&e) != nullptr ||
      dynamic_cast<const OutputRefused*>(&e) != nullptr)
    return 2;
  return ExitCodeOf(e);
}
void SetProcesses(Collective* processes) { g_processes = processes != nullptr ? processes : &g_serial; }

std::unique_ptr<RunJournal> OpenRunJournal(const std::string& out, const std::string& config_toml,
                                           bool resume,
                                           const std::vector<RunJournal::InputFile>& inputs) {
  Collective& ranks = Processes();
  if (!ranks.distributed()) return OpenJournal(out, config_toml, resume, inputs);
  // Rank 0 opens (or is refused) and tells the others: "<exit code> <message>", or the token
  // of its check file.
  std::unique_ptr<RunJournal> journal;
  std::string outcome;
  if (ranks.rank() == 0) {
    try {
      journal = OpenJournal(out, config_toml, resume, inputs);
      const std::string token = FreshToken();
      journal->WriteToken(token);
      outcome = "0 " + token;
    } catch (const UsageError& e) {
      outcome = fmt::format("2 {}", e.what());
    } catch (const std::invalid_argument& e) {
      outcome = fmt::format("2 {}", e.what());
    } catch (const std::exception& e) {
      outcome = fmt::format("1 {}", e.what());
    }
  }
  ranks.Broadcast(outcome, 0);
  if (outcome.rfind("0 ", 0) != 0) throw AgreedError(outcome[0] - '0', outcome.substr(2));
  if (ranks.rank() != 0) journal = RunJournal::Attach(out);
  const bool sees = journal->ShowsToken(outcome.substr(2));
  const std::vector<std::string> seen = GatherStrings(ranks, sees ? "1" : "0");
  std::string blind;
  for (int r = 0; r < ranks.size(); ++r)
    if (seen[r] != "1") blind += fmt::format("{}{}", blind.empty() ? "" : ", ", r);
  if (blind.empty()) return journal;
  if (ranks.rank() == 0 && !journal->resumed()) RemoveJournal(*journal);  // it holds nothing yet
  throw AgreedError(
      2, fmt::format("--out: the ranks do not share the journal directory '{}': rank(s) {} of {} "
                     "do not see the file 'ranks.txt' that rank 0 wrote there, so their work would be "
                     "lost; put --out on a filesystem every node mounts at the same path (NFS, "
                     "Lustre, GPFS, BeeGFS), and run every rank from the same working directory "
                     "if --out is relative",
                     journal->directory(), blind, ranks.size()));
}


}  // namespace endocp::cli
