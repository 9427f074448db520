// Dataset-conditional ranks against an independent binomial computation, coverage
// statistics on exchangeable scores, and the smoothing filter on a known contraction.
#include <algorithm>
#include <cmath>
#include <limits>
#include <random>
#include <vector>

#include <gtest/gtest.h>

#include "calibration/conformal.h"
#include "calibration/scores.h"
#include "tests/calibration/binomial_reference.h"

namespace endocp {
namespace {

using testing_reference::BruteForceConditionalRank;

TEST(DatasetConditionalRank, IsTheLargestValidVByBruteForce) {
  for (int64_t k : {5, 10, 30, 100, 250, 1000}) {
    for (double eps : {0.10, 0.15, 0.3}) {
      for (double delta : {0.01, 0.1, 0.5}) {
        const ConformalRankChoice c = DatasetConditionalRank(k, {eps, delta});
        EXPECT_EQ(c.p, BruteForceConditionalRank(k, eps, delta))
            << "K=" << k << " eps=" << eps << " delta=" << delta;
        EXPECT_EQ(c.v, k + 1 - c.p);
        EXPECT_DOUBLE_EQ(c.epsilon_effective, static_cast<double>(c.v) / (k + 1));
        EXPECT_LE(c.epsilon_effective, eps);
      }
    }
  }
}

// The smallest p with p ≥ (K+1)(1−ε) for ε = a/100, by counting up over the integers in
// exact integer arithmetic: p·100 ≥ (K+1)(100−a).
int64_t BruteForceMarginalRank(int64_t k, int a) {
  int64_t p = 0;
  while (p * 100 < (k + 1) * (100 - a)) ++p;
  return p;
}

TEST(MarginalRank, IsTheSmallestIntegerAboveTheQuantileByCounting) {
  for (int64_t k = 0; k <= 1200; k += (k < 300 ? 1 : 37)) {
    for (int a = 1; a < 100; ++a) {
      const double eps = a / 100.0;
      const int64_t want = BruteForceMarginalRank(k, a);
      for (const ConformalRankChoice& c :
           {MarginalRank(k, eps), ChooseRank(k, {eps, 0.3, RankRule::kMarginal})}) {
        ASSERT_EQ(c.p, want) << "K=" << k << " eps=" << eps;
        ASSERT_EQ(c.k, k);
        ASSERT_EQ(c.v, k + 1 - want);
        ASSERT_DOUBLE_EQ(c.epsilon_effective, static_cast<double>(k + 1 - want) / (k + 1));
        ASSERT_EQ(c.too_small(), want > k);
      }
    }
  }
  // δ plays no part in the marginal rank; the default rule is still the PAC one.
  EXPECT_EQ(ChooseRank(250, {0.15, 0.01, RankRule::kMarginal}).p,
            ChooseRank(250, {0.15, 0.4, RankRule::kMarginal}).p);
  EXPECT_EQ(ChooseRank(250, {0.15, 0.01}).p, DatasetConditionalRank(250, {0.15, 0.01}).p);
  EXPECT_EQ(ChooseRank(250, {0.15, 0.01}).p, 226);  // docs/protocol.md
  EXPECT_EQ(ChooseRank(250, {0.15, 0.01, RankRule::kMarginal}).p, 214);  // ⌈251 · 0.85⌉
  EXPECT_THROW(MarginalRank(-1, 0.1), std::invalid_argument);
  EXPECT_THROW(ChooseRank(10, {1.5, 0.1, RankRule::kMarginal}), std::invalid_argument);
}

// Against the closed forms: v = 1 needs δ^{1/K} ≥ 1 − ε (the Beta(K, 1) quantile), i.e.
// K ≥ ln δ / ln(1 − ε), and v ≤ (K + 1)ε, i.e. K ≥ 1/ε − 1 (all the marginal rank needs).
// And against the ranks themselves: K − 1 is too small, K is not.
TEST(SmallestCalibrationSet, IsTheClosedFormAndTheFirstKThatWorks) {
  ConformalSettings s;
  EXPECT_EQ(SmallestCalibrationSet(s), 29);  // ε = 0.15, δ = 0.01: ln 0.01 / ln 0.85 = 28.3
  for (double eps : {0.01, 0.05, 0.1, 0.15, 0.3, 0.5, 0.9}) {
    for (double delta : {1e-6, 1e-3, 0.01, 0.05, 0.2, 0.5}) {
      s.epsilon = eps;
      s.delta = delta;
      s.rank = RankRule::kPac;
      const double beta = std::log(delta) / std::log1p(-eps), count = 1.0 / eps - 1.0;
      const int64_t k = SmallestCalibrationSet(s);
      // Away from integer bounds the closed form decides; at one, the ranks below do.
      const auto off_integer = [](double x) { return std::abs(x - std::round(x)) > 1e-9; };
      if (off_integer(beta) && off_integer(count)) {
        EXPECT_EQ(k, std::max(static_cast<int64_t>(std::ceil(beta)),
                              static_cast<int64_t>(std::ceil(count))))
            << eps << " " << delta;
      }
      EXPECT_FALSE(DatasetConditionalRank(k, s).too_small()) << eps << " " << delta;
      if (k > 1) {
        EXPECT_TRUE(DatasetConditionalRank(k - 1, s).too_small()) << eps << " " << delta;
      }
      s.rank = RankRule::kMarginal;
      const int64_t m = SmallestCalibrationSet(s);
      EXPECT_FALSE(MarginalRank(m, eps).too_small()) << eps;
      if (m > 1) {
        EXPECT_TRUE(MarginalRank(m - 1, eps).too_small()) << eps;
      }
      const double marginal = 1.0 / eps - 1.0;
      if (std::abs(marginal - std::round(marginal)) > 1e-9) {
        EXPECT_EQ(m, std::max<int64_t>(1, static_cast<int64_t>(std::ceil(marginal)))) << eps;
      }
    }
  }
}

TEST(MarginalRank, NeverMoreConservativeThanThePacRank) {
  for (int64_t k : {20, 100, 250, 1000}) {
    for (double eps : {0.1, 0.15, 0.3}) {
      EXPECT_LE(MarginalRank(k, eps).p, DatasetConditionalRank(k, {eps, 0.01}).p)
          << "K=" << k << " eps=" << eps;
    }
  }
}

TEST(DatasetConditionalRank, MonotoneInDeltaAndK) {
  for (double eps : {0.1, 0.15}) {
    double prev = -1;
    for (double delta : {0.001, 0.01, 0.05, 0.1, 0.3, 0.6}) {
      const double e = DatasetConditionalRank(250, {eps, delta}).epsilon_effective;
      EXPECT_GE(e, prev) << "a looser delta never makes the radius more conservative";
      prev = e;
    }
    // Larger calibration sets approach the marginal ε from below.
    double small = DatasetConditionalRank(100, {eps, 0.01}).epsilon_effective;
    double large = DatasetConditionalRank(10000, {eps, 0.01}).epsilon_effective;
    EXPECT_LT(small, large);
    EXPECT_GT(large, eps - 0.02);
  }
  // Too few scores: no order statistic can give the guarantee.
  const ConformalRankChoice tiny = DatasetConditionalRank(10, {0.05, 0.01});
  EXPECT_TRUE(tiny.too_small());
  std::vector<double> s(10, 1.0);
  EXPECT_TRUE(std::isinf(DatasetConditionalQuantile(s, {0.05, 0.01})));
}

TEST(DatasetConditionalQuantile, CoverageHoldsWithProbabilityOneMinusDelta) {
  // Uniform scores: the conditional coverage of a threshold q is exactly q.
  const int64_t k = 250;
  const ConformalSettings cs{0.15, 0.1};
  const int trials = 4000;
  std::mt19937_64 gen(42);
  std::uniform_real_distribution<double> u(0.0, 1.0);
  int good = 0;
  std::vector<double> scores(k);
  for (int t = 0; t < trials; ++t) {
    for (double& x : scores) x = u(gen);
    good += DatasetConditionalQuantile(scores, cs) >= 1.0 - cs.epsilon;
  }
  const double rate = static_cast<double>(good) / trials;
  const double sigma = std::sqrt(cs.delta * (1 - cs.delta) / trials);
  EXPECT_GE(rate, 1.0 - cs.delta - 3 * sigma) << "coverage frequency " << rate;
  // The marginal rank of eq. (CP_threshold) alone is not conditionally valid this often.
  int marginal_good = 0;
  for (int t = 0; t < trials; ++t) {
    for (double& x : scores) x = u(gen);
    marginal_good += ConformalQuantile(scores, cs.epsilon) >= 1.0 - cs.epsilon;
  }
  EXPECT_LT(static_cast<double>(marginal_good) / trials, 1.0 - cs.delta);
}

TEST(SmoothRadii, ConvergesToTheFixedPointOfAContraction) {
  // q̂ = T(q) = 0.5 q + 1 elementwise has the fixed point q* = 2; with smoothing γ the
  // iteration is q ← (1 − γ/2) q + γ, so the error shrinks by (1 − γ/2) per step.
  const int n = 2, h = 3;
  const double gamma = 0.8, phi = 1e-6;
  std::vector<double> q(n * h, 0.0);
  double previous_dq = 1e9;
  int iterations = 0;
  for (; iterations < 200; ++iterations) {
    std::vector<double> q_hat(q.size());
    for (size_t i = 0; i < q.size(); ++i) q_hat[i] = 0.5 * q[i] + 1.0;
    const SmoothingStep step = SmoothRadii(q, q_hat, n, h, gamma);
    EXPECT_LT(step.delta_q, previous_dq);
    previous_dq = step.delta_q;
    q = step.q;
    if (step.delta_q <= phi) break;
  }
  for (double x : q) EXPECT_NEAR(x, 2.0, 1e-5);
  // Δq_r = ‖q̂ − q‖ = 0.5·|q_r − 2|·√H, with |q_r − 2| = 2 (1 − γ/2)^r.
  const double want = std::ceil(std::log(phi / (std::sqrt(h) * 1.0)) / std::log(1 - gamma / 2));
  EXPECT_NEAR(iterations, want, 1.0);
}

TEST(SmoothRadii, MaxOverAgentsAndInfiniteRadii) {
  const std::vector<double> prev{0, 0, 1, 1};
  const std::vector<double> hat{3, 4, 1, 1};
  const SmoothingStep s = SmoothRadii(prev, hat, 2, 2, 0.5);
  EXPECT_DOUBLE_EQ(s.delta_q, 5.0);  // agent 0: ‖(3, 4)‖; agent 1: 0
  EXPECT_DOUBLE_EQ(s.q[0], 1.5);
  const double inf = std::numeric_limits<double>::infinity();
  const SmoothingStep t = SmoothRadii({1.0, inf}, {inf, 2.0}, 1, 2, 1.0);
  EXPECT_TRUE(std::isinf(t.q[0]));
  EXPECT_EQ(t.q[1], 2.0);  // γ = 1 takes the estimate, no 0·∞
  EXPECT_THROW(SmoothRadii(prev, hat, 2, 2, 1.5), std::invalid_argument);
}

// The two readings of the stop rule on a hand-made run, N = 1, H = 1, γ = 0.5, φ = 0.2:
//   r   q̂⁽ʳ⁾   q⁽ʳ⁾ = (q⁽ʳ⁻¹⁾ + q̂⁽ʳ⁾)/2   |q̂⁽ʳ⁾ − q⁽ʳ⁻¹⁾|   |q⁽ʳ⁾ − q⁽ʳ⁻¹⁾|
//   0    –     0
//   1   1.0    0.5                        1.0              0.5
//   2   0.8    0.65                       0.3              0.15   ← q rule stops
//   3   0.7    0.675                      0.05             0.025  ← q̂ rule stops
TEST(StopIteration, TheTwoReadingsStopAtDifferentIterations) {
  const double nan = std::numeric_limits<double>::quiet_NaN();
  const std::vector<std::vector<double>> q{{0.0}, {0.5}, {0.65}, {0.675}};
  const std::vector<std::vector<double>> q_hat{{nan}, {1.0}, {0.8}, {0.7}};
  EXPECT_EQ(StopIteration(StopRule::kQHat, q, q_hat, 1, 1, 0.2), 3);
  EXPECT_EQ(StopIteration(StopRule::kQ, q, q_hat, 1, 1, 0.2), 2);
  // φ below every change: neither stops; φ at a change itself (0.5, exact in binary): ≤ holds there.
  EXPECT_EQ(StopIteration(StopRule::kQHat, q, q_hat, 1, 1, 0.01), -1);
  EXPECT_EQ(StopIteration(StopRule::kQ, q, q_hat, 1, 1, 0.01), -1);
  EXPECT_EQ(StopIteration(StopRule::kQ, q, q_hat, 1, 1, 0.5), 1);
  EXPECT_EQ(StopIteration(StopRule::kQHat, q, q_hat, 1, 1, 0.31), 2);
  // The row-0 estimate (NaN) is never read, and a run of row 0 alone never stops.
  EXPECT_EQ(StopIteration(StopRule::kQHat, {{0.0}}, {{nan}}, 1, 1, 1e9), -1);
  EXPECT_THROW(StopIteration(StopRule::kQ, q, {{nan}}, 1, 1, 0.2), std::invalid_argument);
}

TEST(StopIteration, NormIsTheLargestAgentsEuclideanNorm) {
  // N = 2, H = 2. r = 1: agent 0 changes by (3, 4) → 5 in q̂, (1.5, 2) → 2.5 in q; agent 1
  // by (0.6, 0.8) → 1 in q̂ and 0.5 in q. The maximum over agents is agent 0's.
  const std::vector<std::vector<double>> q{{0, 0, 1, 1}, {1.5, 2, 1.3, 1.4}};
  const std::vector<std::vector<double>> q_hat{{0, 0, 0, 0}, {3, 4, 1.6, 1.8}};
  EXPECT_EQ(StopIteration(StopRule::kQHat, q, q_hat, 2, 2, 5.0), 1);
  EXPECT_EQ(StopIteration(StopRule::kQHat, q, q_hat, 2, 2, 4.99), -1);
  EXPECT_EQ(StopIteration(StopRule::kQ, q, q_hat, 2, 2, 2.5), 1);
  EXPECT_EQ(StopIteration(StopRule::kQ, q, q_hat, 2, 2, 2.49), -1);
  EXPECT_DOUBLE_EQ(RadiusChange(q_hat[1], q[0], 2, 2), 5.0);
  EXPECT_DOUBLE_EQ(RadiusChange(q[1], q[0], 2, 2), 2.5);
}

}  // namespace
}  // namespace endocp
