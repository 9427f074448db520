#include "tools/endocp/output_mode.h"

#include "tools/endocp/processes.h"

#include <fcntl.h>
#include <unistd.h>

#include <cerrno>
#include <cstdio>
#include <cstring>
#include <stdexcept>
#include <utility>

namespace endocp::cli {

void RegisterOutputOptions(ConfigRegistry& reg, OutputSettings& out, const std::string& json_help) {
  if (!json_help.empty())
    reg.AddFlag("json", out.json, json_help + "; only it goes to stdout, notes and progress go "
                "to stderr (schema: docs/json.md)", false);
  reg.AddFlag("quiet", out.quiet, "Print nothing but errors and warnings: no progress, no "
              "tables (with --json, the document still goes to stdout)", false);
}

namespace {
DocumentSink& Sink() {
  static DocumentSink sink;
  return sink;
}
}  // namespace

void SetDocumentSink(DocumentSink sink) { Sink() = std::move(sink); }

CommandOutput::CommandOutput(const OutputSettings& settings) : settings_(settings) {
  // Under mpirun only rank 0 reports; the others print errors alone.
  if (Processes().rank() != 0) settings_ = {false, true};
  if (!settings_.json && !settings_.quiet) return;
  if (Sink() && !settings_.quiet) return;  // the document goes to the sink: stdout stays
  std::fflush(stdout);
  const int target = settings_.json ? dup(STDERR_FILENO) : open("/dev/null", O_WRONLY | O_CLOEXEC);
  saved_stdout_ = target < 0 ? -1 : fcntl(STDOUT_FILENO, F_DUPFD_CLOEXEC, 3);
  if (target < 0 || saved_stdout_ < 0 || dup2(target, STDOUT_FILENO) < 0) {
    const int error = errno;
    if (target >= 0) close(target);
    if (saved_stdout_ >= 0) close(saved_stdout_);
    saved_stdout_ = -1;
    throw std::runtime_error(std::string("cannot set up stdout for --json/--quiet: ") +
                             std::strerror(error));
  }
  close(target);
}

CommandOutput::~CommandOutput() {
  if (saved_stdout_ < 0) return;
  std::fflush(stdout);
  dup2(saved_stdout_, STDOUT_FILENO);
  close(saved_stdout_);
}

void CommandOutput::Emit(const nlohmann::ordered_json& doc) const {
  if (!settings_.json) return;
  if (Sink()) {
    Sink()(doc);
    return;
  }
  const std::string text = doc.dump(2, ' ', false, nlohmann::ordered_json::error_handler_t::replace) + "\n";
  const int fd = saved_stdout_ >= 0 ? saved_stdout_ : STDOUT_FILENO;
  std::fflush(stdout);
  size_t done = 0;
  while (done < text.size()) {
    const ssize_t n = write(fd, text.data() + done, text.size() - done);
    if (n < 0 && errno == EINTR) continue;
    if (n <= 0) throw std::runtime_error(std::string("cannot write the JSON document to stdout: ") +
                                         std::strerror(errno));
    done += static_cast<size_t>(n);
  }
}

}  // namespace endocp::cli
