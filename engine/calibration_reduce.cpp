#include "engine/calibration_reduce.h"

#include <algorithm>
#include <cmath>
#include <limits>
#include <stdexcept>

#include <fmt/format.h>

#include "calibration/scores.h"
#include "common/enum_names.h"
#include "engine/episode_set_reader.h"
#include "engine/repeated_sets.h"

namespace endocp {

constexpr EnumName<ScoreMode> kScoreModeNames[] = {{ScoreMode::kPerAgent, "per-agent"},
                                                    {ScoreMode::kJoint, "joint"}};

const char* ToString(ScoreMode m) { return NameOf(m, kScoreModeNames); }

ScoreMode ParseScoreMode(const std::string& name) {
  return ValueNamed(name, kScoreModeNames, "score mode");
}

CalibrationResult CalibrateScores(std::vector<double> scores, int n, int h,
                                  const ConformalSettings& settings, ScoreMode mode) {
  settings.Validate();
  const size_t cell = static_cast<size_t>(n) * h;
  if (n < 1 || h < 1 || scores.size() % cell != 0)
    throw std::invalid_argument("scores must be (K, N, H)");
  const int64_t k = static_cast<int64_t>(scores.size() / cell);
  CalibrationResult r;
  r.num_agents = n;
  r.horizon = h;
  r.rank = ChooseRank(k, settings);
  r.q.assign(cell, std::numeric_limits<double>::infinity());
  std::vector<double> column(static_cast<size_t>(k));
  for (int j = 0; j < (mode == ScoreMode::kJoint ? 1 : n); ++j) {
    for (int step = 0; step < h; ++step) {
      for (int64_t i = 0; i < k; ++i) {
        const double* u = scores.data() + static_cast<size_t>(i) * cell;
        if (mode == ScoreMode::kJoint) {
          double m = 0;
          for (int a = 0; a < n; ++a) m = std::max(m, u[a * h + step]);
          column[i] = m;
        } else {
          column[i] = u[j * h + step];
        }
      }
      const double q = OrderStatistic(column, r.rank.p);
      if (mode == ScoreMode::kJoint) {
        for (int a = 0; a < n; ++a) r.q[a * h + step] = q;
      } else {
        r.q[j * h + step] = q;
      }
    }
  }
  r.scores = std::move(scores);
  return r;
}

CalibrationResult CalibrateFromFile(const std::string& path, const std::string& group,
                                    const ConformalSettings& settings, ScoreMode mode) {
  return CalibrateFromFiles({path}, group, settings, mode);
}

CalibrationResult CalibrateFromFiles(const std::vector<std::string>& paths,
                                     const std::string& group, const ConformalSettings& settings,
                                     ScoreMode mode) {
  settings.Validate();
  if (paths.empty()) throw std::invalid_argument("calibration: no file given");
  // Every file is opened and checked, and the set checked for repeated episodes, before
  // any score is computed.
  int n = 0, h = 0;
  std::vector<std::unique_ptr<EpisodeSetReader>> readers;
  std::vector<SetInput> inputs;
  for (const std::string& path : paths) {
    readers.push_back(EpisodeSetReader::Open(path, group));
    const EpisodeSetSummary& s = readers.back()->summary();
    if (readers.size() == 1) {
      n = s.num_agents;
      h = s.horizon;
    } else if (s.num_agents != n || s.horizon != h) {
      throw std::runtime_error(fmt::format("{}: group '{}' has N = {}, H = {}; {} has N = {}, H = {}",
                                           path, group, s.num_agents, s.horizon, paths.front(), n,
                                           h));
    }
    inputs.push_back({path, group, s.num_episodes});
  }
  if (const std::string repeated = RepeatedEpisodesProblem(inputs); !repeated.empty())
    throw RepeatedEpisodes(repeated);
  std::vector<double> scores;
  EpisodeRecord rec;
  for (size_t f = 0; f < paths.size(); ++f) {
    const std::string& path = paths[f];
    EpisodeSetReader* reader = readers[f].get();
    const EpisodeSetSummary& s = reader->summary();
    const size_t cell = static_cast<size_t>(n) * h;
    const size_t first = scores.size();
    scores.resize(first + static_cast<size_t>(s.num_episodes) * cell);
    for (int64_t e = 0; e < s.num_episodes; ++e) {
      reader->ReadEpisode(e, rec);
      EpisodeMaxScores(rec.num_rows, n, h, rec.state.data(), rec.prediction.data(),
                       scores.data() + first + static_cast<size_t>(e) * cell);
    }
    for (size_t i = first; i < scores.size(); ++i)
      if (!std::isfinite(scores[i]))
        throw std::runtime_error(path + ": dataset 'state'/'prediction': non-finite score");
  }
  return CalibrateScores(std::move(scores), n, h, settings, mode);
}

}  // namespace endocp
