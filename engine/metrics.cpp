#include "engine/metrics.h"

#include <cmath>
#include <limits>

#include <fmt/format.h>

namespace endocp {

void AggregateMetrics::Add(const EpisodeRecord& rec) {
  const int n = rec.num_agents;
  ++episodes;
  collisions += AnyCollided(rec.collided.data(), n);
  for (int i = 0; i < n; ++i) agent_collisions += rec.collided[i] != 0;
  agent_episodes += n;
  if (rec.success) {
    ++successes;
    ego_nav_time_sum += rec.nav_time[0];
  }
  ego_deviation_sum += rec.deviation[0];
  for (int i = 1; i < n; ++i) other_deviation_sum += rec.deviation[i];
  other_count += n - 1;
  rows += rec.num_rows;
  for (int i = 0; i < n; ++i) {
    solves += rec.solves[i];
    solver_failures += rec.solver_failures[i];
    predictor_failures += rec.predictor_failures[i];
  }
  predictions += static_cast<int64_t>(rec.num_rows - 1) * n;
  if (std::isfinite(rec.solve_time_s)) solve_time_s += rec.solve_time_s;  // NaN when read back from a file
  status_count[static_cast<int>(rec.status)] += 1;
  for (size_t c = 0; c < rec.missed.size(); ++c) {
    ++radius_cells;
    missed_cells += rec.missed[c] != 0;
    mean_radius_sum += rec.mean_radius[c];
    observed_errors += rec.observed_errors[c];
    missed_errors += rec.missed_errors[c];
  }
  for (int t = 0; t < rec.num_rows; ++t)
    for (int i = 0; i < n; ++i)
      solve_status_count[rec.solve_status[static_cast<size_t>(t) * n + i]] += 1;
}

double AggregateMetrics::MeanEgoNavTime() const {
  return successes > 0 ? ego_nav_time_sum / successes
                       : std::numeric_limits<double>::quiet_NaN();
}
double AggregateMetrics::MeanEgoDeviation() const {
  return episodes > 0 ? ego_deviation_sum / episodes : 0.0;
}
double AggregateMetrics::MeanOtherDeviation() const {
  return other_count > 0 ? other_deviation_sum / other_count : 0.0;
}

std::string ProgressDetail(const AggregateMetrics& m) {
  return fmt::format("collision {:.1f}%  success {:.1f}%", 100 * m.CollisionRate(),
                     100 * m.SuccessRate());
}

}  // namespace endocp
