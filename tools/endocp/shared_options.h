// Option groups that several commands share (the world and MPC of `simulate` and
// `reproduce`, the LSTM training of `train` and `reproduce`), registered from one place so
// the commands cannot drift apart.
#pragma once

#include <cstdint>
#include <string>

#include "engine/episode.h"
#include "predictors/lstm_trainer.h"
#include "solvers/mpc_solver.h"
#include "tools/endocp/config_registry.h"

namespace endocp::cli {

// The agents, their world and their MPC.
struct WorldOptions {
  int agents = 2;
  uint64_t seed = 1;
  std::string solver = "native";
  double diameter = 0.0;  // 0 = 10 m for 2 agents, 15 m otherwise
  double min_separation = 2.0;
  double start_jitter = 0.35;
  double goal_jitter = 0.35;
  double max_time = 30.0;
  double goal_radius = 0.3;
  double collision_distance = 1.0;
  int horizon = 10;
  double safe_distance = 1.0;
  double slack_penalty = 1000.0;
  double speed_max = 2.5;
  double steer_max = 0.6;
  double accel_min = -3.0;
  double accel_max = 2.0;
  int ipopt_max_iter = 100;
  double ipopt_tol = 1e-8;
};
void RegisterWorldOptions(ConfigRegistry& reg, WorldOptions& o);
// Everything but q, others_use_q, ignore_others and set_id (the caller's); not validated.
EpisodeSettings MakeEpisodeSettings(const WorldOptions& o);
SolverSettings MakeSolverSettings(const WorldOptions& o);

// The LSTM and its training. `prefix` is put before every key ("train-" in reproduce).
struct LstmOptions {
  int layers = 2;
  int hidden = 64;
  int history = 0;
  int stride = 1;
  int epochs = 40;
  int batch = 16;
  double lr = 3e-3;
  double lr_decay = 0.93;
  double clip = 1.0;
  double val_fraction = 0.1;
  int patience = 6;
  uint64_t seed = 1;
  int chunks = 8;
};
void RegisterLstmOptions(ConfigRegistry& reg, LstmOptions& o, const std::string& prefix);
// neighbours, horizon and threads are the caller's.
LstmTrainSettings MakeLstmTrainSettings(const LstmOptions& o);

}  // namespace endocp::cli
