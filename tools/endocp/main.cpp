// endocp: parallel batch simulation of interactive multi-agent MPC with conformal
// prediction. This file only dispatches subcommands and maps errors to exit codes.
#include <csignal>
#include <cstring>
#include <unistd.h>

#include <exception>
#include <functional>
#include <memory>
#include <string>
#include <utility>
#include <vector>

#include <fmt/format.h>

#include "cluster/launch.h"
#include "common/atomic_file.h"
#include "engine/h5_output.h"
#include "tools/endocp/commands.h"
#include "tools/endocp/config_file.h"
#include "tools/endocp/console.h"
#include "tools/endocp/processes.h"
#include "tools/endocp/usage_errors.h"

namespace endocp::cli {
std::atomic<bool> g_cancel{false};
}  // namespace endocp::cli

namespace {

void OnSignal(int) {
  // First signal: ask for a clean stop. Second: leave at once.
  if (endocp::cli::g_cancel.exchange(true)) _exit(130);
  const char msg[] = "\nendocp: stopping after the episodes in flight (signal again to abort)\n";
  ssize_t ignored = write(STDERR_FILENO, msg, sizeof(msg) - 1);
  (void)ignored;
}

// CLI11 reads --config only before the subcommand; accept it anywhere by moving it first.
std::vector<std::string> HoistConfig(int argc, char** argv) {
  std::vector<std::string> front, rest;
  for (int i = 1; i < argc; ++i) {
    const std::string a = argv[i];
    if (a == "--config" && i + 1 < argc) {
      front.push_back(a);
      front.push_back(argv[++i]);
    } else if (a.rfind("--config=", 0) == 0) {
      front.push_back(a);
    } else {
      rest.push_back(a);
    }
  }
  front.insert(front.end(), rest.begin(), rest.end());
  return front;
}

}  // namespace

// Under mpirun, an error every rank met alike (the same command line, or shared through
// AgreedError) is printed by rank 0 and every rank exits with its code; any other error is
// one rank's, which the others, waiting in a collective, cannot see: it is printed with the
// rank's name and ends the whole run (MPI_Abort, which mpirun reports naming the rank).
int Fail(const endocp::Collective& ranks, const std::string& command, const char* kind,
         const char* what, int code, bool agreed) {
  if (!ranks.distributed()) {
    endocp::cli::PrintErr("{}: {}: {}\n", command, kind, what);
    return code;
  }
  if (agreed || ranks.operations() == 0) {
    if (ranks.rank() == 0) endocp::cli::PrintErr("{}: {}: {}\n", command, kind, what);
    return code;
  }
  endocp::cli::PrintErr("{} ({}): {}: {}\n", command, ranks.Describe(), kind, what);
  std::fflush(stderr);
  endocp::AbortProcesses(ranks, code);
}

// The exit status of a command that returned `code`: 1 instead of 0 when what it printed on
// stdout did not all arrive there (a full device, a closed pipe), naming the cause.
int CheckedExit(const std::string& command, int code) {
  std::string why;
  if (endocp::cli::StdoutWritten(&why)) return code;
  endocp::cli::PrintErr("{}: failed: cannot write to standard output: {}\n", command, why);
  return code == 0 ? 1 : code;
}

int RunCommand(int argc, char** argv, std::string& command);

int main(int argc, char** argv) {
  std::string command = "endocp";
  const int code = RunCommand(argc, argv, command);
  return CheckedExit(command, code);
}

