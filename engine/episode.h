// One closed-loop episode: N bicycle agents, each running its own MPC against the shared
// predictions of the others, simulated until all reach their goals, two collide, or time
// runs out. A worker owns everything an episode needs and is built once per thread.
#pragma once

#include <cstdint>
#include <memory>
#include <vector>

#include "common/bounds.h"
#include "calibration/adaptive_conformal.h"
#include "engine/episode_record.h"
#include "engine/fault_injection.h"
#include "engine/scenario.h"
#include "predictors/predictor.h"
#include "solvers/mpc_problem.h"
#include "solvers/mpc_solver.h"

namespace endocp {

// What a collision does to its episode (docs/reproduction.md, "The open readings as switches").
enum class OnCollision {
  kStop,      // the episode ends at its first collision (status `collision`)
  kContinue,  // it runs on through contact to its normal end; `collided` keeps the contact
};
const char* ToString(OnCollision c);  // "stop" | "continue"

struct EpisodeSettings {
  ScenarioSettings scenario;          // starts and goals
  MpcSettings mpc;                    // cost, bounds, horizon H, d_safe
  double max_time = 30.0;             // episode time limit [s]
  double goal_radius = 0.3;           // an agent is at its goal within this distance [m]
  double collision_distance = 1.0;    // centres closer than this collide [m] (= d_safe)
  OnCollision on_collision = OnCollision::kStop;  // end the episode at a collision or run on
  bool others_use_q = false;          // agents 1..N−1 plan with q (true) or with q = 0
  bool ignore_others = false;         // no collision constraints at all (ISCP iteration 0)
  // (N, H) radius q_{j,k} per predicted agent j [m]; empty (the default) = 0 everywhere, no
  // tightening, whatever N and H are.
  std::vector<double> q;
  AciSettings aci;                    // enabled: the radii are ACI's online ones, q is unused
  uint64_t seed = 1;                  // run seed
  uint64_t set_id = 0;                // episode-set id (part of every episode's seed)
  FaultSettings faults;               // injected solve/prediction faults (tests); none by default

  // Ranges of the fields above that the command line sets (Validate checks them).
  static constexpr Bounds kMaxTimeBounds = Bounds::Above(0);
  static constexpr Bounds kGoalRadiusBounds = Bounds::Above(0);
  static constexpr Bounds kCollisionDistanceBounds = Bounds::AtLeast(0);

  int num_agents() const { return scenario.num_agents; }
  int horizon() const { return mpc.horizon; }
  // q as (N, H): q itself, or N × H zeros when it is empty.
  std::vector<double> Radii() const {
    return q.empty() ? std::vector<double>(static_cast<size_t>(num_agents()) * horizon(), 0.0) : q;
  }
  int max_steps() const;              // ⌊max_time / Δ⌋ decisions per episode
  // Whether agent i tightens its constraints with q.
  bool UsesCp(int i) const { return i == 0 || others_use_q; }
  void Validate() const;              // throws std::invalid_argument
};

class EpisodeWorker {
 public:
  EpisodeWorker(const EpisodeSettings& settings, const SolverSettings& solver,
                const PredictorSettings& predictor);
  // Takes ready-made components (tests inject fakes through this).
  EpisodeWorker(const EpisodeSettings& settings, std::unique_ptr<MpcSolver> solver,
                std::unique_ptr<TrajectoryPredictor> predictor);
  // Runs episode `episode_index` into `record` (allocated for this settings' N, H and
  // max_steps + 1 rows). Never throws for numerical reasons: failures become statuses.
  void Run(int64_t episode_index, EpisodeRecord& record);

  // Allocates a record able to hold any episode of these settings.
  static void AllocateRecord(const EpisodeSettings& settings, EpisodeRecord& record);

 private:
  void Decide(int t, EpisodeRecord& rec);
  // Whether fault `kind` hits agent i at step t of the running episode.
  bool Fault(int t, int i, FaultKind kind) const {
    return FaultHits(settings_.faults, settings_.set_id, episode_index_, t, i, kind);
  }
  void FinishMetrics(EpisodeRecord& rec) const;
  // The radii of row t into rec.RadiusRow(t): q, or ACI's after observing the errors at t.
  void Radii(int t, EpisodeRecord& rec);

  const EpisodeSettings settings_;  // a copy, its q sized (N, H) (EpisodeSettings::Radii)
  MpcProblem problem_;
  std::unique_ptr<MpcSolver> solver_;
  std::unique_ptr<TrajectoryPredictor> predictor_;

  State state_[kMaxAgents];
  State goal_state_[kMaxAgents];
  MpcPlan plan_[kMaxAgents];
  MpcPlan fallback_;                       // copy of the warm start, applied on failure
  MpcParameters params_;
  PredictedTrack prediction_[kMaxAgents];  // shared Ŷ of agent j at this step
  JointState joint_;
  AdaptiveConformal aci_;                  // (N, H) cells; used when settings_.aci.enabled
  int64_t episode_index_ = -1;             // the episode Run is running
};

}  // namespace endocp
