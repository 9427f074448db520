// Conformal calibration of per-step radii (paper, "Prediction Region Construction" and
// Algorithm 1): the dataset-conditional Beta adjustment of eq. (CP_Prediction) and the
// smoothing filter with its stopping rule. Pure arrays; nothing here knows the engine.
#pragma once

#include <cstdint>
#include <vector>

#include "common/bounds.h"

namespace endocp {

struct ConformalSettings {
  double epsilon = 0.15;  // ε, target misdetection probability, in (0, 1)
  double delta = 0.01;    // δ, probability that the calibration set is unlucky, in (0, 1)

  static constexpr Bounds kProbabilityBounds = Bounds::Open(0, 1);  // of ε and δ

  void Validate() const;  // throws std::invalid_argument naming the field
};

// The order statistic to use with K scores so that, with probability ≥ 1 − δ over the
// calibration set, P[U_test ≤ U_(p) | U_1..U_K] ≥ 1 − ε:
//   v = the largest integer with Beta⁻¹_{K+1−v, v}(δ) ≥ 1 − ε, p = K + 1 − v,
//   ε' = v / (K + 1) (the effective ε of eq. CP_threshold that gives this p).
// v = 0 (then p = K + 1 > K and q = ∞) means K is too small for (ε, δ).
struct ConformalRankChoice {
  int64_t k = 0;                 // K, calibration scores
  int64_t v = 0;                 // ⌊(K+1)ε'⌋
  int64_t p = 0;                 // order statistic rank, 1-based; p > K means q = ∞
  double epsilon_effective = 0;  // ε'
  bool too_small() const { return p > k; }
};
ConformalRankChoice DatasetConditionalRank(int64_t k, const ConformalSettings& settings);

// U_(p) of `scores` (reordered) for the rank above; +∞ when too_small().
double DatasetConditionalQuantile(std::vector<double>& scores, const ConformalSettings& settings);

// Algorithm 1's filter for N agents × H steps (row-major (N, H)):
//   q⁽ʳ⁺¹⁾ = (1 − γ) q⁽ʳ⁾ + γ q̂⁽ʳ⁺¹⁾,   Δq = max_j ‖q̂⁽ʳ⁺¹⁾_j − q⁽ʳ⁾_j‖₂.
// Infinite radii propagate (an ∞ estimate makes the smoothed radius ∞).
struct SmoothingStep {
  std::vector<double> q;  // (N, H) smoothed radii q⁽ʳ⁺¹⁾
  double delta_q = 0;     // Δq
};
SmoothingStep SmoothRadii(const std::vector<double>& q_prev, const std::vector<double>& q_hat,
                          int num_agents, int horizon, double gamma);

}  // namespace endocp
