#include "tools/endocp/shared_options.h"

#include <cstdlib>

#include <fmt/format.h>

#include "tools/endocp/commands.h"

namespace endocp::cli {

void RegisterWorldOptions(ConfigRegistry& reg, EpisodeSettings& episode, SolverSettings& solver) {
  using Scenario = ScenarioSettings;
  ScenarioSettings& scenario = episode.scenario;
  MpcSettings& mpc = episode.mpc;
  reg.Add("agents", scenario.num_agents, Scenario::kNumAgentsBounds,
          "Number of agents N (2..8); agent 0 is the ego");
  reg.Add("seed", episode.seed, "Run seed; episode e of a set is seeded from (seed, set id, e)");
  reg.AddChoice("solver", solver.kind, {SolverKind::kNative, SolverKind::kIpopt},
                "MPC backend: native (structured interior point, thread-safe) or ipopt (the "
                "reference; serialised across threads, see README)");
  reg.Add("diameter", scenario.circle_diameter, Scenario::kCircleDiameterBounds,
          "Start/goal circle diameter [m]; 0 = 10 for 2 agents, 15 for more");
  reg.Add("min-separation", scenario.min_separation, Scenario::kMinSeparationBounds,
          "Minimum distance between starts and between goals [m]");
  reg.Add("start-jitter", scenario.start_jitter, Scenario::kJitterBounds,
          "Max angular displacement of a start [rad]");
  reg.Add("goal-jitter", scenario.goal_jitter, Scenario::kJitterBounds,
          "Max angular displacement of a goal from the opposite point [rad]");
  reg.Add("max-time", episode.max_time, EpisodeSettings::kMaxTimeBounds,
          "Episode time limit [s]");
  reg.Add("goal-radius", episode.goal_radius, EpisodeSettings::kGoalRadiusBounds,
          "Goal region radius [m]");
  reg.Add("collision-distance", episode.collision_distance,
          EpisodeSettings::kCollisionDistanceBounds,
          "Centre distance below which two agents collide [m]. The paper names no collision "
          "distance apart from the safe distance of its constraint; the default reads them as "
          "one (= --safe-distance's default, 1 m)");
  reg.AddChoice("on-collision", episode.on_collision, {OnCollision::kStop, OnCollision::kContinue},
                "stop: an episode ends at its first collision (status collision; the default, "
                "as before this option existed); continue: it runs on through contact to its "
                "normal end (all_at_goal or timeout), its rows after the contact are stored and "
                "scored, and 'collided' records the contact. The paper counts collisions 'at "
                "any time' over 'the entire trajectory' and does not say which it did");
  reg.Add("horizon", mpc.horizon, MpcSettings::kHorizonBounds,
          "MPC and prediction horizon H [steps]");
  reg.Add("safe-distance", mpc.safe_distance, MpcSettings::kSafeDistanceBounds,
          "d_safe in the collision constraint [m]");
  reg.Add("slack-penalty", mpc.slack_penalty, MpcSettings::kSlackPenaltyBounds,
          "L1 penalty rho on collision slacks [cost/m^2]");
  reg.Add("speed-max", mpc.speed_max, MpcSettings::kSpeedMaxBounds, "Speed bound v_max [m/s]");
  reg.Add("steer-max", mpc.steer_max, MpcSettings::kSteerMaxBounds, "Steering bound |phi| [rad]");
  reg.Add("accel-min", mpc.accel_min, MpcSettings::kAccelMinBounds,
          "Acceleration lower bound [m/s^2] (< 0)");
  reg.Add("accel-max", mpc.accel_max, MpcSettings::kAccelMaxBounds,
          "Acceleration upper bound [m/s^2] (> 0)");
  reg.Add("ipopt-max-iter", solver.ipopt.max_iterations, IpoptSettings::kMaxIterationsBounds,
          "Ipopt iteration cap per solve");
  reg.Add("ipopt-tol", solver.ipopt.tolerance, IpoptSettings::kToleranceBounds,
          "Ipopt convergence tolerance");
}

void RegisterLstmOptions(ConfigRegistry& reg, LstmTrainSettings& train, const std::string& p) {
  using Train = LstmTrainSettings;
  reg.Add(p + "layers", train.model.num_layers, LstmConfig::kNumLayersBounds,
          "Stacked LSTM layers");
  reg.Add(p + "hidden", train.model.hidden, LstmConfig::kHiddenBounds, "Hidden units per layer");
  reg.Add(p + "history", train.history, Train::kHistoryBounds,
          "TBPTT segment length [steps]; 0 = back to the episode start");
  reg.Add(p + "stride", train.window_stride, Train::kWindowStrideBounds,
          "Train on prediction times every S steps");
  reg.Add(p + "epochs", train.epochs, Train::kEpochsBounds, "Maximum epochs");
  reg.Add(p + "batch", train.batch_size, Train::kBatchSizeBounds,
          "Mini-batch size [agent-episodes]; a batch holds at most the training split's "
          "agent-episodes, which bounds its memory");
  reg.Add(p + "lr", train.learning_rate, Train::kLearningRateBounds,
          "Adam learning rate of the first epoch");
  reg.Add(p + "lr-decay", train.learning_rate_decay, Train::kLearningRateDecayBounds,
          "Learning-rate multiplier applied after every epoch");
  reg.Add(p + "clip", train.clip_norm, Train::kClipNormBounds,
          "Gradient-norm clipping threshold; 0 = off");
  reg.Add(p + "val-fraction", train.validation_fraction, Train::kValidationFractionBounds,
          "Share of episodes held out for early stopping");
  reg.Add(p + "patience", train.patience, Train::kPatienceBounds,
          "Stop after this many epochs without validation improvement");
  reg.Add(p + "seed", train.seed, "Seed of the initialisation, the split and the shuffling");
  reg.Add(p + "gradient-chunks", train.gradient_chunks, Train::kGradientChunksBounds,
          "Fixed partition of each batch for the parallel gradient (changing it changes the "
          "rounding)");
}

void RegisterRankOption(ConfigRegistry& reg, RankRule& rank) {
  reg.AddChoice("rank", rank, {RankRule::kPac, RankRule::kMarginal},
                "Order statistic of q_hat: pac = the dataset-conditional rank p = K + 1 - v, v the "
                "largest integer with Beta^-1_{K+1-v,v}(delta) >= 1 - eps (coverage >= 1 - eps "
                "with probability >= 1 - delta over the calibration set; the default); marginal "
                "= p = ceil((K+1)(1-eps)), the paper's q_hat equation and Algorithm 1 line 1 "
                "(coverage >= 1 - eps on average; delta unused). p > K gives q = inf");
}

void RegisterChecksumOption(ConfigRegistry& reg, bool& no_checksum) {
  reg.AddFlag("no-checksum", no_checksum,
              "Store no Fletcher-32 checksums (default: every dataset has one, every read "
              "checks it, and a damaged file fails with 'checksum mismatch' instead of giving "
              "wrong numbers; 'endocp verify' checks a whole file)");
}

void ParseEpisodeRange(const std::string& text, const char* option, int64_t& begin, int64_t& end) {
  begin = 0;
  end = -1;
  if (text.empty()) return;
  const size_t colon = text.find(':');
  auto number = [&](const std::string& s) {
    char* stop = nullptr;
    const long long v = std::strtoll(s.c_str(), &stop, 10);
    if (s.empty() || *stop != '\0' || v < 0)
      throw UsageError(fmt::format("{} '{}': expected A:B with episode numbers >= 0", option, text));
    return static_cast<int64_t>(v);
  };
  if (colon == std::string::npos)
    throw UsageError(fmt::format("{} '{}': expected A:B (or A: for 'to the end')", option, text));
  begin = number(text.substr(0, colon));
  if (colon + 1 < text.size()) end = number(text.substr(colon + 1));
  if (end >= 0 && end <= begin)
    throw UsageError(fmt::format("{} '{}': the range is empty", option, text));
}

}  // namespace endocp::cli
