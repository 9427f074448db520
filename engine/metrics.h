// Aggregate metrics over an episode set, accumulated in episode-index order (so sums are
// bit-identical whatever the thread count). Definitions: docs/metrics.md.
#pragma once

#include <array>
#include <cstdint>
#include <string>

#include "engine/episode_record.h"
#include "solvers/mpc_solver.h"

namespace endocp {

struct AggregateMetrics {
  int64_t episodes = 0;
  int64_t collisions = 0;            // episodes with a collision at any time
  int64_t agent_collisions = 0;      // (episode, agent) pairs that collided
  int64_t agent_episodes = 0;        // (episode, agent) pairs
  int64_t successes = 0;             // ego reached its goal without collision
  double ego_nav_time_sum = 0.0;     // over successful episodes [s]
  double ego_deviation_sum = 0.0;    // over all episodes [m]
  double other_deviation_sum = 0.0;  // over all episodes and agents 1..N−1 [m]
  int64_t other_count = 0;
  int64_t rows = 0;                  // stored rows (steps + 1 per episode)
  int64_t solves = 0;
  int64_t solver_failures = 0;       // solves with an unusable status or a non-finite plan
  int64_t predictions = 0;           // (step, predicted agent) predictions made
  int64_t predictor_failures = 0;    // of those, non-finite ones replaced by "stays put"
  double solve_time_s = 0.0;
  std::array<int64_t, kNumEpisodeStatus> status_count{};
  std::array<int64_t, kNumSolveStatus> solve_status_count{};

  void Add(const EpisodeRecord& rec);

  double CollisionRate() const { return Ratio(collisions, episodes); }
  double AgentCollisionRate() const { return Ratio(agent_collisions, agent_episodes); }
  double SuccessRate() const { return Ratio(successes, episodes); }
  double MeanEgoNavTime() const;  // NaN without successes
  double MeanEgoDeviation() const;
  double MeanOtherDeviation() const;

 private:
  static double Ratio(int64_t a, int64_t b) { return b > 0 ? static_cast<double>(a) / b : 0.0; }
};

// The detail of a progress line over `m`: "collision 12.5%  success 80.0%".
std::string ProgressDetail(const AggregateMetrics& m);

}  // namespace endocp
