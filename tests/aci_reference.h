// A plain reference of ACI's per-cell update (Gibbs & Candès 2021), written apart from
// calibration/adaptive_conformal.cpp: a growing list of errors, a full sort and the
// definition of the empirical quantile (the smallest x with #{e ≤ x} ≥ (1 − α) n).
#pragma once

#include <algorithm>
#include <vector>

namespace endocp::test {

struct AciReferenceCell {
  double epsilon, eta, cap;
  int window;
  double alpha;
  std::vector<double> seen;  // every error observed, oldest first

  AciReferenceCell(double eps, double eta_, int w, double cap_)
      : epsilon(eps), eta(eta_), cap(cap_), window(w), alpha(eps) {}

  void Observe(double error, double radius_used) {
    const double err = error > radius_used ? 1.0 : 0.0;
    alpha = alpha + eta * (epsilon - err);
    seen.push_back(error);
  }

  double Radius() const {
    const int total = static_cast<int>(seen.size());
    const int n = std::min(total, window);
    if (alpha >= 1.0) return 0.0;
    if (n == 0 || alpha <= 0.0) return cap;
    std::vector<double> recent(seen.end() - n, seen.end());
    std::sort(recent.begin(), recent.end());
    const double need = (1.0 - alpha) * n - 1e-12;
    for (int i = 0; i < n; ++i) {
      int at_most = 0;
      for (double e : recent) at_most += e <= recent[i] ? 1 : 0;
      if (at_most >= need) return std::min(recent[i], cap);
    }
    return std::min(recent.back(), cap);
  }
};

}  // namespace endocp::test
