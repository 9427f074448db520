#include "engine/fault_injection.h"

namespace endocp {

const char* ToString(FaultKind k) {
  switch (k) {
    case FaultKind::kSolveFail: return "solve_fail";
    case FaultKind::kSolveNaN: return "solve_nan";
    case FaultKind::kPredictorNaN: return "predictor_nan";
  }
  return "unknown";
}

void FaultSettings::Validate() const {
  RequireIn(solve_fail_fraction, kFractionBounds, "FaultSettings.solve_fail_fraction");
  RequireIn(solve_nan_fraction, kFractionBounds, "FaultSettings.solve_nan_fraction");
  RequireIn(predictor_nan_fraction, kFractionBounds, "FaultSettings.predictor_nan_fraction");
}

}  // namespace endocp
