#include "calibration/conformal.h"

#include <algorithm>
#include <cmath>
#include <limits>
#include <stdexcept>

#include <boost/math/distributions/beta.hpp>

#include "calibration/scores.h"
#include "common/enum_names.h"

namespace endocp {

namespace {
constexpr EnumName<RankRule> kRankRuleNames[] = {{RankRule::kPac, "pac"},
                                                 {RankRule::kMarginal, "marginal"}};
constexpr EnumName<StopRule> kStopRuleNames[] = {{StopRule::kQHat, "qhat"}, {StopRule::kQ, "q"}};
}  // namespace

const char* ToString(RankRule r) { return NameOf(r, kRankRuleNames); }
const char* ToString(StopRule r) { return NameOf(r, kStopRuleNames); }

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

ConformalRankChoice MarginalRank(int64_t k, double epsilon) {
  if (k < 0) throw std::invalid_argument("number of calibration scores must be >= 0");
  ConformalRankChoice c;
  c.k = k;
  c.p = ConformalRank(k, epsilon);
  c.v = k + 1 - c.p;
  c.epsilon_effective = static_cast<double>(c.v) / static_cast<double>(k + 1);
  return c;
}

ConformalRankChoice ChooseRank(int64_t k, const ConformalSettings& s) {
  s.Validate();
  return s.rank == RankRule::kMarginal ? MarginalRank(k, s.epsilon) : DatasetConditionalRank(k, s);
}

int64_t SmallestCalibrationSet(const ConformalSettings& s) {
  s.Validate();
  // too_small() holds below the answer and not from it on (v grows with K).
  int64_t hi = 1;
  while (ChooseRank(hi, s).too_small()) {
    if (hi > (int64_t{1} << 40)) throw std::invalid_argument("calibration: no K up to 2^40 works");
    hi *= 2;
  }
  int64_t lo = hi / 2;  // too small (or 0)
  while (hi - lo > 1) {
    const int64_t mid = lo + (hi - lo) / 2;
    (ChooseRank(mid, s).too_small() ? lo : hi) = mid;
  }
  return hi;
}

double DatasetConditionalQuantile(std::vector<double>& scores, const ConformalSettings& s) {
  return OrderStatistic(scores, DatasetConditionalRank(static_cast<int64_t>(scores.size()), s).p);
}

double RadiusChange(const std::vector<double>& a, const std::vector<double>& b, int num_agents,
                    int horizon) {
  const size_t n = static_cast<size_t>(num_agents) * horizon;
  if (num_agents < 1 || horizon < 1 || a.size() != n || b.size() != n)
    throw std::invalid_argument("radii must be (N, H)");
  double change = 0;
  for (int j = 0; j < num_agents; ++j) {
    double sq = 0;
    for (int k = 0; k < horizon; ++k) {
      const size_t i = static_cast<size_t>(j) * horizon + k;
      const double d = a[i] == b[i] ? 0.0 : a[i] - b[i];
      sq += d * d;
    }
    change = std::max(change, std::sqrt(sq));
  }
  return change;
}

SmoothingStep SmoothRadii(const std::vector<double>& q_prev, const std::vector<double>& q_hat,
                          int num_agents, int horizon, double gamma) {
  const size_t n = static_cast<size_t>(num_agents) * horizon;
  if (num_agents < 1 || horizon < 1 || q_prev.size() != n || q_hat.size() != n)
    throw std::invalid_argument("SmoothRadii: radii must be (N, H)");
  if (!(gamma >= 0 && gamma <= 1)) throw std::invalid_argument("gamma must be in [0, 1]");
  SmoothingStep out;
  out.q.resize(n);
  for (size_t i = 0; i < n; ++i) {
    // The end points avoid 0·∞ = NaN when one side is infinite.
    out.q[i] = gamma == 1.0   ? q_hat[i]
               : gamma == 0.0 ? q_prev[i]
                              : (1 - gamma) * q_prev[i] + gamma * q_hat[i];
  }
  out.delta_q = RadiusChange(q_hat, q_prev, num_agents, horizon);
  return out;
}

int StopIteration(StopRule rule, const std::vector<std::vector<double>>& q,
                  const std::vector<std::vector<double>>& q_hat, int num_agents, int horizon,
                  double phi) {
  if (q.size() != q_hat.size())
    throw std::invalid_argument("StopIteration: q and q_hat must hold the same iterations");
  for (size_t r = 1; r < q.size(); ++r) {
    const std::vector<double>& now = rule == StopRule::kQHat ? q_hat[r] : q[r];
    if (RadiusChange(now, q[r - 1], num_agents, horizon) <= phi) return static_cast<int>(r);
  }
  return -1;
}

}  // namespace endocp
