// One episode's trajectory and metrics, as produced by a worker and consumed by the
// writer. Buffers are sized once (Allocate) to the longest possible episode and reused,
// so running an episode allocates nothing.
#pragma once

#include <cstddef>
#include <cstdint>
#include <vector>

namespace endocp {

inline constexpr int kMaxAgents = 8;
// The most decisions an episode may take (max_time / Δ); an episode has at most one row more.
inline constexpr int kMaxEpisodeSteps = 100000;

// Why an episode ended. Stored per episode as an HDF5 enum named "status".
enum class EpisodeStatus : int8_t {
  kAllAtGoal = 0,       // every agent inside its goal region at the same step
  kCollision = 1,       // two agents closer than the collision distance
  kTimeout = 2,         // max_time reached
  kNonFiniteState = 3,  // a state became NaN/Inf; the episode was stopped
};
inline constexpr int kNumEpisodeStatus = 4;
const char* ToString(EpisodeStatus s);

// Whether any of the n agents of `collided` (N) took part in a collision: the episode's
// "collision at any time" (its status says so too only when collisions end episodes).
inline bool AnyCollided(const int8_t* collided, int n) {
  for (int i = 0; i < n; ++i)
    if (collided[i] != 0) return true;
  return false;
}

struct EpisodeRecord {
  int64_t episode_index = -1;
  int num_agents = 0;  // N
  int horizon = 0;     // H
  int max_rows = 0;    // capacity in rows (max_steps + 1)
  int num_rows = 0;    // rows in use: steps taken + 1 (the initial state is row 0)

  // Per-step rows; row t is time t·Δ. Rows where no decision was taken (the final row)
  // hold NaN controls/predictions and kNotSolved statuses.
  std::vector<double> state;             // (rows, N, 4): x, y, θ, v
  std::vector<double> control;           // (rows, N, 2): φ, a applied from row t to t+1
  std::vector<double> prediction;        // (rows, N, H, 2): Ŷ_{t+k|t, j}, k = 1..H
  std::vector<int8_t> solve_status;      // (rows, N): SolveStatus of agent i's MPC
  std::vector<int16_t> solve_iterations; // (rows, N)
  std::vector<double> slack;             // (rows, N): max planned margin shortfall [m]
  // (rows, N, H): radius q_{t,j,k} the CP-using agents applied around Ŷ_{t+k|t,j} at row t
  // (the fixed q, or ACI's online radius); NaN in the final row. In memory only, not stored.
  std::vector<double> radius;

  // Scenario.
  std::vector<double> start;  // (N, 2)
  std::vector<double> goal;   // (N, 2)

  // Per-episode metrics (see docs/metrics.md).
  EpisodeStatus status = EpisodeStatus::kTimeout;
  int8_t success = 0;                   // ego reached goal, no collision
  std::vector<int8_t> collided;         // (N): agent took part in a collision
  std::vector<int8_t> reached_goal;     // (N): agent entered its goal region
  std::vector<double> nav_time;         // (N): first time inside goal region [s], NaN if never
  std::vector<double> deviation;        // (N): mean distance to start→goal segment [m]
  std::vector<int32_t> solver_failures; // (N): solves whose status was not usable
  std::vector<int32_t> predictor_failures; // (N): steps whose prediction of agent j was not finite
  std::vector<int32_t> solves;          // (N): MPC solves attempted
  std::vector<double> scores;           // (N, H): U_{j,k} = max_t ‖Y_{t+k,j} − Ŷ_{t+k|t,j}‖ [m]
  // (N, H): 1 if some ‖Y_{t+k,j} − Ŷ_{t+k|t,j}‖ exceeded radius q_{t,j,k} + 1 nm; with a
  // fixed q this is U_{j,k} > q_{j,k}. In memory only.
  std::vector<int8_t> missed;
  std::vector<int32_t> observed_errors;  // (N, H): rows t whose k-step error came to be seen
  std::vector<int32_t> missed_errors;    // (N, H): of those, errors above q_{t,j,k} + 1 nm
  std::vector<double> mean_radius;      // (N, H): q_{t,j,k} averaged over the decision rows [m]
  double min_distance = 0.0;            // smallest centre distance between any two agents [m]
  double solve_time_s = 0.0;            // total MPC solve wall time in the episode [s]

  void Allocate(int n_agents, int h, int rows);
  void Clear();  // resets metrics, keeps capacity

  double* StateRow(int t) { return state.data() + static_cast<size_t>(t) * num_agents * 4; }
  double* ControlRow(int t) { return control.data() + static_cast<size_t>(t) * num_agents * 2; }
  double* PredictionRow(int t) {
    return prediction.data() + static_cast<size_t>(t) * num_agents * horizon * 2;
  }
  const double* StateRow(int t) const {
    return state.data() + static_cast<size_t>(t) * num_agents * 4;
  }
  double* RadiusRow(int t) { return radius.data() + static_cast<size_t>(t) * num_agents * horizon; }
  const double* PredictionRow(int t) const {
    return prediction.data() + static_cast<size_t>(t) * num_agents * horizon * 2;
  }
};

}  // namespace endocp
