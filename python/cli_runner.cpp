#include "python/cli_runner.h"

#include <signal.h>
#include <unistd.h>

#include <atomic>
#include <cstdio>
#include <functional>
#include <memory>
#include <mutex>
#include <optional>
#include <stdexcept>

#include <CLI/CLI.hpp>

#include "tools/endocp/commands.h"
#include "tools/endocp/config_file.h"
#include "tools/endocp/output_mode.h"

namespace endocp::cli {
std::atomic<bool> g_cancel{false};  // defined in main.cpp, which the module does not link
}  // namespace endocp::cli

namespace endocp::python {
namespace {

std::mutex g_run_mutex;  // one command at a time: g_cancel, the handler and the sink are global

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

// While alive, --json's document goes to `doc`.
class CaptureDocument {
 public:
  explicit CaptureDocument(nlohmann::ordered_json& doc) {
    endocp::cli::SetDocumentSink([&doc](const nlohmann::ordered_json& d) { doc = d; });
  }
  ~CaptureDocument() { endocp::cli::SetDocumentSink(nullptr); }
  CaptureDocument(const CaptureDocument&) = delete;
  CaptureDocument& operator=(const CaptureDocument&) = delete;
};

std::function<int()> Register(const std::string& command, CLI::App& app) {
  if (command == "simulate") return endocp::cli::RegisterSimulate(app);
  if (command == "train") return endocp::cli::RegisterTrain(app);
  if (command == "reproduce") return endocp::cli::RegisterReproduce(app);
  throw std::invalid_argument("no command '" + command + "' in the module");
}

}  // namespace

CommandRun RunCommand(const CommandCall& call) {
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
  const std::function<int()> run = Register(call.command, app);
  CLI::App* sub = app.get_subcommand(call.command);
  const auto reader = std::dynamic_pointer_cast<endocp::cli::ConfigFileReader>(
      sub->get_config_formatter());
  const std::string origin = "endocp." + call.command + "()";
  for (const auto& [key, words] : call.options) {
    // --print-config is a switch of the run, not part of the configuration a file holds.
    if (key == "print-config") {
      CLI::Option* flag = sub->get_option("--print-config");
      flag->clear();
      flag->add_result(words);
      flag->run_callback();
      continue;
    }
    reader->SetValue(sub, key, words, origin);
  }
  // The document is the call's result; --print-config prints the configuration as given.
  if (sub->get_option("--print-config")->count() == 0)
    reader->SetValue(sub, "json", {"true"}, origin);
  if (!call.config_file.empty()) reader->ApplyFile(call.config_file);
  for (const CLI::Option* option : sub->get_options()) {
    if (option->get_required() && option->count() == 0)
      throw std::invalid_argument(option->get_name() + " is required");
  }
  CommandRun result;
  result.out = sub->get_option("--out")->as<std::string>();
  CaptureDocument capture(result.document);
  std::optional<CancelOnSigint> sigint;
  if (call.cancel_on_sigint) sigint.emplace();
  result.status = run();
  return result;
}

}  // namespace endocp::python
