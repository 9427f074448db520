// Offline evaluation of trajectory predictors: average and final displacement errors
// (ADE/FDE) over recorded episodes, with the predictors driven exactly as the engine
// drives them. Data-parallel over episodes with TBB; the result does not depend on the
// thread count (per-episode sums, reduced in episode order).
#pragma once

#include <cstdint>
#include <functional>
#include <memory>
#include <vector>

#include "predictors/predictor.h"
#include "predictors/trajectory_source.h"

namespace endocp {

struct DisplacementErrors {
  double ade = 0.0;     // mean over windows and agents of (1/H) Σ_k ‖Ŷ_{t+k|t} − p_{t+k}‖ [m]
  double fde = 0.0;     // mean of ‖Ŷ_{t+H|t} − p_{t+H}‖ [m]
  int64_t windows = 0;  // (episode, agent, t) with t + H ≤ last row
  int64_t failed = 0;   // Predict returned false (excluded)
};

// Drives predictors exactly as the engine does (Reset, Observe per row, Predict every
// agent) over the episodes and averages the displacement errors. `make` builds one
// predictor per thread; the result does not depend on the thread count.
DisplacementErrors EvaluatePredictor(
    const std::function<std::unique_ptr<TrajectoryPredictor>()>& make, TrajectorySource& source,
    const std::vector<int64_t>& episodes, int horizon, int threads);

}  // namespace endocp
