// Running an episode set: the one way `simulate`, the protocol's sets and the Python module
// run the episodes [begin, end) of a set into an output, with crash-safe units in a journal,
// over the processes of a run, and join the processes' parts into the one set.
//
// One process (with units): the journal's units from the start of the range are read back
// into the output (a resumed run), and the rest is simulated into the output and, as it
// goes, into new units that are committed as they fill. One process without units: the
// episodes go to the output alone (the output is the unit, as for a protocol set).
//
// Several processes: the range's units that the journal lacks are split into contiguous
// blocks, one per process; each process simulates its units into the journal, and rank 0
// then joins every unit, in order, into the output (StreamEpisodes, compressed on rank 0's
// threads). The output therefore holds the records one process writes, whatever the
// process and thread counts: byte for byte the same file.
#pragma once

#include <atomic>
#include <cstdint>
#include <functional>
#include <string>

#include "common/bounds.h"
#include "common/collective.h"
#include "engine/batch.h"
#include "engine/episode.h"
#include "engine/h5_output.h"
#include "engine/metrics.h"

namespace endocp {

class RunJournal;

struct SetRunSpec {
  EpisodeSettings episode;     // the world, the MPC, q, the set's id (which seeds it)
  SolverSettings solver;
  PredictorSettings predictor;
  EpisodeSetInfo info;         // the set's description; first_episode_index is begin
  int64_t begin = 0;           // the range's first episode (its index in the run)
  int64_t end = 0;             // one past its last
  int threads = 0;             // worker threads of each process; 0 = all cores
  // Crash-safe units of this many episodes, "<unit_prefix>.<first>" with first counted from
  // begin, committed as they fill and read back on resume. 0: none with one process (the
  // output is the unit), and one unit per process with several,
  // "<unit_prefix>.<first>-<last>".
  int64_t unit_episodes = 0;
  std::string unit_prefix = "episodes";
  H5Settings unit_storage;     // the units' storage (uncompressed: they are temporary)
  bool remove_units = false;   // rank 0 deletes the units once they are in the output

  static constexpr Bounds kUnitEpisodesBounds = Bounds::AtLeast(0);
  // The unit size a resumable run takes unless told (simulate's --checkpoint-episodes): a
  // kill loses at most the unit being filled.
  static constexpr int64_t kDefaultUnitEpisodes = 500;
  SetRunSpec() { unit_storage.deflate_level = 0; }
  void Validate() const;  // throws std::invalid_argument naming the field
};

// What a long run reports; every member may be empty. Called on each process for its own
// share (done counts from 0 to total, that process's episodes).
struct SetRunObserver {
  std::function<void(int64_t total)> begin;  // before the first episode of this process
  ProgressCallback progress;                  // (done, total, this call's metrics so far)
  std::function<void()> end;                  // after this process's last episode
  // Rank 0, with units: how many of the range's units the journal held before the run.
  std::function<void(int64_t units_held, int64_t units)> resumed;
  // Rank 0, several processes: the join of the units into the output.
  std::function<void(int64_t total)> join_begin;
  std::function<void(int64_t done, int64_t total)> join_progress;
  std::function<void()> join_end;
};

struct SetRunResult {
  AggregateMetrics metrics;   // of every episode of the output (rank 0's; solve times summed
                              // over the processes, the units store none)
  int64_t simulated = 0;      // episodes simulated by this call, over every process
  int64_t replayed = 0;       // episodes read back from the journal into the output
  bool cancelled = false;     // interrupted: the output is incomplete, the units stay
  int threads = 0;            // worker threads of this process
  double simulate_s = 0;      // this call's simulation, to the last process's end [s]
  double join_s = 0;          // rank 0's join of the units into the output (several processes) [s]
  std::string damaged;        // a unit that could not be read back (and was simulated again)
};

// Runs the episodes of `spec` into `out`, a set begun with spec.info (rank 0's; null on
// the other processes), which it does not Finish. `journal` may be null when there are no
// units (one process, unit_episodes == 0). Every process calls it alike. Throws
// std::invalid_argument for a bad spec, what the writers throw on one process, and
// AgreedError on every process when any of several fails.
SetRunResult RunEpisodeSet(const SetRunSpec& spec, RunJournal* journal, EpisodeSetWriter* out,
                           Collective& processes, const SetRunObserver& observer,
                           const std::atomic<bool>* cancel);

}  // namespace endocp
