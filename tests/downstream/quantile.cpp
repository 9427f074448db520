// The downstream program: a conformal quantile from the installed endocp::calibration
// against a brute-force order statistic. Exit 0 when they agree, 1 with a message if not.
#include <algorithm>
#include <cmath>
#include <cstdio>
#include <vector>

#include "calibration/conformal.h"

int main() {
  // K = 200 distinct scores in a scrambled order: score i is (37 i mod 200) / 10.
  const int k = 200;
  std::vector<double> scores;
  for (int i = 0; i < k; ++i) scores.push_back(static_cast<double>((37 * i) % k) / 10.0);
  endocp::ConformalSettings settings;
  settings.epsilon = 0.1;
  settings.delta = 0.05;
  const endocp::ConformalRankChoice rank = endocp::DatasetConditionalRank(k, settings);
  std::vector<double> work = scores;
  const double q = endocp::DatasetConditionalQuantile(work, settings);

  // The p-th smallest score by counting: the value with exactly p - 1 scores below it.
  double brute = INFINITY;
  for (double s : scores) {
    const long below = std::count_if(scores.begin(), scores.end(), [&](double o) { return o < s; });
    if (below == rank.p - 1) brute = s;
  }
  // The rank itself, independently: 1 - eps of the scores, plus a margin for delta.
  const bool rank_plausible = rank.p >= std::ceil((1 - settings.epsilon) * (k + 1)) && rank.p <= k;
  if (q != brute || !rank_plausible) {
    std::printf("mismatch: p = %lld, quantile %g, order statistic %g\n",
                static_cast<long long>(rank.p), q, brute);
    return 1;
  }
  std::printf("p = %lld of K = %d: q = %g, as the order statistic\n",
              static_cast<long long>(rank.p), k, q);
  return 0;
}
