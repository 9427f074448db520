// Start/goal generator: N agents on a circle, each heading across it (the paper's
// "bias towards diagonal opposition"), with random angular displacement and minimum
// separations between starts and between goals.
#pragma once

#include <Eigen/Core>

#include "engine/episode_record.h"
#include "common/random.h"

namespace endocp {

struct ScenarioSettings {
  int num_agents = 2;             // N ≥ 2
  double circle_diameter = 10.0;  // D [m]; the paper uses 10 (2 agents) and 15 (3 agents)
  double start_jitter = 0.35;     // max angular displacement of a start around its slot [rad]
  double goal_jitter = 0.35;      // max angular displacement of a goal from opposition [rad]
  double min_separation = 2.0;    // minimum distance between any two starts / goals [m]
  int max_attempts = 1000;        // rejection-sampling attempts before giving up

  void Validate() const;  // throws std::invalid_argument
};

struct Scenario {
  Eigen::Matrix<double, 2, kMaxAgents> start;  // (2, N)
  Eigen::Matrix<double, 2, kMaxAgents> goal;   // (2, N)
  int num_agents = 0;
  int attempts = 0;  // rejection-sampling draws used (≥ 1)
};

// Agent i's start angle is α₀ + 2πi/N + U(−start_jitter, start_jitter), its goal angle the
// start angle + π + U(−goal_jitter, goal_jitter), both on the circle of diameter D.
// Draws are repeated until all starts and all goals are min_separation apart; throws
// std::runtime_error if max_attempts is exhausted (settings that cannot be met).
Scenario GenerateScenario(const ScenarioSettings& settings, Rng& rng);

}  // namespace endocp
