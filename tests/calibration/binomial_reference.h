// Independent references for conformal ranks and their coverage, by direct binomial sums
// in log space (no Boost): the identity P[Beta(a, n+1−a) ≤ x] = P[Binomial(n, x) ≥ a]
// turns every Beta statement of the paper into a binomial tail.
#pragma once

#include <algorithm>
#include <cmath>
#include <cstdint>

namespace endocp::testing_reference {

// P[Binomial(n, x) = i].
inline double BinomialPmf(int64_t n, double x, int64_t i) {
  return std::exp(std::lgamma(n + 1.0) - std::lgamma(i + 1.0) - std::lgamma(n - i + 1.0) +
                  i * std::log(x) + (n - i) * std::log1p(-x));
}

// P[Binomial(n, x) ≥ a].
inline double BinomialUpperTail(int64_t n, double x, int64_t a) {
  double total = 0;
  for (int64_t i = std::max<int64_t>(a, 0); i <= n; ++i) total += BinomialPmf(n, x, i);
  return total;
}

// Beta⁻¹_{K+1−v, v}(δ) ≥ 1 − ε  ⟺  P[Beta(K+1−v, v) ≤ 1 − ε] ≤ δ.
inline bool MeetsGuarantee(int64_t k, int64_t v, double eps, double delta) {
  return BinomialUpperTail(k, 1.0 - eps, k + 1 - v) <= delta * (1 + 1e-9);
}

// The dataset-conditional rank p = K + 1 − v by brute force over every v ≤ ⌊(K+1)ε⌋.
inline int64_t BruteForceConditionalRank(int64_t k, double eps, double delta) {
  int64_t best_v = 0;
  const int64_t v_max = static_cast<int64_t>(std::floor((k + 1) * eps + 1e-12));
  for (int64_t v = 1; v <= std::min(v_max, k); ++v)
    if (MeetsGuarantee(k, v, eps, delta)) best_v = v;
  return k + 1 - best_v;
}

// For K i.i.d. Uniform(0, 1) scores the conditional coverage of U_(p) is U_(p) itself, so
// P[coverage ≥ 1 − ε] = P[U_(p) ≥ 1 − ε] = P[Binomial(K, 1 − ε) ≤ p − 1].
inline double ProbabilityCoverageMet(int64_t k, int64_t p, double eps) {
  if (p > k) return 1.0;  // U_(K+1) = +∞ always covers
  return 1.0 - BinomialUpperTail(k, 1.0 - eps, p);
}

}  // namespace endocp::testing_reference
