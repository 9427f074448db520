// Subcommands of the endocp program. Each Register* adds its options to the app and
// returns the function to run after a successful parse.
#pragma once

#include <atomic>
#include <functional>
#include <string>

#include <CLI/CLI.hpp>

namespace endocp::cli {

// Set by SIGINT/SIGTERM; long-running commands stop issuing work when it is true.
extern std::atomic<bool> g_cancel;

// Thrown for bad user input; main prints "endocp <cmd>: error: <what>" and exits 2.
struct UsageError : std::runtime_error {
  using std::runtime_error::runtime_error;
};

std::function<int()> RegisterSimulate(CLI::App& app);
std::function<int()> RegisterTrain(CLI::App& app);
std::function<int()> RegisterBench(CLI::App& app);
std::function<int()> RegisterCalibrate(CLI::App& app);

std::string LibraryVersions();

}  // namespace endocp::cli
