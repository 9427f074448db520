#include "predictors/trajectory_source.h"

#include <stdexcept>
#include <utility>

#include "predictors/predictor.h"

namespace endocp {

InMemoryTrajectorySource::InMemoryTrajectorySource(std::vector<Trajectory> episodes, double dt)
    : episodes_(std::move(episodes)), dt_(dt) {
  for (const Trajectory& t : episodes_) {
    if (t.num_agents < 1 || t.num_agents > kMaxPredictedAgents || t.num_rows < 1 ||
        t.state.size() != static_cast<size_t>(t.num_rows) * t.num_agents * 4)
      throw std::invalid_argument("InMemoryTrajectorySource: trajectory with inconsistent shape");
  }
}

}  // namespace endocp
