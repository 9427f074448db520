#include "calibration/adaptive_conformal.h"

#include <algorithm>
#include <cmath>
#include <stdexcept>

namespace endocp {

void AciSettings::Validate() const {
  RequireIn(epsilon, kEpsilonBounds, "AciSettings.epsilon");
  RequireIn(learning_rate, kLearningRateBounds, "AciSettings.learning_rate");
  RequireIn(window, kWindowBounds, "AciSettings.window");
  RequireIn(radius_cap, kRadiusCapBounds, "AciSettings.radius_cap");
}

AdaptiveConformal::AdaptiveConformal(const AciSettings& settings, int cells)
    : s_(settings), cells_(cells) {
  s_.Validate();
  if (cells < 0) throw std::invalid_argument("AdaptiveConformal: negative cell count");
  const size_t c = static_cast<size_t>(cells), w = static_cast<size_t>(s_.window);
  alpha_.assign(c, s_.epsilon);
  count_.assign(c, 0);
  next_.assign(c, 0);
  window_.assign(c * w, 0.0);
  scratch_.assign(w, 0.0);
}

void AdaptiveConformal::Reset() {
  std::fill(alpha_.begin(), alpha_.end(), s_.epsilon);
  std::fill(count_.begin(), count_.end(), 0);
  std::fill(next_.begin(), next_.end(), 0);
}

void AdaptiveConformal::Observe(int c, double error, double radius_used) {
  const double err = error > radius_used ? 1.0 : 0.0;
  alpha_[c] += s_.learning_rate * (s_.epsilon - err);
  window_[static_cast<size_t>(c) * s_.window + next_[c]] = error;
  next_[c] = (next_[c] + 1) % s_.window;
  count_[c] = std::min(count_[c] + 1, s_.window);
}

double AdaptiveConformal::Radius(int c) {
  const int n = count_[c];
  const double a = alpha_[c];
  if (a >= 1.0) return 0.0;
  if (n == 0 || a <= 0.0) return s_.radius_cap;
  // p = ⌈(1 − α) n⌉ in [1, n]; the small slack keeps exact products (0.9 · 10) from rounding up.
  const int p = std::clamp(static_cast<int>(std::ceil((1.0 - a) * n - 1e-12)), 1, n);
  const double* w = window_.data() + static_cast<size_t>(c) * s_.window;
  std::copy(w, w + n, scratch_.begin());
  std::nth_element(scratch_.begin(), scratch_.begin() + (p - 1), scratch_.begin() + n);
  return std::min(scratch_[p - 1], s_.radius_cap);
}

}  // namespace endocp
