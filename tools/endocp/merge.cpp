// endocp merge: join the shards of one sharded `endocp simulate` run into the file the
// whole run writes on one machine, byte for byte.
#include <memory>
#include <string>
#include <vector>

#include <fmt/format.h>

#include "common/machine.h"
#include "engine/shard_merge.h"
#include "tools/endocp/console.h"
#include "tools/endocp/commands.h"
#include "tools/endocp/progress.h"
#include "tools/endocp/validators.h"

namespace endocp::cli {
namespace {

struct MergeOptions {
  std::vector<std::string> shards;
  std::string out;
  int threads = 0;
  bool no_progress = false;
  bool quiet = false;  // errors only: no progress, no summary
};

}  // namespace

std::function<int()> RegisterMerge(CLI::App& app) {
  auto opts = std::make_shared<MergeOptions>();
  CLI::App* sub = app.add_subcommand(
      "merge",
      "Join the shards of one sharded simulate run into one file. A shard is the output of\n"
      "'endocp simulate ... --episode-range A:B' (a job-array task, or a run on another\n"
      "machine); the shards of a run share every option but --episode-range, --out and\n"
      "--threads, and their ranges tile [0, E) for E = --episodes. The merged file is the\n"
      "file 'endocp simulate' writes for the whole run on one machine, byte for byte.\n"
      "The shards are checked first, from their attributes: a gap, an overlap, or a shard\n"
      "of another run (configuration, seed, build, storage) is refused with a message\n"
      "naming the shards, and nothing is written. The shards may be given in any order.\n"
      "A simulate file written without --episode-range counts as the shard [0, E).\n"
      "Example: endocp merge shard-*.h5 --out run.h5");
  sub->add_option("shards", opts->shards, "Shard files (any order)")
      ->required()
      ->check(InputFile());
  sub->add_option("--out", opts->out, "Merged HDF5 file; written to a temporary name, renamed "
                  "when complete")->required();
  sub->add_option("--threads", opts->threads, "Threads that compress; 0 = all cores, at most 4 x the usable cores (the file "
                  "does not depend on it)")
      ->check(Within(Bounds::AtLeast(0)));
  sub->add_flag("--no-progress", opts->no_progress, "Do not print progress");
  sub->add_flag("--quiet", opts->quiet, "Print nothing but errors (no progress, no summary); "
                "the exit status tells");

  return [opts]() -> int {
    const MergeOptions& o = *opts;
    if (o.threads > MaxWorkerThreads())
      throw UsageError(fmt::format("--threads {}: at most 4 x the {} usable cores = {}", o.threads,
                                   UsableCores(), MaxWorkerThreads()));
    CheckOutputPath("--out", o.out, o.shards);
    ShardMergePlan plan;
    try {
      plan = PlanShardMerge(o.shards);
    } catch (const ShardSetError& e) {
      throw UsageError(fmt::format("{}; nothing written", e.what()));
    }
    ShardMergeResult result;
    {
      Progress progress("episodes", plan.episodes, !o.no_progress && !o.quiet);
      try {
        result = MergeShards(
            plan, o.out, [&](int64_t done, int64_t) { progress.Update(done, ""); }, &g_cancel,
            o.threads);
      } catch (const std::invalid_argument& e) {
        throw UsageError(e.what());
      }
      progress.Finish();
    }
    if (result.cancelled) {
      PrintErr("endocp merge: interrupted; nothing written to {}\n", o.out);
      return 130;
    }
    if (o.quiet) return 0;
    fmt::print("endocp merge: {} episodes from {} shard{} -> {}\n", plan.episodes,
               plan.shards.size(), plan.shards.size() == 1 ? "" : "s", o.out);
    for (const ShardInput& s : plan.shards)
      fmt::print("  [{}, {})  {}\n", s.begin, s.end, s.path);
    return 0;
  };
}

}  // namespace endocp::cli
