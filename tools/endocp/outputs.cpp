// The files a command writes: its output (with the run's provenance) and its crash-safety
// journal, created alike by every command (commands.h).
#include <Eigen/Core>
#include <fmt/format.h>
#include <oneapi/tbb/version.h>

#include "common/atomic_file.h"
#include "engine/h5_output.h"
#include "solvers/mpc_solver.h"
#include "tools/endocp/commands.h"
#include "tools/endocp/console.h"

namespace endocp::cli {

std::string LibraryVersions() {
  return fmt::format("tbb={}, eigen={}.{}.{}, ipopt={}, hdf5={}, fmt={}.{}.{}",
                     TBB_runtime_version(), EIGEN_WORLD_VERSION, EIGEN_MAJOR_VERSION,
                     EIGEN_MINOR_VERSION, IpoptVersion(), Hdf5Version(), FMT_VERSION / 10000,
                     FMT_VERSION / 100 % 100, FMT_VERSION % 100);
}

std::unique_ptr<H5Output> CreateOutput(const std::string& path, const H5Settings& settings,
                                       const std::string& config_toml, uint64_t seed,
                                       const RunProvenance* shard) {
  std::unique_ptr<H5Output> output;
  try {
    output = H5Output::Create(path, settings);
  } catch (const std::runtime_error& e) {
    throw UsageError(std::string("--out: ") + e.what());  // an unwritable path, exit 2
  }
  RunProvenance prov;
  FillBuildProvenance(prov);
  prov.config_text = config_toml;
  prov.seed = seed;
  if (shard != nullptr) {
    prov.shard_begin = shard->shard_begin;
    prov.shard_end = shard->shard_end;
    prov.shard_run_episodes = shard->shard_run_episodes;
  }
  output->WriteProvenance(prov);
  return output;
}

std::unique_ptr<RunJournal> OpenJournal(const std::string& out, const std::string& config_toml,
                                        bool resume,
                                        const std::vector<RunJournal::InputFile>& inputs) {
  try {
    return RunJournal::Open(out, {CodeVersion(), config_toml, inputs}, resume);
  } catch (const WriteFailure&) {
    throw;  // no room: exit 1, as for every refused write
  } catch (const std::runtime_error& e) {
    throw UsageError(std::string("--out: ") + e.what());  // e.g. a missing directory, exit 2
  }
}

void RemoveJournal(RunJournal& journal) {
  const std::string left = journal.Remove();
  if (!left.empty()) Warn(left);
}

}  // namespace endocp::cli
