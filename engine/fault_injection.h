// Fault injection, for testing fault isolation: a chosen fraction of MPC solves fail or
// return a NaN plan, and a chosen fraction of predictions become NaN. Whether a fault hits
// is a pure function of (fault seed, episode set, episode, step, agent, kind), so results
// do not depend on the schedule and tests can recompute exactly which faults happen.
#pragma once

#include <cstdint>

#include "common/bounds.h"
#include "common/random.h"

namespace endocp {

enum class FaultKind : uint8_t {
  kSolveFail = 0,     // the solve reports kNumericalFailure and leaves the plan untouched
  kSolveNaN = 1,      // the solve "succeeds" but returns a plan containing NaN
  kPredictorNaN = 2,  // the prediction of the agent at the step is NaN
};
const char* ToString(FaultKind k);

struct FaultSettings {
  double solve_fail_fraction = 0.0;     // fraction of (step, agent) solves that fail, [0, 1]
  double solve_nan_fraction = 0.0;      // fraction of (step, agent) solves returning NaN, [0, 1]
  double predictor_nan_fraction = 0.0;  // fraction of (step, agent) predictions made NaN, [0, 1]
  uint64_t seed = 0;                    // fault seed, independent of the run seed

  static constexpr Bounds kFractionBounds = Bounds::Closed(0, 1);  // of each fraction

  bool Enabled() const {
    return solve_fail_fraction > 0 || solve_nan_fraction > 0 || predictor_nan_fraction > 0;
  }
  double Fraction(FaultKind k) const {
    switch (k) {
      case FaultKind::kSolveFail: return solve_fail_fraction;
      case FaultKind::kSolveNaN: return solve_nan_fraction;
      case FaultKind::kPredictorNaN: return predictor_nan_fraction;
    }
    return 0.0;
  }
  void Validate() const;  // throws std::invalid_argument unless every fraction is in [0, 1]
};

// Uniform in [0, 1) (53 bits) from a SplitMix64 chain over the fault's coordinates.
inline double FaultUniform(uint64_t seed, uint64_t set_id, int64_t episode, int t, int agent,
                           FaultKind kind) {
  // "fault" in the seed keeps these streams apart from EpisodeSeed's.
  return UnitInterval(HashChain(seed ^ 0x6661756c74ULL, set_id, static_cast<uint64_t>(episode),
                                static_cast<uint64_t>(t), static_cast<uint64_t>(agent),
                                static_cast<uint64_t>(kind)));
}

// Whether fault `kind` hits agent `agent` at decision step t of episode `episode`. A
// fraction of 0 never hits and 1 always does. At one solve, kSolveFail takes precedence
// over kSolveNaN (a solve that failed returns no plan to poison).
inline bool FaultHits(const FaultSettings& f, uint64_t set_id, int64_t episode, int t, int agent,
                      FaultKind kind) {
  const double fraction = f.Fraction(kind);
  return fraction > 0 && FaultUniform(f.seed, set_id, episode, t, agent, kind) < fraction;
}

}  // namespace endocp
