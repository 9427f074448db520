// The empirical W1 against independent references: the optimal matching found by brute
// force over all permutations (equal sizes), a shift, and a replicated sample (unequal sizes).
#include "calibration/wasserstein.h"

#include <algorithm>
#include <cmath>
#include <numeric>
#include <random>
#include <stdexcept>
#include <vector>

#include <gtest/gtest.h>

namespace endocp {
namespace {

// min over permutations σ of (1/n) Σ |a_i − b_σ(i)|: W1 between two n-point empirical
// measures is an optimal assignment problem.
double BruteForceMatching(const std::vector<double>& a, std::vector<double> b) {
  std::sort(b.begin(), b.end());
  double best = INFINITY;
  do {
    double s = 0;
    for (size_t i = 0; i < a.size(); ++i) s += std::abs(a[i] - b[i]);
    best = std::min(best, s / a.size());
  } while (std::next_permutation(b.begin(), b.end()));
  return best;
}

TEST(EmpiricalWasserstein1, EqualsTheOptimalMatchingByBruteForce) {
  std::mt19937_64 rng(5);
  std::normal_distribution<double> g(0.0, 1.0);
  for (int trial = 0; trial < 40; ++trial) {
    const int n = 1 + trial % 7;
    std::vector<double> a(n), b(n);
    for (double& x : a) x = g(rng);
    for (double& x : b) x = 0.5 + 2.0 * g(rng);
    if (trial % 5 == 0) b[0] = a[0];  // ties across the samples
    const double ref = BruteForceMatching(a, b);
    std::vector<double> a2 = a, b2 = b;
    EXPECT_NEAR(EmpiricalWasserstein1(a2, b2), ref, 1e-12) << "n = " << n;
  }
}

TEST(EmpiricalWasserstein1, ShiftAndReplicationAndSymmetry) {
  std::vector<double> a{0.3, 1.2, -0.7, 2.5, 0.3};
  std::vector<double> shifted = a;
  for (double& x : shifted) x += 0.8;
  std::vector<double> a1 = a;
  EXPECT_NEAR(EmpiricalWasserstein1(a1, shifted), 0.8, 1e-12);
  // Replicating every point of a sample three times leaves its distribution unchanged,
  // so distances to it do not change although the sizes now differ.
  std::vector<double> b{1.0, -2.0, 0.5, 4.0};
  std::vector<double> b3;
  for (int r = 0; r < 3; ++r) b3.insert(b3.end(), b.begin(), b.end());
  std::vector<double> x1 = a, y1 = b, x2 = a, y2 = b3, x3 = b3, y3 = a;
  const double d = EmpiricalWasserstein1(x1, y1);
  EXPECT_NEAR(EmpiricalWasserstein1(x2, y2), d, 1e-12);
  EXPECT_NEAR(EmpiricalWasserstein1(x3, y3), d, 1e-12);
  std::vector<double> same1 = b, same2 = b3;
  EXPECT_NEAR(EmpiricalWasserstein1(same1, same2), 0.0, 1e-15);
  // Unequal sizes with a closed form: {0} against {0, 1}: |F_a − F_b| = 1/2 on [0, 1).
  std::vector<double> p{0.0}, q{0.0, 1.0};
  EXPECT_NEAR(EmpiricalWasserstein1(p, q), 0.5, 1e-15);
}

TEST(EmpiricalWasserstein1, RejectsEmptyAndNonFiniteSamples) {
  std::vector<double> empty, one{1.0}, bad{1.0, NAN}, inf{INFINITY};
  EXPECT_THROW(EmpiricalWasserstein1(empty, one), std::invalid_argument);
  EXPECT_THROW(EmpiricalWasserstein1(one, bad), std::invalid_argument);
  EXPECT_THROW(EmpiricalWasserstein1(inf, one), std::invalid_argument);
}

}  // namespace
}  // namespace endocp
