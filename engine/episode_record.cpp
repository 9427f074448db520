#include "engine/episode_record.h"

#include <algorithm>
#include <limits>

namespace endocp {

const char* ToString(EpisodeStatus s) {
  switch (s) {
    case EpisodeStatus::kAllAtGoal: return "all_at_goal";
    case EpisodeStatus::kCollision: return "collision";
    case EpisodeStatus::kTimeout: return "timeout";
    case EpisodeStatus::kNonFiniteState: return "non_finite_state";
  }
  return "unknown";
}

void EpisodeRecord::Allocate(int n_agents, int h, int rows) {
  num_agents = n_agents;
  horizon = h;
  max_rows = rows;
  const size_t r = static_cast<size_t>(rows), n = static_cast<size_t>(n_agents);
  state.assign(r * n * 4, 0.0);
  control.assign(r * n * 2, 0.0);
  prediction.assign(r * n * static_cast<size_t>(h) * 2, 0.0);
  solve_status.assign(r * n, 0);
  solve_iterations.assign(r * n, 0);
  slack.assign(r * n, 0.0);
  radius.assign(r * n * static_cast<size_t>(h), 0.0);
  start.assign(n * 2, 0.0);
  goal.assign(n * 2, 0.0);
  collided.assign(n, 0);
  reached_goal.assign(n, 0);
  nav_time.assign(n, 0.0);
  deviation.assign(n, 0.0);
  solver_failures.assign(n, 0);
  predictor_failures.assign(n, 0);
  solves.assign(n, 0);
  scores.assign(n * static_cast<size_t>(h), 0.0);
  missed.assign(n * static_cast<size_t>(h), 0);
  observed_errors.assign(n * static_cast<size_t>(h), 0);
  missed_errors.assign(n * static_cast<size_t>(h), 0);
  mean_radius.assign(n * static_cast<size_t>(h), 0.0);
  Clear();
}

void EpisodeRecord::Clear() {
  episode_index = -1;
  num_rows = 0;
  status = EpisodeStatus::kTimeout;
  success = 0;
  std::fill(collided.begin(), collided.end(), 0);
  std::fill(reached_goal.begin(), reached_goal.end(), 0);
  std::fill(nav_time.begin(), nav_time.end(), std::numeric_limits<double>::quiet_NaN());
  std::fill(deviation.begin(), deviation.end(), 0.0);
  std::fill(solver_failures.begin(), solver_failures.end(), 0);
  std::fill(predictor_failures.begin(), predictor_failures.end(), 0);
  std::fill(solves.begin(), solves.end(), 0);
  std::fill(scores.begin(), scores.end(), 0.0);
  std::fill(missed.begin(), missed.end(), 0);
  std::fill(observed_errors.begin(), observed_errors.end(), 0);
  std::fill(missed_errors.begin(), missed_errors.end(), 0);
  std::fill(mean_radius.begin(), mean_radius.end(), 0.0);
  min_distance = std::numeric_limits<double>::infinity();
  solve_time_s = 0.0;
}

}  // namespace endocp
