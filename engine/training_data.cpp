#include "engine/training_data.h"

#include <algorithm>
#include <cmath>
#include <stdexcept>

#include <fmt/format.h>

#include "engine/h5_output.h"

namespace endocp {

H5TrajectorySource::H5TrajectorySource(const TrainingDataSettings& settings)
    : settings_(settings) {
  if (settings.groups.empty()) throw std::invalid_argument("training data: no group given");
  if (settings.episode_begin < 0 ||
      (settings.episode_end >= 0 && settings.episode_end <= settings.episode_begin))
    throw std::invalid_argument(fmt::format("training data: bad episode range [{}, {})",
                                            settings.episode_begin, settings.episode_end));
  if (settings.cache_bytes < 0) throw std::invalid_argument("training data: cache_bytes < 0");
  for (const std::string& group : settings.groups) {
    Set set;
    set.group = group;
    set.reader = EpisodeSetReader::Open(settings.path, group);
    const EpisodeSetSummary& sum = set.reader->summary();
    const double dt = set.reader->info().dt;
    if (sets_.empty()) {
      dt_ = dt;
    } else if (dt != dt_) {
      throw std::invalid_argument(fmt::format("{}: group '{}' has dt = {} s, group '{}' {} s",
                                              settings.path, group, dt, sets_[0].group, dt_));
    }
    if (sum.num_agents < 1 || sum.num_agents > kMaxPredictedAgents)
      throw std::invalid_argument(fmt::format("{}: group '{}': {} agents, the predictor holds 1..{}",
                                              settings.path, group, sum.num_agents,
                                              kMaxPredictedAgents));
    set.num_agents = sum.num_agents;
    const int64_t end = settings.episode_end < 0 ? sum.num_episodes
                                                 : std::min(settings.episode_end, sum.num_episodes);
    const int s = static_cast<int>(sets_.size());
    for (int64_t e = settings.episode_begin; e < end; ++e)
      index_.push_back({s, set.reader->EpisodeRows(e), e, -1});
    sets_.push_back(std::move(set));
  }
  if (!(std::isfinite(dt_) && dt_ > 0))
    throw std::invalid_argument(fmt::format("{}: dt = {} is not > 0", settings.path, dt_));
  if (index_.empty())
    throw std::invalid_argument(fmt::format("{}: no episode in range [{}, {}) of the given groups",
                                            settings.path, settings.episode_begin,
                                            settings.episode_end));
}

H5TrajectorySource::~H5TrajectorySource() = default;

int H5TrajectorySource::num_agents(int64_t i) const { return sets_[index_.at(i).set].num_agents; }

std::string H5TrajectorySource::Describe(int64_t i) const {
  const Entry& e = index_.at(i);
  return fmt::format("{}:{}", sets_[e.set].group, e.episode);
}

void H5TrajectorySource::Load(int64_t i, Trajectory& out) {
  Entry& e = index_.at(i);
  const int n = sets_[e.set].num_agents;
  const size_t values = static_cast<size_t>(e.rows) * n * 4;
  out.num_agents = n;
  out.num_rows = e.rows;
  out.state.resize(values);
  if (e.cache_slot >= 0) {
    std::copy_n(cache_[e.cache_slot].data(), values, out.state.data());
    return;
  }
  sets_[e.set].reader->ReadEpisode(e.episode, record_);
  ++file_reads_;
  std::copy_n(record_.state.data(), values, out.state.data());
  const auto bytes = static_cast<int64_t>(values * sizeof(double));
  if (cached_bytes_ + bytes <= settings_.cache_bytes) {
    e.cache_slot = static_cast<int64_t>(cache_.size());
    cache_.push_back(out.state);
    cached_bytes_ += bytes;
  }
}

}  // namespace endocp
