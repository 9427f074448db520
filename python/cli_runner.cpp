#include "python/cli_runner.h"

#include <signal.h>
#include <unistd.h>

#include <atomic>
#include <cstdio>
#include <mutex>
#include <optional>

#include <CLI/CLI.hpp>

#include "tools/endocp/commands.h"
#include "tools/endocp/config_file.h"

namespace endocp::cli {
std::atomic<bool> g_cancel{false};  // defined in main.cpp, which the module does not link
}  // namespace endocp::cli

namespace endocp::python {
namespace {

std::mutex g_run_mutex;  // one command at a time: g_cancel and the signal handler are global

void OnSigint(int) {
  if (endocp::cli::g_cancel.exchange(true)) return;  // already stopping
  const char msg[] = "\nendocp: stopping after the episodes in flight\n";
  ssize_t ignored = write(STDERR_FILENO, msg, sizeof(msg) - 1);
  (void)ignored;
}

// While alive, SIGINT runs OnSigint; the previous handler is put back on destruction.
class CancelOnSigint {
 public:
  CancelOnSigint() {
    struct sigaction sa {};
    sa.sa_handler = OnSigint;
    sigemptyset(&sa.sa_mask);
    installed_ = sigaction(SIGINT, &sa, &previous_) == 0;
  }
  ~CancelOnSigint() {
    if (installed_) sigaction(SIGINT, &previous_, nullptr);
  }
  CancelOnSigint(const CancelOnSigint&) = delete;
  CancelOnSigint& operator=(const CancelOnSigint&) = delete;

 private:
  struct sigaction previous_ {};
  bool installed_ = false;
};

}  // namespace

CliRun RunSimulate(const std::vector<std::string>& args, bool cancel_on_sigint) {
  const std::lock_guard<std::mutex> lock(g_run_mutex);
  // The command prints with C stdio; flush it so that its lines come before whatever the
  // caller prints next, even after an exception.
  struct FlushStdio {
    ~FlushStdio() {
      std::fflush(stdout);
      std::fflush(stderr);
    }
  } flush;
  endocp::cli::g_cancel = false;
  CLI::App app{"endocp (the Python module's in-process run)", "endocp"};
  endocp::cli::AddConfigOption(app);  // before the subcommand, which shares its reader
  app.require_subcommand(1);
  const std::function<int()> simulate = endocp::cli::RegisterSimulate(app);

  std::vector<const char*> argv{"endocp"};
  for (const std::string& a : args) argv.push_back(a.c_str());
  CliRun run;
  try {
    app.parse(static_cast<int>(argv.size()), const_cast<char**>(argv.data()));
  } catch (const CLI::ParseError& e) {
    if (e.get_exit_code() != 0) throw;
    app.exit(e);  // --help: printed on stdout, as by the program
    return run;
  }
  const CLI::App* sub = app.get_subcommand("simulate");
  run.out = sub->get_option("--out")->as<std::string>();
  std::optional<CancelOnSigint> sigint;
  if (cancel_on_sigint) sigint.emplace();
  run.status = simulate();
  run.ran = sub->get_option("--print-config")->count() == 0;
  return run;
}

}  // namespace endocp::python
