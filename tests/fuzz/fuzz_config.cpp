// Fuzz target: TOML config files (`endocp <command> --config F`) through the real
// command-line parser: endocp's config reader (tools/endocp/config_file.h, which reads
// TOML with toml++) with every option the Register* functions of tools/endocp/ add, their
// checks and defaults.
//
// tools/endocp/ is a program, not a library, so this target links its sources except
// main.cpp (CMakeLists.txt) and builds the CLI::App with the same settings main() uses
// (MakeApp below; keep the two in step). Driving main() itself would install signal
// handlers and, for `calibrate` and `bench`, which have no --print-config, run the
// command. No command runs here:
//   simulate, train, reproduce:  parse `--config F <cmd> --print-config` and call the
//       command, which only validates the settings and prints the effective configuration;
//   calibrate, bench:            parse only.
// Input: first byte (mod 5) = the command, the rest = the file.
// Oracle: parsing (and the settings' validation) may fail only with CLI::ParseError (main()
// maps it to exit status 2; any
// other exception would reach main()'s "failed" branch, exit 1), and its message must name
// the config file byte for byte, unless it is the RequiredError of an option the file did
// not set (train's --data, calibrate's --in: the command line here gives none); and the
// printed config must be a fixed point: read back with --config it is accepted and prints
// the same text (the README promises `--print-config > my.toml` is readable by --config).
#include <fcntl.h>
#include <unistd.h>

#include <atomic>
#include <cstdint>
#include <cstdio>
#include <functional>
#include <string>
#include <vector>

#include <CLI/CLI.hpp>

#include "tests/fuzz/fuzz_common.h"
#include "tools/endocp/commands.h"
#include "tools/endocp/config_file.h"

namespace endocp::cli {
std::atomic<bool> g_cancel{false};  // defined in main.cpp, which is not linked
}  // namespace endocp::cli

namespace {

using namespace endocp::fuzz;

constexpr const char* kCommands[] = {"simulate", "train", "calibrate", "reproduce", "bench"};

struct App {
  CLI::App app{"endocp", "endocp"};
  std::function<int()> run[5];
};

// tools/endocp/main.cpp's App settings.
void MakeApp(App& a) {
  a.app.set_version_flag("--version", "fuzz");
  endocp::cli::AddConfigOption(a.app);
  a.app.require_subcommand(1);
  a.run[0] = endocp::cli::RegisterSimulate(a.app);
  a.run[1] = endocp::cli::RegisterTrain(a.app);
  a.run[2] = endocp::cli::RegisterBench(a.app);  // registration order as in main()
  a.run[3] = endocp::cli::RegisterCalibrate(a.app);
  a.run[4] = endocp::cli::RegisterReproduce(a.app);
}

// Runs `f` with stdout going to a scratch file; returns what it printed.
std::string CaptureStdout(const std::string& scratch, const std::function<void()>& f) {
  std::fflush(stdout);
  const int saved = dup(STDOUT_FILENO);
  const int fd = open(scratch.c_str(), O_RDWR | O_CREAT | O_TRUNC | O_CLOEXEC, 0600);
  if (saved < 0 || fd < 0) Finding("cannot redirect stdout to " + scratch);
  dup2(fd, STDOUT_FILENO);
  close(fd);
  f();
  std::fflush(stdout);
  dup2(saved, STDOUT_FILENO);
  close(saved);
  const std::vector<uint8_t> bytes = ReadBytes(scratch);
  return std::string(bytes.begin(), bytes.end());
}

// Parses `endocp --config <path> <command> [--print-config]` and, with --print-config,
// returns the printed configuration. Throws what the parser throws.
std::string Parse(const std::string& path, int command, const std::string& out_scratch) {
  App a;
  MakeApp(a);
  const bool prints = command == 0 || command == 1 || command == 3;
  std::vector<std::string> args = {"endocp", "--config", path, kCommands[command]};
  if (prints) args.push_back("--print-config");
  std::vector<char*> argv;
  for (std::string& s : args) argv.push_back(s.data());
  a.app.parse(static_cast<int>(argv.size()), argv.data());
  if (!prints) return "";
  const std::function<int()>& run = a.run[command == 0 ? 0 : command == 1 ? 1 : 4];
  int status = -1;
  std::string printed = CaptureStdout(out_scratch, [&] { status = run(); });
  if (status != 0) Finding("--print-config returned " + std::to_string(status));
  return printed;
}

Scratch& TheScratch() {
  static Scratch scratch;
  return scratch;
}

}  // namespace

extern "C" int LLVMFuzzerTestOneInput(const uint8_t* data, size_t size) {
  const int command = size > 0 ? data[0] % 5 : 0;
  const std::string path = TheScratch().File("config", ".toml");
  const std::string printed_path = TheScratch().File("printed", ".toml");
  const std::string out = TheScratch().File("stdout", ".txt");
  WriteBytes(path, size > 0 ? data + 1 : data, size > 0 ? size - 1 : 0);

  std::string printed;
  try {
    printed = Parse(path, command, out);
  } catch (const CLI::RequiredError&) {
    return 0;  // e.g. "--data is required": about the command line, which names no file
  } catch (const CLI::ParseError& e) {
    // The expected refusal: main() prints it and exits 2.
    const std::string message = e.what();
    if (Verbose()) std::fprintf(stderr, "  %s\n", message.c_str());
    if (message.find(path) == std::string::npos)
      Finding("a config error does not name the config file: " + message);
    return 0;
  } catch (const std::exception& e) {
    Finding(std::string("the parser threw a non-CLI11 exception (main() would exit 1, "
                        "'failed'): ") + e.what());
  } catch (...) {
    Finding("the parser threw something that is not a std::exception");
  }
  if (printed.empty()) return 0;

  // The fixed point: the printed configuration reads back to itself.
  WriteBytes(printed_path, printed.data(), printed.size());
  std::string again;
  try {
    again = Parse(printed_path, command, out);
  } catch (const std::exception& e) {
    Finding(std::string("--print-config output is not accepted by --config: ") + e.what() +
            "\n--- printed ---\n" + printed);
  }
  if (again != printed)
    Finding("--print-config output does not read back to itself\n--- first ---\n" + printed +
            "--- after reading it back ---\n" + again);
  return 0;
}
