// Option groups that several commands share (the world and MPC of `simulate` and
// `reproduce`, the LSTM training of `train` and `reproduce`), registered from one place so
// the commands cannot drift apart. The options bind to the library's settings structs:
// their defaults and ranges are the structs'.
#pragma once

#include <string>

#include "calibration/conformal.h"
#include "engine/episode.h"
#include "predictors/lstm_trainer.h"
#include "solvers/mpc_solver.h"
#include "tools/endocp/config_registry.h"

namespace endocp::cli {

// The agents, their world and their MPC: every field of `episode` but q, others_use_q,
// ignore_others, set_id and faults (the caller's), and the solver.
void RegisterWorldOptions(ConfigRegistry& reg, EpisodeSettings& episode, SolverSettings& solver);

// The LSTM and its training. `prefix` is put before every key ("train-" in reproduce).
// model.neighbours, horizon and threads are the caller's.
void RegisterLstmOptions(ConfigRegistry& reg, LstmTrainSettings& train, const std::string& prefix);

// --rank, the order statistic of every calibration (`calibrate` and `reproduce`).
void RegisterRankOption(ConfigRegistry& reg, RankRule& rank);

// --no-checksum, bound to `no_checksum`; the caller sets its H5Settings.checksum (or the
// model writer's) to its negation. A provenance key, so a resume must repeat it.
void RegisterChecksumOption(ConfigRegistry& reg, bool& no_checksum);

}  // namespace endocp::cli
