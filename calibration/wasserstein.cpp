#include "calibration/wasserstein.h"

#include <algorithm>
#include <cmath>
#include <stdexcept>

namespace endocp {

double EmpiricalWasserstein1(std::vector<double>& a, std::vector<double>& b) {
  if (a.empty() || b.empty())
    throw std::invalid_argument("EmpiricalWasserstein1: both samples need at least one value");
  for (const std::vector<double>* v : {&a, &b}) {
    for (double x : *v) {
      if (!std::isfinite(x))
        throw std::invalid_argument("EmpiricalWasserstein1: the samples must be finite");
    }
  }
  std::sort(a.begin(), a.end());
  std::sort(b.begin(), b.end());
  const double na = static_cast<double>(a.size()), nb = static_cast<double>(b.size());
  // Sweep the merged breakpoints; between two consecutive ones both CDFs are constant.
  size_t i = 0, j = 0;
  double x_prev = std::min(a.front(), b.front()), sum = 0.0;
  while (i < a.size() || j < b.size()) {
    const double x = j == b.size() || (i < a.size() && a[i] <= b[j]) ? a[i] : b[j];
    sum += std::abs(static_cast<double>(i) / na - static_cast<double>(j) / nb) * (x - x_prev);
    while (i < a.size() && a[i] == x) ++i;
    while (j < b.size() && b[j] == x) ++j;
    x_prev = x;
  }
  return sum;
}

}  // namespace endocp
