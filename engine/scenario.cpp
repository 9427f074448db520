#include "engine/scenario.h"

#include <cmath>
#include <stdexcept>
#include <string>

namespace endocp {

void ScenarioSettings::Validate() const {
  if (num_agents < 2 || num_agents > kMaxAgents)
    throw std::invalid_argument("agents must be between 2 and " + std::to_string(kMaxAgents) +
                                ", got " + std::to_string(num_agents));
  if (!(std::isfinite(circle_diameter) && circle_diameter > 0))
    throw std::invalid_argument("circle_diameter must be > 0");
  if (!(start_jitter >= 0 && start_jitter <= M_PI && goal_jitter >= 0 && goal_jitter <= M_PI))
    throw std::invalid_argument("start_jitter and goal_jitter must be in [0, pi]");
  if (!(std::isfinite(min_separation) && min_separation >= 0))
    throw std::invalid_argument("min_separation must be >= 0");
  // N points on a circle can be at most the side of the regular N-gon apart.
  const double best = circle_diameter * std::sin(M_PI / num_agents);
  if (min_separation >= best)
    throw std::invalid_argument("min_separation " + std::to_string(min_separation) +
                                " m cannot be met by " + std::to_string(num_agents) +
                                " agents on a circle of diameter " +
                                std::to_string(circle_diameter) + " m");
  if (max_attempts < 1) throw std::invalid_argument("max_attempts must be >= 1");
}

namespace {
bool Separated(const Eigen::Matrix<double, 2, kMaxAgents>& p, int n, double d) {
  for (int i = 0; i < n; ++i)
    for (int j = i + 1; j < n; ++j)
      if ((p.col(i) - p.col(j)).norm() < d) return false;
  return true;
}
}  // namespace

Scenario GenerateScenario(const ScenarioSettings& s, Rng& rng) {
  Scenario sc;
  sc.num_agents = s.num_agents;
  sc.start.setZero();
  sc.goal.setZero();
  const double radius = 0.5 * s.circle_diameter;
  for (int attempt = 1; attempt <= s.max_attempts; ++attempt) {
    const double alpha0 = rng.Uniform(0.0, 2.0 * M_PI);
    for (int i = 0; i < s.num_agents; ++i) {
      const double a = alpha0 + 2.0 * M_PI * i / s.num_agents +
                       rng.Uniform(-s.start_jitter, s.start_jitter);
      const double b = a + M_PI + rng.Uniform(-s.goal_jitter, s.goal_jitter);
      sc.start.col(i) << radius * std::cos(a), radius * std::sin(a);
      sc.goal.col(i) << radius * std::cos(b), radius * std::sin(b);
    }
    if (Separated(sc.start, s.num_agents, s.min_separation) &&
        Separated(sc.goal, s.num_agents, s.min_separation)) {
      sc.attempts = attempt;
      return sc;
    }
  }
  throw std::runtime_error("scenario generator: no start/goal set met min_separation after " +
                           std::to_string(s.max_attempts) + " attempts");
}

}  // namespace endocp
