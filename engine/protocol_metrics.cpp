#include "engine/protocol_metrics.h"

#include <algorithm>
#include <cmath>
#include <cstdint>
#include <limits>
#include <utility>
#include <vector>

#include "calibration/wasserstein.h"
#include "engine/calibration_reduce.h"

namespace endocp {
namespace {

constexpr double kNaN = std::numeric_limits<double>::quiet_NaN();

// A truth within this distance of the region counts as inside it. The LSTM's first
// predicted step is the exact kinematic step, so step-1 errors are floating-point rounding
// (~1e-15 m) and q_1 is of the same size; without a tolerance, "misdetection" at k = 1
// would compare rounding noise with rounding noise (docs/protocol.md).
constexpr double kMisdetectionTolerance = 1e-9;  // [m]

}  // namespace

Calibration CalibrateSet(const std::vector<EpisodeSummary>& episodes,
                         const std::vector<int>& calibrated, int n, int h,
                         const ConformalSettings& conformal, ScoreMode mode) {
  const int m = static_cast<int>(calibrated.size());
  std::vector<double> scores;
  scores.reserve(episodes.size() * static_cast<size_t>(m) * h);
  for (const EpisodeSummary& e : episodes) {
    for (int j : calibrated) {
      const auto* row = &e.scores[static_cast<size_t>(j) * h];
      scores.insert(scores.end(), row, row + h);
    }
  }
  const CalibrationResult r = CalibrateScores(std::move(scores), m, h, conformal, mode);
  Calibration c;
  c.rank = r.rank;
  c.q_hat.assign(static_cast<size_t>(n) * h, 0.0);
  for (int a = 0; a < m; ++a) {
    std::copy(r.q.begin() + static_cast<size_t>(a) * h, r.q.begin() + static_cast<size_t>(a + 1) * h,
              c.q_hat.begin() + static_cast<size_t>(calibrated[a]) * h);
  }
  return c;
}

ScoreDistance Wasserstein(const std::vector<double>& a_scores,
                          const std::vector<double>& b_scores, int n, int h,
                          const std::vector<int>& calibrated) {
  const size_t nh = static_cast<size_t>(n) * h;
  ScoreDistance d;
  d.w1.assign(nh, kNaN);
  const size_t ka = a_scores.size() / nh, kb = b_scores.size() / nh;
  std::vector<double> a(ka), b(kb);
  for (int j : calibrated) {
    double sq = 0.0;
    for (int s = 0; s < h; ++s) {
      const size_t cell = static_cast<size_t>(j) * h + s;
      for (size_t e = 0; e < ka; ++e) a[e] = a_scores[e * nh + cell];
      for (size_t e = 0; e < kb; ++e) b[e] = b_scores[e * nh + cell];
      const double w = EmpiricalWasserstein1(a, b);
      d.w1[cell] = w;
      sq += w * w;
    }
    d.norm = std::max(d.norm, std::sqrt(sq));
  }
  return d;
}

int StopIterationOf(const MethodResult& m, StopRule rule, double phi, int n, int h) {
  std::vector<std::vector<double>> q, q_hat;
  for (const IterationResult& row : m.rows) {
    q.push_back(row.q);
    q_hat.push_back(row.q_hat);
  }
  return StopIteration(rule, q, q_hat, n, h, phi);
}

EvaluationMetrics Evaluate(const std::vector<EpisodeSummary>& episodes, int num_agents,
                           int horizon, const std::vector<double>& q,
                           const std::vector<int>& calibrated_agents,
                           const std::vector<int>& cp_agents, bool per_agent_collisions) {
  EvaluationMetrics m;
  const int64_t e_count = static_cast<int64_t>(episodes.size());
  m.episodes = e_count;
  m.status_count.assign(kNumEpisodeStatus, 0);
  m.misdetection_step.assign(horizon, 0.0);
  if (e_count == 0) return m;
  int64_t coll_ep = 0, coll_agent = 0, succ = 0, nav_n = 0, other_n = 0;
  double nav = 0, dev_e = 0, dev_o = 0;
  std::vector<int64_t> miss(horizon, 0);
  for (const EpisodeSummary& e : episodes) {
    m.status_count[e.status] += 1;
    coll_ep += AnyCollided(e.collided.data(), num_agents);
    for (int i = 0; i < num_agents; ++i) coll_agent += e.collided[i] != 0;
    if (e.success) {
      ++succ;
      for (int i : cp_agents) {
        if (e.reached_goal[i]) {
          nav += e.nav_time[i];
          ++nav_n;
        }
      }
    }
    dev_e += e.deviation[0];
    for (int i = 1; i < num_agents; ++i) {
      dev_o += e.deviation[i];
      ++other_n;
    }
    for (int j : calibrated_agents) {
      for (int k = 0; k < horizon; ++k) {
        const size_t cell = static_cast<size_t>(j) * horizon + k;
        miss[k] += e.aci_missed.empty() ? e.scores[cell] > q[cell] + kMisdetectionTolerance
                                        : e.aci_missed[cell] != 0;
      }
    }
  }
  const double e_d = static_cast<double>(e_count);
  m.collision_episode = 100.0 * coll_ep / e_d;
  m.collision = per_agent_collisions ? 100.0 * coll_agent / (e_d * num_agents) : m.collision_episode;
  m.success = 100.0 * succ / e_d;
  m.nav_time = nav_n > 0 ? nav / nav_n : kNaN;
  m.ego_deviation = dev_e / e_d;
  m.other_deviation = other_n > 0 ? dev_o / other_n : kNaN;
  // With q = 0 every error is a "misdetection"; the paper prints "-" there.
  bool any_radius = !episodes[0].aci_missed.empty();  // ACI's radii are never all 0
  for (int j : calibrated_agents)
    for (int k = 0; k < horizon; ++k) any_radius |= q[static_cast<size_t>(j) * horizon + k] > 0;
  const double pairs = e_d * static_cast<double>(calibrated_agents.size());
  double all = 0;
  for (int k = 0; k < horizon; ++k) {
    m.misdetection_step[k] = any_radius && pairs > 0 ? 100.0 * miss[k] / pairs : kNaN;
    all += m.misdetection_step[k];
  }
  m.misdetection = all / horizon;
  return m;
}

}  // namespace endocp
