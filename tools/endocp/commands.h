// Subcommands of the endocp program. Each Register* adds its options to the app and
// returns the function to run after a successful parse.
#pragma once

#include <atomic>
#include <functional>
#include <memory>
#include <string>

#include <CLI/CLI.hpp>

#include "engine/h5_output.h"
#include "engine/journal.h"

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
std::function<int()> RegisterReproduce(CLI::App& app);
std::function<int()> RegisterVerify(CLI::App& app);
std::function<int()> RegisterMerge(CLI::App& app);
std::function<int()> RegisterPlot(CLI::App& app);

std::string LibraryVersions();

// Refuses, as a UsageError (exit 2) naming `option`, an output path that exists and is not
// a regular file (a device, a FIFO, a directory, a symbolic link) or that is one of
// `inputs` under any name (the same device and inode). Commands call it before any work.
void CheckOutputPath(const char* option, const std::string& out,
                     const std::vector<std::string>& inputs = {});

// "A:B", "A:" (to the end) or "" (everything) → [begin, end), end = −1 for "to the end".
// A malformed or empty range is a UsageError naming `option`.
void ParseEpisodeRange(const std::string& text, const char* option, int64_t& begin,
                       int64_t& end);

// "endocp <version> (<commit>, <ISA>, <compiler>)": what a resumed run must have been made by.
std::string CodeVersion();

// The text of `--version` (every command): version, commit, compiler, build type, ISA
// level, compile flags and library versions, one line each.
std::string VersionText();

// The build on one line (version, commit, compiler, build type, ISA, flags): the
// provenance of files without root attributes for it (the `training` text of a model file).
std::string BuildSummary();

// Sets the build's part of a file's provenance: version, commit, library versions,
// compiler, flags and ISA level (the run's own part, config and seed, is the caller's).
void FillBuildProvenance(RunProvenance& provenance);

// The crash-safety journal of `out` (engine/journal.h) for a command whose effective
// configuration is `config_toml` and which reads `inputs` (each must hold the same bytes on
// resume); a journal that cannot be created is a UsageError (exit 2).
std::unique_ptr<RunJournal> OpenJournal(const std::string& out, const std::string& config_toml,
                                        bool resume,
                                        const std::vector<RunJournal::InputFile>& inputs = {});

// RunJournal::Remove, with its warning (someone else's files left in the directory) on
// stderr.
void RemoveJournal(RunJournal& journal);

// Creates the output file (an unwritable path is a UsageError: exit 2) and writes the run
// provenance: version, commit, the effective configuration, library versions and seed, and
// for a shard (`shard` not null) its episode range.
std::unique_ptr<H5Output> CreateOutput(const std::string& path, const H5Settings& settings,
                                       const std::string& config_toml, uint64_t seed,
                                       const RunProvenance* shard = nullptr);

}  // namespace endocp::cli
