#include "engine/scenario.h"

#include <cmath>
#include <stdexcept>
#include <string>

#include <fmt/format.h>

namespace endocp {

void ScenarioSettings::Validate() const {
  RequireIn(num_agents, kNumAgentsBounds, "ScenarioSettings.num_agents");
  RequireIn(circle_diameter, kCircleDiameterBounds, "ScenarioSettings.circle_diameter");
  RequireIn(start_jitter, kJitterBounds, "ScenarioSettings.start_jitter");
  RequireIn(goal_jitter, kJitterBounds, "ScenarioSettings.goal_jitter");
  RequireIn(min_separation, kMinSeparationBounds, "ScenarioSettings.min_separation");
  // N points on a circle can be at most the side of the regular N-gon apart.
  const double best = diameter() * std::sin(M_PI / num_agents);
  RequireField(min_separation < best, min_separation, "ScenarioSettings.min_separation",
               fmt::format("{} m cannot be met by {} agents on a circle of diameter {} m",
                           min_separation, num_agents, diameter()));
  RequireIn(max_attempts, Bounds::AtLeast(1), "ScenarioSettings.max_attempts");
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
  const double radius = 0.5 * s.diameter();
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
