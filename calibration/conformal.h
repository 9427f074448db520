// Conformal calibration of per-step radii (paper, "Prediction Region Construction" and
// Algorithm 1): the order statistic (the dataset-conditional Beta adjustment of eq.
// (CP_Prediction), or the marginal rank of the q̂ equation), and the smoothing filter with
// its two readings of the stopping rule. Pure arrays; nothing here knows the engine.
#pragma once

#include <cstdint>
#include <vector>

#include "common/bounds.h"

namespace endocp {

// Which order statistic q̂ is (docs/reproduction.md, "The open readings as switches").
enum class RankRule {
  kPac,       // dataset-conditional: P[coverage ≥ 1 − ε] ≥ 1 − δ over the calibration set
  kMarginal,  // p = ⌈(K+1)(1−ε)⌉ (the paper's q̂ equation, Algorithm 1 line 1); δ unused
};
const char* ToString(RankRule r);  // "pac" | "marginal"

// Defaults that more than one setting takes, each given here once.
inline constexpr double kDefaultEpsilon = 0.15;    // ε: ConformalSettings, AciSettings
inline constexpr double kDefaultRadiusCap = 10.0;  // [m] the radius that stands for +∞: the
                                                   // protocol's q̂ = ∞, ACI's α ≤ 0

struct ConformalSettings {
  double epsilon = kDefaultEpsilon;  // ε, target misdetection probability, in (0, 1)
  double delta = 0.01;    // δ, probability that the calibration set is unlucky, in (0, 1)
  RankRule rank = RankRule::kPac;  // the order statistic behind q̂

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

// The marginal rank p = ⌈(K+1)(1−ε)⌉ (ConformalRank of scores.h), v = K + 1 − p,
// ε' = v / (K + 1); p > K (q = ∞) when K < 1/ε − 1.
ConformalRankChoice MarginalRank(int64_t k, double epsilon);

// The rank settings.rank selects: DatasetConditionalRank or MarginalRank.
ConformalRankChoice ChooseRank(int64_t k, const ConformalSettings& settings);

// The smallest K whose rank is not too small for `settings` (finite q): for the
// dataset-conditional rank v = 1 needs Beta⁻¹_{K,1}(δ) = δ^{1/K} ≥ 1 − ε and v ≤ (K+1)ε, so
// K = max(⌈ln δ / ln(1 − ε)⌉, ⌈1/ε − 1⌉); for the marginal rank K = ⌈1/ε − 1⌉. Found by bisection over ChooseRank,
// so it is exactly the K at which `calibrate` stops reporting q = ∞.
int64_t SmallestCalibrationSet(const ConformalSettings& settings);

// U_(p) of `scores` (reordered) for the rank above; +∞ when too_small().
double DatasetConditionalQuantile(std::vector<double>& scores, const ConformalSettings& settings);

// max_j ‖a_j − b_j‖₂ over N agents × H steps (row-major (N, H)); equal entries (∞ = ∞
// too) contribute 0. Throws std::invalid_argument unless both are (N, H).
double RadiusChange(const std::vector<double>& a, const std::vector<double>& b, int num_agents,
                    int horizon);

// Algorithm 1's filter for N agents × H steps (row-major (N, H)):
//   q⁽ʳ⁺¹⁾ = (1 − γ) q⁽ʳ⁾ + γ q̂⁽ʳ⁺¹⁾,   Δq = max_j ‖q̂⁽ʳ⁺¹⁾_j − q⁽ʳ⁾_j‖₂.
// Infinite radii propagate (an ∞ estimate makes the smoothed radius ∞).
struct SmoothingStep {
  std::vector<double> q;  // (N, H) smoothed radii q⁽ʳ⁺¹⁾
  double delta_q = 0;     // Δq
};
SmoothingStep SmoothRadii(const std::vector<double>& q_prev, const std::vector<double>& q_hat,
                          int num_agents, int horizon, double gamma);

// The two readings of "converged" at iteration r ≥ 1, both against a threshold φ.
enum class StopRule {
  kQHat,  // Δq = max_j ‖q̂⁽ʳ⁾_j − q⁽ʳ⁻¹⁾_j‖₂ ≤ φ (Algorithm 1)
  kQ,     // max_j ‖q⁽ʳ⁾_j − q⁽ʳ⁻¹⁾_j‖₂ ≤ φ (the convergence equation)
};
const char* ToString(StopRule r);  // "qhat" | "q"

// The first r in 1..R at which `rule` holds, for the deployed radii q[0..R] and the
// estimates q_hat[0..R] (q_hat[0] is not read), each (N, H); −1 if it never does.
int StopIteration(StopRule rule, const std::vector<std::vector<double>>& q,
                  const std::vector<std::vector<double>>& q_hat, int num_agents, int horizon,
                  double phi);

}  // namespace endocp
