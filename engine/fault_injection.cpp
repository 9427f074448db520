#include "engine/fault_injection.h"

#include <cmath>
#include <stdexcept>
#include <string>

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
  auto check = [](double v, const char* name) {
    if (!(std::isfinite(v) && v >= 0.0 && v <= 1.0))
      throw std::invalid_argument(std::string("faults.") + name + " must be in [0, 1], got " +
                                  std::to_string(v));
  };
  check(solve_fail_fraction, "solve_fail_fraction");
  check(solve_nan_fraction, "solve_nan_fraction");
  check(predictor_nan_fraction, "predictor_nan_fraction");
}

}  // namespace endocp
