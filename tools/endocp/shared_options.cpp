#include "tools/endocp/shared_options.h"

#include <cmath>

#include "predictors/lstm_model.h"
#include "solvers/mpc_problem.h"
#include "tools/endocp/validators.h"

namespace endocp::cli {

void RegisterWorldOptions(ConfigRegistry& reg, WorldOptions& o) {
  reg.Add("agents", o.agents, "Number of agents N (2..8); agent 0 is the ego")
      ->check(Between(2, kMaxAgents));
  reg.Add("seed", o.seed, "Run seed; episode e of a set is seeded from (seed, set id, e)");
  reg.Add("solver", o.solver, "MPC backend: native (structured interior point, thread-safe) or "
          "ipopt (the reference; serialised across threads, see README)")
      ->check(CLI::IsMember({"native", "ipopt"}));
  reg.Add("diameter", o.diameter, "Start/goal circle diameter [m]; 0 = 10 for 2 agents, 15 "
          "for more")->check(NonNegative());
  reg.Add("min-separation", o.min_separation, "Minimum distance between starts and between "
          "goals [m]")->check(NonNegative());
  reg.Add("start-jitter", o.start_jitter, "Max angular displacement of a start [rad]")
      ->check(Between(0.0, M_PI));
  reg.Add("goal-jitter", o.goal_jitter, "Max angular displacement of a goal from the "
          "opposite point [rad]")->check(Between(0.0, M_PI));
  reg.Add("max-time", o.max_time, "Episode time limit [s]")->check(Positive());
  reg.Add("goal-radius", o.goal_radius, "Goal region radius [m]")->check(Positive());
  reg.Add("collision-distance", o.collision_distance,
          "Centre distance below which two agents collide [m]")->check(NonNegative());
  reg.Add("horizon", o.horizon, "MPC and prediction horizon H [steps]")
      ->check(Between(1, kMaxHorizon));
  reg.Add("safe-distance", o.safe_distance, "d_safe in the collision constraint [m]")
      ->check(NonNegative());
  reg.Add("slack-penalty", o.slack_penalty, "L1 penalty rho on collision slacks [cost/m^2]")
      ->check(Positive());
  reg.Add("speed-max", o.speed_max, "Speed bound v_max [m/s]")->check(Positive());
  reg.Add("steer-max", o.steer_max, "Steering bound |phi| [rad]")->check(Between(0.01, 1.4));
  reg.Add("accel-min", o.accel_min, "Acceleration lower bound [m/s^2] (< 0)");
  reg.Add("accel-max", o.accel_max, "Acceleration upper bound [m/s^2] (> 0)")
      ->check(Positive());
  reg.Add("ipopt-max-iter", o.ipopt_max_iter, "Ipopt iteration cap per solve")
      ->check(Positive());
  reg.Add("ipopt-tol", o.ipopt_tol, "Ipopt convergence tolerance")->check(Positive());
}

EpisodeSettings MakeEpisodeSettings(const WorldOptions& o) {
  EpisodeSettings es;
  es.scenario.num_agents = o.agents;
  es.scenario.circle_diameter = o.diameter > 0 ? o.diameter : (o.agents == 2 ? 10.0 : 15.0);
  es.scenario.min_separation = o.min_separation;
  es.scenario.start_jitter = o.start_jitter;
  es.scenario.goal_jitter = o.goal_jitter;
  es.mpc.horizon = o.horizon;
  es.mpc.safe_distance = o.safe_distance;
  es.mpc.slack_penalty = o.slack_penalty;
  es.mpc.speed_max = o.speed_max;
  es.mpc.steer_max = o.steer_max;
  es.mpc.accel_min = o.accel_min;
  es.mpc.accel_max = o.accel_max;
  es.max_time = o.max_time;
  es.goal_radius = o.goal_radius;
  es.collision_distance = o.collision_distance;
  es.seed = o.seed;
  es.q.assign(static_cast<size_t>(o.agents) * o.horizon, 0.0);
  return es;
}

SolverSettings MakeSolverSettings(const WorldOptions& o) {
  SolverSettings solver;
  solver.kind = ParseSolverKind(o.solver);
  solver.ipopt.max_iterations = o.ipopt_max_iter;
  solver.ipopt.tolerance = o.ipopt_tol;
  return solver;
}

void RegisterLstmOptions(ConfigRegistry& reg, LstmOptions& o, const std::string& p) {
  reg.Add(p + "layers", o.layers, "Stacked LSTM layers")->check(Between(1, kLstmMaxLayers));
  reg.Add(p + "hidden", o.hidden, "Hidden units per layer")->check(Between(1, kLstmMaxHidden));
  reg.Add(p + "history", o.history, "TBPTT segment length [steps]; 0 = back to the episode start")
      ->check(NonNegative());
  reg.Add(p + "stride", o.stride, "Train on prediction times every S steps")
      ->check(Positive());
  reg.Add(p + "epochs", o.epochs, "Maximum epochs")->check(NonNegative());
  reg.Add(p + "batch", o.batch, "Mini-batch size [agent-episodes]")->check(Positive());
  reg.Add(p + "lr", o.lr, "Adam learning rate of the first epoch")->check(Positive());
  reg.Add(p + "lr-decay", o.lr_decay, "Learning-rate multiplier applied after every epoch")
      ->check(Between(1e-6, 1.0));
  reg.Add(p + "clip", o.clip, "Gradient-norm clipping threshold; 0 = off")
      ->check(NonNegative());
  reg.Add(p + "val-fraction", o.val_fraction, "Share of episodes held out for early stopping")
      ->check(Between(0.0, 0.95));
  reg.Add(p + "patience", o.patience, "Stop after this many epochs without validation improvement")
      ->check(Positive());
  reg.Add(p + "seed", o.seed, "Seed of the initialisation, the split and the shuffling");
  reg.Add(p + "gradient-chunks", o.chunks, "Fixed partition of each batch for the parallel "
          "gradient (changing it changes the rounding)")->check(Between(1, 1024));
}

LstmTrainSettings MakeLstmTrainSettings(const LstmOptions& o) {
  LstmTrainSettings s;
  s.model.num_layers = o.layers;
  s.model.hidden = o.hidden;
  s.history = o.history;
  s.window_stride = o.stride;
  s.epochs = o.epochs;
  s.batch_size = o.batch;
  s.learning_rate = o.lr;
  s.learning_rate_decay = o.lr_decay;
  s.clip_norm = o.clip;
  s.validation_fraction = o.val_fraction;
  s.patience = o.patience;
  s.seed = o.seed;
  s.gradient_chunks = o.chunks;
  return s;
}

}  // namespace endocp::cli
