// The paper's experimental protocol end to end (Results section): data collection,
// predictor training, conformal calibration and the four methods NCP, BCP, ICP and ISCP,
// each evaluated on the same fresh test scenarios, everything written to one run file;
// beyond the paper, the online baseline ACI on the same test scenarios.
// Every choice the paper leaves open is listed in docs/protocol.md.
#pragma once

#include <atomic>
#include <cstdint>
#include <functional>
#include <memory>
#include <string>
#include <vector>

#include "calibration/adaptive_conformal.h"
#include "calibration/conformal.h"
#include "common/bounds.h"
#include "common/collective.h"
#include "engine/calibration_reduce.h"
#include "engine/episode.h"
#include "engine/episode_sets.h"
#include "engine/h5_output.h"
#include "predictors/lstm_trainer.h"

namespace endocp {

class RunJournal;

// The protocol's predictor training: smaller and shorter than LstmTrainSettings' defaults
// (those of `endocp train`), so that the six trainings of a 2-agent run take about three
// minutes (docs/protocol.md).
inline LstmTrainSettings ProtocolTrainSettings() {
  LstmTrainSettings s;
  s.model.hidden = 32;
  s.epochs = 12;
  s.patience = 4;
  s.learning_rate = 5e-3;
  s.learning_rate_decay = 0.85;
  return s;
}

// The method name of the online baseline (docs/reproduction.md, "An online baseline: ACI").
inline constexpr char kAciMethod[] = "aci";

// The aci method's online radii (docs/reproduction.md, "An online baseline: ACI"): the
// smaller cap keeps a cell that has seen nothing, or whose α fell to 0, from blocking the
// ego for the whole episode; ε is the protocol's, `enabled` is set per set.
inline AciSettings ProtocolAciSettings() {
  AciSettings s;
  s.learning_rate = 0.05;
  s.window = 30;
  s.radius_cap = 2.0;
  return s;
}

// The policy behind ISCP's r = 1 calibration set (docs/reproduction.md, "The open readings
// as switches"): Algorithm 1 collects D_cal^(1) with π(q⁽⁰⁾), and ISCP's q⁽⁰⁾ policy is
// the one that ignores the others.
enum class IscpFirstCalibration {
  kIgnore,       // the agents ignore each other, as in iteration 0's data
  kInteractive,  // π(0): the agents avoid each other's predictions with q = 0
};
const char* ToString(IscpFirstCalibration c);  // "ignore" | "interactive"

struct ProtocolSettings {
  EpisodeSettings episode;      // world, MPC, seed, others_use_q; q and ignore_others are per set
  SolverSettings solver;
  // Every predictor training (BCP and each ISCP iteration); horizon = episode's H.
  LstmTrainSettings train = ProtocolTrainSettings();
  ConformalSettings conformal;  // ε, δ and the rank rule
  ScoreMode score_mode = ScoreMode::kPerAgent;
  int64_t tune_episodes = 1000;   // |D_tune^BCP|
  int64_t cal_episodes = 1000;    // |D_cal^BCP|
  int64_t iteration_cal = 250;    // K, calibration episodes per ICP/ISCP iteration
  int64_t iteration_tune = 250;   // K_tune, training episodes added per ISCP iteration
  int64_t test_episodes = 200;    // test episodes per evaluation
  double gamma_icp = 0.8;         // smoothing γ of ICP
  double gamma_iscp = 0.9;        // smoothing γ of ISCP
  double phi = 0.1;               // stopping threshold φ on Δq
  StopRule stop_rule = StopRule::kQHat;  // which change Δq is: q̂⁽ʳ⁾ − q⁽ʳ⁻¹⁾ or q⁽ʳ⁾ − q⁽ʳ⁻¹⁾
  IscpFirstCalibration iscp_first_calibration = IscpFirstCalibration::kIgnore;  // ISCP's D_cal^(1)
  int max_iterations = 8;         // iteration cap per iterative method (rows 1..cap)
  int extra_iterations = 0;       // iterations run past the stop (the paper's γ study)
  int min_iterations = 0;         // rows 1..min run whatever Δq says (a fixed-length study)
  // The paper's γ study: ICP once more for each γ here, as method "icp_gamma_<γ>" (GammaStudyName),
  // with the BCP predictor and row 0 of ICP; empty = no study.
  std::vector<double> gamma_study;
  double radius_cap = kDefaultRadiusCap;  // deployed radii are clipped here when q̂ = ∞ [m]
  bool run_ncp = true, run_bcp = true, run_icp = true, run_iscp = true;
  bool run_aci = true;            // the online baseline on the test scenarios (beyond the paper)
  // The aci method's η, window and cap; its ε is conformal.epsilon, `enabled` is per set.
  AciSettings aci = ProtocolAciSettings();
  int threads = 0;                // 0 = all cores; results do not depend on it
  H5Settings storage;             // chunking, compression and checksums of every dataset

  // Ranges of the fields above that the command line sets (Validate checks them).
  static constexpr Bounds kEpisodeCountBounds = Bounds::Above(0);  // of the five *_episodes, K
  static constexpr Bounds kGammaBounds = Bounds::OpenClosed(0, 1);  // γ = 0 would never update q
  static constexpr Bounds kPhiBounds = Bounds::AtLeast(0);
  static constexpr Bounds kMaxIterationsBounds = Bounds::Closed(1, 100);
  static constexpr Bounds kExtraIterationsBounds = Bounds::Closed(0, 100);
  static constexpr Bounds kMinIterationsBounds = Bounds::Closed(0, 100);
  static constexpr Bounds kRadiusCapBounds = Bounds::Above(0);
  static constexpr Bounds kThreadsBounds = Bounds::AtLeast(0);

