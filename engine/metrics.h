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
  // Over (episode, predicted agent j, step k) cells, from the record's in-memory radii (not
  // in a set file, so zero for episodes read back from one).
  int64_t radius_cells = 0;
  int64_t missed_cells = 0;          // cells whose error exceeded the radius in force
  double mean_radius_sum = 0.0;      // sum of the cells' time-averaged radii [m]
  int64_t observed_errors = 0;       // (episode, j, k, t) errors observed
  int64_t missed_errors = 0;         // of those, above the radius used at t
  std::array<int64_t, kNumEpisodeStatus> status_count{};
  std::array<int64_t, kNumSolveStatus> solve_status_count{};

  void Add(const EpisodeRecord& rec);

  double CollisionRate() const { return Ratio(collisions, episodes); }
  double AgentCollisionRate() const { return Ratio(agent_collisions, agent_episodes); }
  double SuccessRate() const { return Ratio(successes, episodes); }
  double MeanEgoNavTime() const;  // NaN without successes
  double MeanEgoDeviation() const;
  double MeanOtherDeviation() const;
  double MissRate() const { return Ratio(missed_cells, radius_cells); }
  double StepMissRate() const { return Ratio(missed_errors, observed_errors); }
  double MeanRadius() const { return radius_cells > 0 ? mean_radius_sum / radius_cells : 0.0; }

 private:
  static double Ratio(int64_t a, int64_t b) { return b > 0 ? static_cast<double>(a) / b : 0.0; }
};

// The detail of a progress line over `m`: "collision 12.5%  success 80.0%".
std::string ProgressDetail(const AggregateMetrics& m);

}  // namespace endocp
