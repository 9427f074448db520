#include "calibration/scores.h"

#include <algorithm>
#include <cmath>
#include <limits>
#include <stdexcept>

namespace endocp {

void EpisodeMaxScores(int rows, int num_agents, int horizon, const double* state,
                      const double* prediction, double* scores) {
  std::fill(scores, scores + num_agents * horizon, 0.0);
  for (int t = 0; t < rows; ++t) {
    for (int j = 0; j < num_agents; ++j) {
      const double* pred = prediction + ((static_cast<int64_t>(t) * num_agents + j) * horizon) * 2;
      for (int k = 1; k <= horizon && t + k < rows; ++k) {
        const double px = pred[(k - 1) * 2], py = pred[(k - 1) * 2 + 1];
        if (!std::isfinite(px) || !std::isfinite(py)) continue;
        const double* y = state + (static_cast<int64_t>(t + k) * num_agents + j) * 4;
        const double e = std::hypot(y[0] - px, y[1] - py);
        double& u = scores[j * horizon + (k - 1)];
        u = std::max(u, e);
      }
    }
  }
}

int64_t ConformalRank(int64_t k, double epsilon) {
  if (!(epsilon > 0.0 && epsilon < 1.0))
    throw std::invalid_argument("conformal epsilon must be in (0, 1)");
  const double x = static_cast<double>(k + 1) * (1.0 - epsilon);
  // Round to nearest first so that an exact integer such as 19·(1−0.05)=18.05… is not
  // confused with 18.000000001 produced by rounding error.
  const double nearest = std::round(x);
  if (std::abs(x - nearest) <= 1e-9 * std::max(1.0, x)) return static_cast<int64_t>(nearest);
  return static_cast<int64_t>(std::ceil(x));
}

double OrderStatistic(std::vector<double>& values, int64_t p) {
  if (p < 1) throw std::invalid_argument("OrderStatistic: rank p must be >= 1");
  if (p > static_cast<int64_t>(values.size())) return std::numeric_limits<double>::infinity();
  auto nth = values.begin() + (p - 1);
  std::nth_element(values.begin(), nth, values.end());
  return *nth;
}

double ConformalQuantile(std::vector<double>& scores, double epsilon) {
  return OrderStatistic(scores, ConformalRank(static_cast<int64_t>(scores.size()), epsilon));
}

}  // namespace endocp