  void Validate() const;          // throws std::invalid_argument naming the field
};

// The method name of the γ study's run with smoothing `gamma`: "icp_gamma_0.2".
std::string GammaStudyName(double gamma);

// Metrics of one test set (docs/protocol.md, "Metrics"). Percentages are in %.
struct EvaluationMetrics {
  int64_t episodes = 0;
  double collision = 0;          // in the paper's unit: episodes (N = 2) or (episode, agent) pairs
  double collision_episode = 0;  // episodes with a collision
  double success = 0;            // ego at goal without collision
  double nav_time = 0;           // mean over successful episodes and CP-using agents [s]; NaN if none
  double ego_deviation = 0;      // [m]
  double other_deviation = 0;    // [m]
  // Over (episode, calibrated agent, step) with U > q + 1 nm, or for a set of ACI radii its
  // stored aci_missed; NaN when q = 0.
  double misdetection = 0;
  std::vector<double> misdetection_step;  // (H) per step k = 1..H
  std::vector<int64_t> status_count;      // (kNumEpisodeStatus)
};

// One deployed policy π(q⁽ʳ⁾) of a method and how q⁽ʳ⁾ came about.
struct IterationResult {
  int iteration = 0;
  std::vector<double> q;        // (N, H) deployed radii
  std::vector<double> q_hat;    // (N, H) CP estimate behind q (NaN at row 0)
  double delta_q = 0;           // ‖q̂⁽ʳ⁾ − q⁽ʳ⁻¹⁾‖ (max over calibrated agents); NaN at row 0
  std::vector<double> w1;       // (N, H) W₁ between this and the previous calibration scores
  double w1_norm = 0;           // max_j ‖w1_j‖₂; NaN when there is no previous set
  double contraction = 0;       // Δq⁽ʳ⁾ / Δq⁽ʳ⁻¹⁾; NaN for r < 2
  ConformalRankChoice rank;     // K, v, p, ε′ (zeros at row 0)
  std::string test_set;         // run-file group of the test episodes
  EvaluationMetrics metrics;
};

struct MethodResult {
  std::string name;             // "ncp", "bcp", "icp", "iscp", "aci"
  double gamma = 1.0;
  std::vector<IterationResult> rows;  // r = 0..R
  int stop_iteration = -1;      // first r at which the stop rule in force holds; −1 if never
  int final_iteration = 0;      // the row reported in the comparison table
  // Where each stop rule holds first among the rows run (−1 if it never does): one is
  // stop_iteration, the other where the other reading would have stopped.
  int stop_iteration_qhat = -1;  // ‖q̂⁽ʳ⁾ − q⁽ʳ⁻¹⁾‖ ≤ φ (Algorithm 1)
  int stop_iteration_q = -1;     // ‖q⁽ʳ⁾ − q⁽ʳ⁻¹⁾‖ ≤ φ
};

struct ProtocolResult {
  int num_agents = 0, horizon = 0;
  std::vector<int> calibrated_agents;  // agents whose predictions some CP-using agent relies on
  std::vector<MethodResult> methods;   // in the order ncp, bcp, icp, the γ study, iscp, aci (those run)
  bool cancelled = false;
  double wall_time_s = 0;
  int64_t episodes_simulated = 0;  // by this invocation (resumed units are read back)
  int64_t units_resumed = 0;       // journal units read back instead of recomputed
  double training_time_s = 0;
};

// What a long run reports while it works; every member may be empty.
struct ProtocolObserver {
  // A unit of work starts: an episode set ("icp/iter_2/test", 200 episodes) or a training.
  std::function<void(const std::string& stage, int64_t total)> begin;
  std::function<void(int64_t done, int64_t total, const std::string& detail)> progress;
  std::function<void()> end;
  std::function<void(const std::string& line)> log;  // one finished result, human-readable
};

// Runs the protocol. Every episode set and every trained predictor is a unit of `journal`,
// committed to its own file as soon as it is complete; units already in the journal (a
// resumed run) are read back instead of recomputed, which gives the same result because
// every unit is deterministic. Once all is done, the run file is assembled into `output`
// from the units, in the protocol's order (groups /sets, /predictors, /methods;
// docs/file_format.md); the caller writes provenance and commits. On cancel the result has
// cancelled = true, `output` holds nothing and must not be committed, and the journal keeps
// the completed units. Throws std::invalid_argument for bad settings, std::runtime_error
// for I/O failures.
// With `processes` (several MPI ranks, each calling RunProtocol alike with its view of the
// journal), every episode set is simulated in blocks, one per rank, and every training is
// data-parallel over the ranks (LstmTrainer); rank 0 joins each set's blocks into its unit,
// and only rank 0 is given `output` (the others pass null). The result is the one-process
// run's, byte for byte. A failure on any rank is thrown on all as AgreedError.
ProtocolResult RunProtocol(const ProtocolSettings& settings, RunJournal& journal,
                           H5Content* output, const ProtocolObserver& observer,
                           const std::atomic<bool>* cancel,
                           Collective* processes = nullptr);
// The one-process form.
inline ProtocolResult RunProtocol(const ProtocolSettings& settings, RunJournal& journal,
                                  H5Content& output, const ProtocolObserver& observer,
                                  const std::atomic<bool>* cancel) {
  return RunProtocol(settings, journal, &output, observer, cancel, nullptr);
}

// Evaluation metrics of one set from its per-episode records' summaries; exposed for tests.
// Summaries with aci_missed count their misdetections from it (q is then only reported).
EvaluationMetrics Evaluate(const std::vector<EpisodeSummary>& episodes, int num_agents,
                           int horizon, const std::vector<double>& q,
                           const std::vector<int>& calibrated_agents,
                           const std::vector<int>& cp_agents, bool per_agent_collisions);

}  // namespace endocp
