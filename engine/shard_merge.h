// Sharded runs: the shards of one `endocp simulate` run (each written with --episode-range
// A:B, docs/file_format.md "Shards") checked for belonging together and joined into the file
// the whole run writes on one machine, byte for byte.
//
// The check comes first and reads only attributes: the shards must have one provenance
// (version, commit, configuration, libraries, seed, run length) and one set description and
// storage, and their ranges must tile [0, E) exactly. A bad set is refused before anything
// is written. The merge then streams the episodes, shard after shard in range order, one
// episode in memory at a time, into a new file written as simulate writes (a temporary
// name, renamed when complete).
#pragma once

#include <atomic>
#include <cstdint>
#include <functional>
#include <string>
#include <vector>

#include "engine/h5_metadata.h"
#include "engine/h5_output.h"
#include "engine/metrics.h"

namespace endocp {

struct ShardInput {
  std::string path;
  int64_t begin = 0;  // episodes [begin, end) of the run
  int64_t end = 0;
  // The episode_index the file's first episode holds: begin for a shard; 0 for a journal
  // unit, whose indices restart at 0 (see StreamEpisodes).
  int64_t stored_first = -1;  // -1 = begin
};

// What PlanShardMerge found: the shards in range order and the whole run's description.
struct ShardMergePlan {
  std::vector<ShardInput> shards;  // sorted by begin; they tile [0, episodes)
  RunProvenance provenance;        // the whole run's (no shard range)
  EpisodeSetInfo info;             // the set at "/", first_episode_index 0
  H5Settings storage;              // chunk rows, deflate level and checksum of the shards
  int64_t episodes = 0;            // E
};

// Thrown when the files are not the shards of one run; the message names the shards.
struct ShardSetError : std::invalid_argument {
  using std::invalid_argument::invalid_argument;
};

// Reads every shard's attributes and checks that they belong together and tile [0, E).
// A file written without --episode-range counts as the shard [0, E) of its own run.
// Throws ShardSetError for a gap, an overlap, a missing start or end, a difference in
// provenance, set description or storage, or a duplicate path; std::runtime_error (naming
// the file) for a file that is not an episode set.
ShardMergePlan PlanShardMerge(const std::vector<std::string>& paths);

// Called after each episode written, with the episodes done so far and E.
using MergeProgress = std::function<void(int64_t done, int64_t total)>;

struct ShardMergeResult {
  AggregateMetrics metrics;  // of every episode merged
  bool cancelled = false;    // `cancel` was set: nothing was written to `out`
};

// Streams the episodes of plan.shards, in order, into `writer` (a set begun with plan.info):
// read and staged in order, compressed on `threads` threads (0 = all cores; the bytes do
// not depend on it) and stored in order. Each input's k-th episode must hold the index
// stored_first + k (std::runtime_error naming the file otherwise); it is written with the
// index plan.info.first_episode_index + its position in the run. Returns the metrics of
// the episodes written and whether `cancel` stopped it; does not Finish the writer.
// The journal's units of a distributed simulate go through it too (rank 0's assembly).
ShardMergeResult StreamEpisodes(const ShardMergePlan& plan, EpisodeSetWriter& writer,
                                const MergeProgress& progress, const std::atomic<bool>* cancel,
                                int threads);

// Writes the merged file to `out` (StreamEpisodes into a new file with the plan's
// provenance). On any failure or cancel nothing is left at `out` (an existing file there
// is untouched).
ShardMergeResult MergeShards(const ShardMergePlan& plan, const std::string& out,
                             const MergeProgress& progress, const std::atomic<bool>* cancel,
                             int threads = 0);

// The storage settings (chunk rows, deflate level, checksum) of the episode set `group` in
// `path`, read from its datasets' creation properties.
H5Settings ReadSetStorage(const std::string& path, const std::string& group);

}  // namespace endocp
