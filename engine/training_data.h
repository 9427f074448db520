// Training data for the LSTM predictor from the HDF5 episode sets `endocp simulate`
// writes: a TrajectorySource over one or more files (read as one: the shards of a sharded
// run give what their merged file gives), one or more groups and an episode range.
//
// Bounded memory, two passes: Open validates every set and indexes its episodes (group,
// episode, rows; 24 bytes each). Episodes are then read one at a time through
// EpisodeSetReader (one hyperslab per dataset) when the trainer asks for them, i.e. per
// mini-batch. Episodes read once stay in a cache of at most cache_bytes (their states
// only), so the epochs after the first touch the file only for episodes beyond it.
#pragma once

#include <cstdint>
#include <memory>
#include <string>
#include <vector>

#include "engine/episode_record.h"
#include "predictors/lstm_trainer.h"
#include "predictors/trajectory_source.h"

namespace endocp {

class EpisodeSetReader;

struct TrainingDataSettings {
  // HDF5 files written by endocp simulate, read as one: each group below is the
  // concatenation of that group in every file, in this order.
  std::vector<std::string> paths;
  std::vector<std::string> groups{"/"};   // episode sets (groups) to use, in this order
  // The range of every (concatenated) set: its episodes begin … end − 1, counted across
  // the files.
  int64_t episode_begin = 0;              // first episode used from every set
  int64_t episode_end = -1;               // one past the last; -1 = to the end of each set
  int64_t cache_bytes = int64_t{512} << 20;  // memory for episodes kept after a read [bytes]
};

class H5TrajectorySource final : public TrajectorySource {
 public:
  // Throws std::runtime_error naming the file and dataset for a bad file,
  // std::invalid_argument for a bad range (one that reaches past a set's episodes
  // included), mixed Δ or no episodes.
  explicit H5TrajectorySource(const TrainingDataSettings& settings);
  ~H5TrajectorySource() override;

  int64_t size() const override { return static_cast<int64_t>(index_.size()); }
  double dt() const override { return dt_; }
  int num_agents(int64_t i) const override;
  int num_rows(int64_t i) const override { return index_.at(i).rows; }
  void Load(int64_t i, Trajectory& out) override;

  // "group:episode" of trajectory i (with several files "file:group:episode", the episode
  // counted in that file), for messages.
  std::string Describe(int64_t i) const;
  int64_t cached_bytes() const { return cached_bytes_; }
  int64_t file_reads() const { return file_reads_; }

 private:
  struct Set {  // one group of one file
    std::string path;
    std::string group;
    std::unique_ptr<EpisodeSetReader> reader;
    int num_agents = 0;
  };
  struct Entry {
    int32_t set;
    int32_t rows;
    int64_t episode;
    int64_t cache_slot;  // into cache_, −1 if not cached
  };
  TrainingDataSettings settings_;
  std::vector<Set> sets_;
  std::vector<Entry> index_;
  std::vector<std::vector<double>> cache_;  // [slot] (rows, N, 4) states
  int64_t cached_bytes_ = 0;
  EpisodeRecord record_;
  double dt_ = 0.0;
  int64_t file_reads_ = 0;
};

}  // namespace endocp

namespace endocp {

// The root `format` attribute of a training checkpoint.
inline constexpr char kTrainCheckpointFormat[] = "endocp-train-checkpoint";

// `endocp train --resume`: the training loop's state after an epoch, in one HDF5 file
// (written atomically through H5Output: temporary name, fsync, rename). Layout:
// docs/file_format.md ("Training checkpoints").
void SaveTrainCheckpoint(const LstmTrainCheckpoint& checkpoint, const std::string& path);
// Throws std::runtime_error naming the file and dataset if it is unreadable or inconsistent.
LstmTrainCheckpoint LoadTrainCheckpoint(const std::string& path);

}  // namespace endocp
