// Calibration and training data read as one set must not hold an episode twice: a repeated
// episode breaks the exchangeability that the conformal guarantee rests on (calibrate) and
// weights the episode twice (train). Two inputs repeat episodes when they are
//   - one file, named twice or under two names (the same device and inode), with the same
//     group; or
//   - two files of one run (the same seed and configuration, so the same episodes: a copy,
//     or two runs of one command) whose episode ranges overlap, with the same group. The
//     shards of one run hold disjoint ranges and are accepted, as merge accepts them.
// Episodes of one run in different groups (a reproduce file's sets) are different sets.
#pragma once

#include <cstdint>
#include <stdexcept>
#include <string>
#include <vector>

#include "engine/episode_set_reader.h"

namespace endocp {

// One input set: a group of a file holding `episodes` episodes (its reader's summary).
struct SetInput {
  std::string path;
  std::string group = "/";
  int64_t episodes = 0;
};

// "" or a sentence naming the two inputs that repeat episodes and which ones. Reads the
// root provenance of the files (ReadRunProvenance); a file without one is compared by
// identity only.
std::string RepeatedEpisodesProblem(const std::vector<SetInput>& inputs);

// Thrown by the readers of calibration and training data (CalibrateFromFiles,
// H5TrajectorySource) with RepeatedEpisodesProblem's message.
struct RepeatedEpisodes : SetInputError {
  using SetInputError::SetInputError;
};

// What the message adds: how to get more data without repeating any.
inline constexpr const char* kRepeatedEpisodesAdvice =
    "a repeated episode breaks the exchangeability the guarantee needs; for more data, "
    "simulate more episodes or another --seed (shards of one run, --episode-range, are "
    "accepted together)";

}  // namespace endocp