// The exit status of the exception the command ended with (the mapping every command
// shares): usage errors 2, failures 1; a damaged unit or a refused write gets a hint.
int ExitFor(std::exception_ptr error, const endocp::Collective& ranks, const std::string& command) {
  using endocp::cli::PrintErr;
  try {
    std::rethrow_exception(error);
  } catch (const endocp::AgreedError& e) {
    return Fail(ranks, command, e.code == 2 ? "error" : "failed", e.what(), e.code, true);
  } catch (const endocp::cli::UsageError& e) {
    return Fail(ranks, command, "error", e.what(), 2, false);
  } catch (const endocp::OutputRefused& e) {
    return Fail(ranks, command, "error", e.what(), 2, false);
  } catch (const std::invalid_argument& e) {
    return Fail(ranks, command, "error", e.what(), 2, false);
  } catch (const endocp::DamagedData& e) {
    if (ranks.distributed()) return Fail(ranks, command, "failed", e.what(), 1, false);
    PrintErr("{}: failed: {}\n", command, e.what());
    if (std::strstr(e.what(), ".parts/") != nullptr) {
      PrintErr("{}: that unit of the journal is damaged: delete it, then run the same command "
               "with --resume again to redo its work\n", command);
    }
    return 1;
  } catch (const endocp::WriteFailure& e) {
    if (ranks.distributed()) return Fail(ranks, command, "failed", e.what(), 1, false);
    PrintErr("{}: failed: {}\n", command, e.what());
    if (command != "endocp calibrate" && command != "endocp bench" && command != "endocp merge") {
      PrintErr("{}: the completed work is kept in <out>.parts/; once there is room, run the "
               "same command again with --resume to continue\n", command);
    }
    return 1;
  } catch (const std::exception& e) {
    return Fail(ranks, command, "failed", e.what(), 1, false);
  }
}

// The program's app and every command, each registered with its run function.
struct Program {
  CLI::App app{
      "endocp: safe multi-agent planning under endogenous distribution shift.\n"
      "Runs batches of interactive bicycle-agent episodes (each agent an MPC that keeps clear\n"
      "of the others' predicted positions, tightened by conformal radii q) in parallel, and\n"
      "streams every trajectory and prediction into one HDF5 file.",
      "endocp"};
  std::vector<std::pair<std::string, std::function<int()>>> commands;

  Program() {
    const std::string version = endocp::cli::VersionText();
    app.set_version_flag("--version", version);
    endocp::cli::AddConfigOption(app);  // before the subcommands, which share its reader
    app.require_subcommand(1);
    app.footer("Run 'endocp <command> --help' for the options of a command.");
    commands = {{"simulate", endocp::cli::RegisterSimulate(app)},
                {"train", endocp::cli::RegisterTrain(app)},
                {"bench", endocp::cli::RegisterBench(app)},
                {"calibrate", endocp::cli::RegisterCalibrate(app)},
                {"reproduce", endocp::cli::RegisterReproduce(app)},
                {"verify", endocp::cli::RegisterVerify(app)},
                {"merge", endocp::cli::RegisterMerge(app)},
                {"plot", endocp::cli::RegisterPlot(app)}};
    for (CLI::App* sub : app.get_subcommands({})) sub->set_version_flag("--version", version);
  }
};

// Parses the command line and runs the command; `command` becomes "endocp <name>".
int RunCommand(int argc, char** argv, std::string& command) {
  endocp::DisableHdf5CloseAtExit();
  std::unique_ptr<endocp::Collective> processes;
  try {
    processes = endocp::StartProcesses(&argc, &argv);
  } catch (const std::exception& e) {
    endocp::cli::PrintErr("endocp: error: {}\n", e.what());
    return 2;
  }
  endocp::cli::SetProcesses(processes.get());
  const endocp::Collective& ranks = *processes;
  Program program;
  struct sigaction sa {};
  sa.sa_handler = OnSignal;
  sigemptyset(&sa.sa_mask);
  sigaction(SIGINT, &sa, nullptr);
  sigaction(SIGTERM, &sa, nullptr);

  std::vector<std::string> args = HoistConfig(argc, argv);
  std::vector<const char*> cargs{argv[0]};
  for (const std::string& a : args) cargs.push_back(a.c_str());
  try {
    program.app.parse(static_cast<int>(cargs.size()), const_cast<char**>(cargs.data()));
    for (const CLI::App* sub : program.app.get_subcommands()) command += " " + sub->get_name();
    for (const auto& [name, run] : program.commands)
      if (program.app.got_subcommand(name)) return run();
    return 2;
  } catch (const CLI::ParseError& e) {
    // --help/--version exit 0; every usage error exits 2, like the checks below. Every
    // rank parses the same line: rank 0 prints.
    if (ranks.rank() != 0) return e.get_exit_code() == 0 ? 0 : 2;
    return endocp::cli::ReportParseError(program.app, e, args);
  } catch (...) {
    return ExitFor(std::current_exception(), ranks, command);
  }
}
