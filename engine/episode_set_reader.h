// Reading episode-set files back: the run's provenance, and one episode set episode by episode.
#pragma once

#include <cstdint>
#include <memory>
#include <stdexcept>
#include <string>

#include "engine/episode_record.h"
#include "engine/h5_metadata.h"

namespace endocp {

// Reads the root attributes written by H5Output::WriteProvenance. Throws
// std::runtime_error naming the file and attribute if one is missing or mistyped.
RunProvenance ReadRunProvenance(const std::string& path);

// An input file given where an episode set is read that is the wrong argument, not a
// damaged file: a model file, or a run file read at '/' (the message lists its sets'
// groups), thrown by EpisodeSetReader::Open (which throws InputFileError for a file that
// does not exist or cannot be read); or inputs that repeat episodes (RepeatedEpisodes).
// Commands report it as an error of the option that named the file (exit 2).
struct SetInputError : std::invalid_argument {
  using std::invalid_argument::invalid_argument;
};

struct EpisodeSetSummary {
  int num_agents = 0;           // N
  int horizon = 0;              // H
  int64_t num_episodes = 0;     // E
  int64_t num_rows = 0;         // S, rows over all episodes
  int max_episode_rows = 0;     // longest episode, to size an EpisodeRecord once
  int format_version = 0;
};

// Reads one episode set back, one episode at a time (a hyperslab per dataset), so memory
// does not grow with E. Open validates every dataset's presence, dtype and shape and the
// episode offsets; a bad file gives std::runtime_error
// "<file>: dataset '<name>': expected …, found …". Like the writer, an instance must be
// used by one thread at a time.
class EpisodeSetReader {
 public:
  static std::unique_ptr<EpisodeSetReader> Open(const std::string& path,
                                                const std::string& group = "/");
  virtual ~EpisodeSetReader() = default;
  virtual const EpisodeSetSummary& summary() const = 0;
  // The set description (q, uses_cp, dt, description attribute).
  virtual const EpisodeSetInfo& info() const = 0;
  // Rows of episode e (its steps + 1).
  virtual int EpisodeRows(int64_t e) = 0;
  // Why episode e ended.
  virtual EpisodeStatus Status(int64_t e) = 0;
  // Fills `out` with episode e. If `out` has another shape or too few rows it is
  // re-allocated to (N, H, max_episode_rows), so reusing one record allocates once.
  // solve_time_s is not stored in files (it is wall time) and reads back as NaN.
  // Throws std::out_of_range for e outside [0, E), and std::runtime_error for contents the
  // simulator cannot have written: labels outside the enums, or NaN / Inf anywhere but the
  // final row's controls and predictions (and anywhere in a non_finite_state episode).
  virtual void ReadEpisode(int64_t e, EpisodeRecord& out) = 0;
};

}  // namespace endocp
