// Start/goal generator: N agents on a circle, each heading across it (the paper's
// "bias towards diagonal opposition"), with random angular displacement and minimum
// separations between starts and between goals.
#pragma once

#include <cmath>

#include <Eigen/Core>

#include "common/bounds.h"
#include "common/random.h"
#include "engine/episode_record.h"

namespace endocp {

struct ScenarioSettings {
  int num_agents = 2;             // N ≥ 2
  double circle_diameter = 0.0;   // D [m]; 0 = the paper's: 10 for 2 agents, 15 for more
  double start_jitter = 0.35;     // max angular displacement of a start around its slot [rad]
  double goal_jitter = 0.35;      // max angular displacement of a goal from opposition [rad]
  double min_separation = 2.0;    // minimum distance between any two starts / goals [m]
  int max_attempts = 1000;        // rejection-sampling attempts before giving up

  // Ranges of the fields above that the command line sets (Validate checks them).
  static constexpr Bounds kNumAgentsBounds = Bounds::Closed(2, kMaxAgents);
  static constexpr Bounds kCircleDiameterBounds = Bounds::AtLeast(0);
  static constexpr Bounds kJitterBounds = Bounds::Closed(0, M_PI);  // start and goal
  static constexpr Bounds kMinSeparationBounds = Bounds::AtLeast(0);

  // D in use [m]: circle_diameter, or the paper's for N if it is 0.
  double diameter() const {
    return circle_diameter > 0 ? circle_diameter : num_agents == 2 ? 10.0 : 15.0;
  }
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
