// Crash-safe episode streams for `endocp simulate`: every `chunk` consecutive episodes are
// also committed to their own journal unit, so a killed run keeps all completed chunks and
// `--resume` replays them into a fresh output before simulating the rest. The final file
// receives the same records in the same order either way, so it is byte-identical.
#pragma once

#include <cstdint>
#include <functional>
#include <memory>
#include <string>

#include "engine/h5_output.h"
#include "engine/journal.h"
#include "engine/metrics.h"

namespace endocp {

// The journal unit name of the unit whose first episode is `first` (counted from the
// set's first episode): "episodes.<first>" for simulate's checkpoints.
using UnitNamer = std::function<std::string(int64_t first)>;
std::string CheckpointUnitName(int64_t first);  // "episodes.<first>"

class CheckpointedSetWriter final : public EpisodeSetWriter {
 public:
  // Appends go to `final_writer` and to a unit of `journal` (named by `namer`), one unit per
  // `chunk` episodes, starting at episode `first` (counted from the set's first episode,
  // info.first_episode_index, which is 0 but in a shard). Units are written with
  // `unit_storage` (uncompressed: they are temporary) and committed (fsync, rename) as soon
  // as they are full. Every record is also added to `totals` when it is not null.
  CheckpointedSetWriter(EpisodeSetWriter& final_writer, const RunJournal& journal,
                        const EpisodeSetInfo& info, int64_t chunk, int64_t first,
                        AggregateMetrics* totals, UnitNamer namer = CheckpointUnitName,
                        H5Settings unit_storage = UnitStorage());
  ~CheckpointedSetWriter() override;
  // The storage of a unit: the defaults without compression.
  static H5Settings UnitStorage() {
    H5Settings raw;
    raw.deflate_level = 0;
    return raw;
  }
  void Append(const EpisodeRecord& record) override;
  // The final writer's chunks are staged and compressed off the writer's thread; the
  // units (uncompressed) are written by AppendStaged.
  std::unique_ptr<EpisodeChunks> NewChunks() override { return final_.NewChunks(); }
  void Stage(const EpisodeRecord& record, EpisodeChunks& chunks) override {
    final_.Stage(record, chunks);
  }
  void AppendStaged(const EpisodeRecord& record, EpisodeChunks& chunks) override;
  // Finishes the final set; a partly filled unit is dropped (the run is complete anyway).
  void Finish() override;
  // Drops a partly filled unit (its temporary file is removed) and leaves the final set as
  // it is: the end of a batch whose set another call finishes.
  void Close();
  // Commits the unit being filled, if any. Full units are committed as they fill; call it
  // for the set's last unit, shorter than `chunk`, when the units are all the output there
  // is (a rank of a distributed run).
  void CommitUnit();
  int64_t num_episodes() const override { return final_.num_episodes(); }

 private:
  void AppendToUnit(const EpisodeRecord& record);  // and to totals_

  EpisodeSetWriter& final_;
  const RunJournal& journal_;
  EpisodeSetInfo info_;
  int64_t chunk_;
  int64_t next_index_;                 // index of the next episode to arrive
  std::unique_ptr<H5Output> unit_;     // the unit being filled, if any
  std::unique_ptr<EpisodeSetWriter> unit_set_;
  int64_t unit_count_ = 0;             // episodes in the unit being filled
  AggregateMetrics* totals_;
  UnitNamer namer_;
  H5Settings unit_storage_;
  EpisodeRecord scratch_;              // the record re-indexed for the unit
};

// Replays the complete units of `journal` (episodes 0, 1, … in order, as many as there are)
// into `writer`, adding each episode to `metrics`; the records get the set's indices
// (info.first_episode_index + 0, 1, …). Returns the number of episodes replayed.
// A unit that cannot be read (truncated or damaged after its commit) ends the replay
// before any of its episodes reach `writer`: the caller simulates it again, and the new
// unit replaces it. The reader's error goes to `*damaged` when not null (untouched when
// every unit read back). Throws std::runtime_error naming the unit if one does not match
// `info` (N, H).
int64_t ReplayCheckpoints(const RunJournal& journal, const EpisodeSetInfo& info,
                          int64_t max_episodes, EpisodeSetWriter& writer, AggregateMetrics& metrics,
                          std::string* damaged = nullptr,
                          const UnitNamer& namer = CheckpointUnitName);

}  // namespace endocp
