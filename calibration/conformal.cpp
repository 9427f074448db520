#include "calibration/conformal.h"

#include <algorithm>
#include <cmath>
#include <limits>
#include <stdexcept>

#include <boost/math/distributions/beta.hpp>

#include "calibration/scores.h"

namespace endocp {

void ConformalSettings::Validate() const {
  RequireIn(epsilon, kProbabilityBounds, "ConformalSettings.epsilon");
  RequireIn(delta, kProbabilityBounds, "ConformalSettings.delta");
}

ConformalRankChoice DatasetConditionalRank(int64_t k, const ConformalSettings& s) {
  s.Validate();
  if (k < 0) throw std::invalid_argument("number of calibration scores must be >= 0");
  ConformalRankChoice c;
  c.k = k;
  // Coverage of U_(K+1−v) is Beta(K+1−v, v); its δ-quantile falls as v grows, so search
  // downwards from the marginal choice v = ⌊(K+1)ε⌋ for the first v that meets 1 − ε.
  const int64_t v_max = static_cast<int64_t>(std::floor((k + 1) * s.epsilon + 1e-12));
  for (int64_t v = std::min(v_max, k); v >= 1; --v) {
    const boost::math::beta_distribution<double> coverage(static_cast<double>(k + 1 - v),
                                                          static_cast<double>(v));
    if (boost::math::quantile(coverage, s.delta) >= 1.0 - s.epsilon) {
      c.v = v;
      break;
    }
  }
  c.p = k + 1 - c.v;
  c.epsilon_effective = static_cast<double>(c.v) / static_cast<double>(k + 1);
  return c;
}

double DatasetConditionalQuantile(std::vector<double>& scores, const ConformalSettings& s) {
  return OrderStatistic(scores, DatasetConditionalRank(static_cast<int64_t>(scores.size()), s).p);
}

SmoothingStep SmoothRadii(const std::vector<double>& q_prev, const std::vector<double>& q_hat,
                          int num_agents, int horizon, double gamma) {
  const size_t n = static_cast<size_t>(num_agents) * horizon;
  if (num_agents < 1 || horizon < 1 || q_prev.size() != n || q_hat.size() != n)
    throw std::invalid_argument("SmoothRadii: radii must be (N, H)");
  if (!(gamma >= 0 && gamma <= 1)) throw std::invalid_argument("gamma must be in [0, 1]");
  SmoothingStep out;
  out.q.resize(n);
  for (int j = 0; j < num_agents; ++j) {
    double sq = 0;
    for (int k = 0; k < horizon; ++k) {
      const size_t i = static_cast<size_t>(j) * horizon + k;
      // The end points avoid 0·∞ = NaN when one side is infinite.
      out.q[i] = gamma == 1.0   ? q_hat[i]
                 : gamma == 0.0 ? q_prev[i]
                                : (1 - gamma) * q_prev[i] + gamma * q_hat[i];
      const double d = q_hat[i] == q_prev[i] ? 0.0 : q_hat[i] - q_prev[i];
      sq += d * d;
    }
    out.delta_q = std::max(out.delta_q, std::sqrt(sq));
  }
  return out;
}

}  // namespace endocp
