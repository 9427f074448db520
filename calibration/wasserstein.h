// The empirical 1-Wasserstein distance between two samples of scores, used to measure how
// far the score distribution moves from one calibration iteration to the next (an
// empirical look at Theorem 1's contraction). Pure arrays.
#pragma once

#include <vector>

namespace endocp {

// W₁(P_a, P_b) = ∫ |F_a(x) − F_b(x)| dx for the empirical distributions of `a` and `b`
// (any sizes ≥ 1; both are reordered). Exact: the integral of a step function, computed
// by a merge of the sorted samples. Non-finite values throw std::invalid_argument.
double EmpiricalWasserstein1(std::vector<double>& a, std::vector<double>& b);

}  // namespace endocp
