// The parallel batch runner: a TBB pipeline issues episode indices in order, runs them on
// per-thread EpisodeWorkers (work-stealing), and hands finished records, still in index
// order, to one writer thread through a bounded queue. For a writer that takes its chunks
// compressed (EpisodeSetWriter::NewChunks), two stages come before the queue: the rows are
// staged into chunks in index order, and the chunks compressed in parallel, so the writer
// thread only stores bytes. Memory is bounded by the slot pool (live tokens + queue
// capacity + 1 records and their chunks), whatever the episode count.
#pragma once

#include <atomic>
#include <cstdint>
#include <functional>

#include "common/bounds.h"
#include "common/machine.h"
#include "engine/episode.h"
#include "engine/metrics.h"

namespace endocp {

class EpisodeSetWriter;

struct BatchSettings {
  // Runs episodes first_episode … end_episode − 1, each by its index (which seeds it): a
  // whole run of E episodes is [0, E); a shard or a unit of one is a range of it.
  int64_t end_episode = 1000;  // one past the last episode run
  int64_t first_episode = 0;   // the first episode run
  int threads = 0;             // worker threads; 0 = all cores, at most MaxWorkerThreads()
  int live_episodes = 0;       // episodes in flight; 0 = 4 × threads
  int write_queue = 0;         // finished records waiting for the writer; 0 = 2 × threads

  // Ranges of the fields above that the command line sets (Validate checks them).
  static constexpr Bounds kEndEpisodeBounds = Bounds::Above(0);
  static constexpr Bounds kThreadsBounds = Bounds::AtLeast(0);

  // Throws std::invalid_argument naming the field (RunBatch checks the same).
  void Validate() const {
    RequireIn(end_episode, kEndEpisodeBounds, "BatchSettings.end_episode");
    RequireField(first_episode >= 0 && first_episode < end_episode, first_episode,
                 "BatchSettings.first_episode", "must be in [0, end_episode)");
    RequireIn(threads, kThreadsBounds, "BatchSettings.threads");
    RequireThreadCount(threads, "BatchSettings.threads");
  }
};

struct BatchResult {
  AggregateMetrics metrics;
  int64_t episodes_done = 0;   // episodes written by this call (fewer than E − first if cancelled)
  bool cancelled = false;
  double wall_time_s = 0.0;
  int threads = 0;
};

// The worker threads a batch asked for `requested` threads runs on: `requested`, or for 0
// TBB's default (the cores this process may use).
int BatchThreads(int requested);

// Called by the writer thread after each episode, in index order; `done` counts from episode
// 0 (first_episode + episodes written), `so_far` covers this call's episodes.
using ProgressCallback = std::function<void(int64_t done, int64_t total,
                                            const AggregateMetrics& so_far)>;

// What one RunBatch call simulates: the world and its agents' planner and predictor, and
// which episodes on how many threads.
struct BatchRun {
  EpisodeSettings episode;
  SolverSettings solver;
  PredictorSettings predictor;
  BatchSettings batch;
};

// Runs the episodes [first_episode, end_episode) of `run`. `writer` may be null (metrics
// only). `cancel` (may be null) stops the issue of new episodes; episodes in flight finish
// and are written. Exceptions from building workers or from the writer are rethrown here
// after the pipeline has stopped.
BatchResult RunBatch(const BatchRun& run, EpisodeSetWriter* writer,
                     const ProgressCallback& progress = {},
                     const std::atomic<bool>* cancel = nullptr);

}  // namespace endocp
