// The reduction stage: per-episode max-over-time nonconformity scores read from an HDF5
// episode set one episode at a time (bounded memory: one record plus the K·N·H scores),
// and the conformal radii computed from them.
#pragma once

#include <cstdint>
#include <string>
#include <vector>

#include "calibration/conformal.h"

namespace endocp {

enum class ScoreMode {
  kPerAgent,  // q_{j,k} from the scores of predicted agent j (the paper's 3-agent figures)
  kJoint,     // one q_k from max_j U_{j,k}, repeated for every agent ("across all N agents")
};
const char* ToString(ScoreMode m);                  // "per-agent" | "joint"
ScoreMode ParseScoreMode(const std::string& name);  // throws std::invalid_argument

struct CalibrationResult {
  int num_agents = 0;              // N
  int horizon = 0;                 // H
  ConformalRankChoice rank;        // K, v, p, ε′
  std::vector<double> q;           // (N, H) radii; +∞ when the set is too small
  std::vector<double> scores;      // (K, N, H) U^i_{j,k}, in episode order
};

// Reads every episode of `group` in `path`, scores it and calibrates with `settings`.
// Throws std::runtime_error naming the file and dataset on unreadable or inconsistent
// input, std::invalid_argument for bad settings.
CalibrationResult CalibrateFromFile(const std::string& path, const std::string& group,
                                    const ConformalSettings& settings, ScoreMode mode);

// The same over several files read as one set: the episodes of `group` in each file, in
// this order (the shards of a sharded run give what their merged file gives). Every file
// must have the same N and H (std::runtime_error naming the file otherwise), and no two
// may hold the same episodes (RepeatedEpisodes, engine/repeated_sets.h: the same file
// twice, or copies of one run). Every file is opened and checked before any is scored.
CalibrationResult CalibrateFromFiles(const std::vector<std::string>& paths,
                                     const std::string& group, const ConformalSettings& settings,
                                     ScoreMode mode);

// The same from scores already in memory ((K, N, H) row-major).
CalibrationResult CalibrateScores(std::vector<double> scores, int num_agents, int horizon,
                                  const ConformalSettings& settings, ScoreMode mode);

}  // namespace endocp
