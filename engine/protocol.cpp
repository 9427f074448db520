#include "engine/protocol.h"

#include <algorithm>
#include <cmath>
#include <limits>
#include <utility>

#include <fmt/format.h>

#include "common/enum_names.h"
#include "common/machine.h"
#include "common/stopwatch.h"
#include "engine/calibration_reduce.h"
#include "engine/protocol_metrics.h"
#include "engine/protocol_units.h"
#include "engine/run_file.h"

namespace endocp {

namespace {
constexpr EnumName<IscpFirstCalibration> kIscpFirstCalibrationNames[] = {
    {IscpFirstCalibration::kIgnore, "ignore"}, {IscpFirstCalibration::kInteractive, "interactive"}};
}  // namespace

const char* ToString(IscpFirstCalibration c) { return NameOf(c, kIscpFirstCalibrationNames); }

void ProtocolSettings::Validate() const {
  episode.Validate();
  solver.Validate();
  conformal.Validate();
  train.Validate();
  storage.Validate();
  RequireIn(tune_episodes, kEpisodeCountBounds, "ProtocolSettings.tune_episodes");
  RequireIn(cal_episodes, kEpisodeCountBounds, "ProtocolSettings.cal_episodes");
  RequireIn(iteration_cal, kEpisodeCountBounds, "ProtocolSettings.iteration_cal");
  RequireIn(iteration_tune, kEpisodeCountBounds, "ProtocolSettings.iteration_tune");
  RequireIn(test_episodes, kEpisodeCountBounds, "ProtocolSettings.test_episodes");
  RequireIn(gamma_icp, kGammaBounds, "ProtocolSettings.gamma_icp");
  RequireIn(gamma_iscp, kGammaBounds, "ProtocolSettings.gamma_iscp");
  RequireIn(phi, kPhiBounds, "ProtocolSettings.phi");
  RequireIn(max_iterations, kMaxIterationsBounds, "ProtocolSettings.max_iterations");
  RequireIn(extra_iterations, kExtraIterationsBounds, "ProtocolSettings.extra_iterations");
  RequireIn(min_iterations, kMinIterationsBounds, "ProtocolSettings.min_iterations");
  for (size_t i = 0; i < gamma_study.size(); ++i) {
    RequireField(kGammaBounds.Contains(gamma_study[i]), gamma_study, "ProtocolSettings.gamma_study",
                 fmt::format("expected every gamma {}, got {}", kGammaBounds.Describe(), gamma_study[i]));
    for (size_t j = 0; j < i; ++j)
      RequireField(GammaStudyName(gamma_study[i]) != GammaStudyName(gamma_study[j]), gamma_study,
                   "ProtocolSettings.gamma_study",
                   fmt::format("gamma {} is listed twice", gamma_study[i]));
  }
  RequireIn(radius_cap, kRadiusCapBounds, "ProtocolSettings.radius_cap");
  if (run_aci) {
    AciSettings online = aci;
    online.epsilon = conformal.epsilon;
    online.Validate();
  }
  if (!(run_ncp || run_bcp || run_icp || run_iscp || run_aci || !gamma_study.empty()))
    throw std::invalid_argument("no method selected");
  RequireIn(threads, kThreadsBounds, "ProtocolSettings.threads");
  RequireThreadCount(threads, "ProtocolSettings.threads");
}

std::string GammaStudyName(double gamma) { return fmt::format("icp_gamma_{}", gamma); }

namespace {

using protocol::Cancelled;
using protocol::ProtocolUnits;
using protocol::SetData;
using protocol::SetRole;
using protocol::SetSpec;

constexpr double kNaN = std::numeric_limits<double>::quiet_NaN();

// The processes when RunProtocol is given none.
Collective& OneProcess() {
  static SerialCollective one;
  return one;
}

// The paper's methods and their iteration (Algorithm 1), over the run's units.
class Runner {
 public:
  Runner(const ProtocolSettings& s, RunJournal& journal, const ProtocolObserver& obs,
         const std::atomic<bool>* cancel, Collective& processes)
      : s_(s), units_(s, journal, obs, cancel, processes), n_(s.episode.num_agents()),
        h_(s.episode.horizon()) {
    for (int i = 0; i < n_; ++i)
      if (s.episode.UsesCp(i)) cp_agents_.push_back(i);
    for (int j = 0; j < n_; ++j) {
      for (int i : cp_agents_) {
        if (i != j) {
          calibrated_.push_back(j);
          break;
        }
      }
    }
  }

  const std::vector<int>& calibrated_agents() const { return calibrated_; }
  const ProtocolUnits& units() const { return units_; }

  // Every method selected, in the order ncp, bcp, icp, the γ study, iscp, aci. Throws
  // Cancelled when interrupted.
  std::vector<MethodResult> RunMethods() {
    std::vector<MethodResult> methods;
    PredictorSettings cv;  // constant velocity: the predictor before anything is learned
    PredictorSettings bcp;
    if (s_.run_ncp || s_.run_bcp || s_.run_icp || s_.run_aci || !s_.gamma_study.empty()) {
      WithBcp with = RunWithBcpPredictor(cv);
      bcp = std::move(with.bcp);
      for (MethodResult& m : with.methods) methods.push_back(std::move(m));
    }
    if (s_.run_iscp) methods.push_back(RunIscp(cv));
    if (s_.run_aci) methods.push_back(RunAci(bcp));
    return methods;
  }

 private:
  std::vector<double> Zero() const { return std::vector<double>(static_cast<size_t>(n_) * h_, 0.0); }

  // The BCP predictor and the methods that use it.
  struct WithBcp {
    PredictorSettings bcp;
    std::vector<MethodResult> methods;
  };

  // NCP, BCP and ICP share D_tune^BCP, the BCP predictor trained on it and row 0, the
  // test of π(0) with that predictor.
  WithBcp RunWithBcpPredictor(const PredictorSettings& cv) {
    const std::vector<double> zero = Zero();
    SetData tune = units_.RunSet({"bcp/tune", SetRole::kTraining, s_.tune_episodes, zero, cv,
                                  "D_tune^BCP: pi(0), constant-velocity predictions"});
    WithBcp out;
    out.bcp = units_.Train("bcp", {&tune});
    const PredictorSettings& bcp = out.bcp;
    IterationResult row0 = Row0(zero, units_.RunSet({"ncp/test", SetRole::kTest, s_.test_episodes,
                                                     zero, bcp, "test: pi(0), BCP predictor"}));
    if (s_.run_ncp) out.methods.push_back(Logged(MethodResult{"ncp", 1.0, {row0}, -1, 0}));
    if (s_.run_bcp) out.methods.push_back(RunBcp(row0, bcp));
    if (s_.run_icp) out.methods.push_back(RunIcp("icp", s_.gamma_icp, row0, bcp));
    for (double gamma : s_.gamma_study)
      out.methods.push_back(RunIcp(GammaStudyName(gamma), gamma, row0, bcp));
    return out;
  }

  MethodResult RunBcp(const IterationResult& row0, const PredictorSettings& bcp) {
    MethodResult m{"bcp", 1.0, {row0}, -1, 1};
    SetData cal = units_.RunSet({"bcp/cal", SetRole::kCalibration, s_.cal_episodes, row0.q, bcp,
                                 "D_cal^BCP: pi(0), BCP predictor"});
    const Calibration c = Calibrate(cal);
    IterationResult row = Smoothed(m.rows.back(), c, 1.0, {}, {});
    row.iteration = 1;
    row.test_set = "";
    Test("bcp/test", bcp, row);
    m.rows.push_back(std::move(row));
    return Logged(std::move(m));
  }

  MethodResult RunIcp(const std::string& name, double gamma, const IterationResult& row0,
                      const PredictorSettings& bcp) {
    return Iterate(name, gamma, row0, [&](int r, const IterationResult& prev) {
      SetData cal = units_.RunSet({fmt::format("{}/iter_{}/cal", name, r), SetRole::kCalibration,
                            s_.iteration_cal, prev.q, bcp,
                            fmt::format("ICP D_cal^({}): pi(q^({})), BCP predictor", r, r - 1)});
      return std::make_pair(std::move(cal), bcp);
    });
  }

  MethodResult RunIscp(const PredictorSettings& cv) {
    const std::vector<double> zero = Zero();
    // Iteration 0: the agents ignore each other (no collision constraints at all).
    SetSpec tune0{"iscp/iter_0/tune", SetRole::kTraining, s_.iteration_tune, zero, cv,
                  "ISCP training data, iteration 0: agents ignore each other"};
    tune0.ignore_others = true;
    std::vector<SetData> tune;
    tune.push_back(units_.RunSet(tune0));
    SetSpec test0{"iscp/iter_0/test", SetRole::kTest, s_.test_episodes, zero, cv,
                  "test: agents ignore each other"};
    test0.ignore_others = true;
    IterationResult row0 = Row0(zero, units_.RunSet(test0));
    PredictorSettings current = cv;
    return Iterate("iscp", s_.gamma_iscp, row0, [&](int r, const IterationResult& prev) {
      if (r >= 2) {
        // Training data of this iteration: the policy deployed at row r − 1.
        tune.push_back(units_.RunSet({fmt::format("iscp/iter_{}/tune", r - 1), SetRole::kTraining,
                               s_.iteration_tune, prev.q, current,
                               fmt::format("ISCP training data: pi(q^({})), predictor {}", r - 1,
                                           r - 1)}));
      }
      std::vector<const SetData*> data;
      for (const SetData& d : tune) data.push_back(&d);
      current = units_.Train(fmt::format("iscp_{}", r), data);
      // Row 0's q is 0: the interactive reading of D_cal^(1) is π(0).
      const bool ignore = r == 1 && s_.iscp_first_calibration == IscpFirstCalibration::kIgnore;
      SetSpec cal{fmt::format("iscp/iter_{}/cal", r), SetRole::kCalibration, s_.iteration_cal,
                  prev.q, current,
                  fmt::format("ISCP D_cal^({}): {}, predictor {}", r,
                              ignore ? "agents ignore each other" : fmt::format("pi(q^({}))", r - 1),
                              r)};
      cal.ignore_others = ignore;
      return std::make_pair(units_.RunSet(cal), current);
    });
  }

  // ACI (beyond the paper): ICP's predictor on the test scenarios, the radii online from
  // the errors each episode observes; one row, its q the mean radius over episodes and
  // decisions (0 for agents nobody calibrates against).
  MethodResult RunAci(const PredictorSettings& bcp) {
    const AciSettings& a = s_.aci;
    SetSpec spec{"aci/test", SetRole::kTest, s_.test_episodes, Zero(), bcp,
                 fmt::format("test: ACI radii online (eta = {}, window = {}, cap = {} m), BCP "
                             "predictor",
                             a.learning_rate, a.window, a.radius_cap)};
    spec.aci = true;
    const SetData test = units_.RunSet(spec);
    std::vector<double> mean = Zero();
    for (const EpisodeSummary& e : test.episodes) {
      for (int j : calibrated_) {
        for (int k = 0; k < h_; ++k) {
          const size_t cell = static_cast<size_t>(j) * h_ + k;
          mean[cell] += e.aci_mean_radius[cell] / static_cast<double>(test.episodes.size());
        }
      }
    }
    return Logged(MethodResult{kAciMethod, 1.0, {Row0(mean, test)}, -1, 0});
  }

  // Algorithm 1 from row 0: collect (callback), calibrate, smooth, test, until Δq ≤ φ
  // (plus extra_iterations) or the cap, and never before min_iterations.
  template <class Collect>
  MethodResult Iterate(const std::string& name, double gamma, const IterationResult& row0,
                       Collect&& collect) {
    MethodResult m{name, gamma, {row0}, -1, 0};
    std::vector<double> prev_scores;  // (K, N, H) of the previous calibration set
    for (int r = 1;; ++r) {
      auto [cal, predictor] = collect(r, m.rows.back());
      const Calibration c = Calibrate(cal);
      std::vector<double> scores = ScoreMatrix(cal);
      IterationResult row = Smoothed(m.rows.back(), c, gamma, prev_scores, scores);
      row.iteration = r;
      if (r >= 2 && m.rows.back().delta_q > 0) row.contraction = row.delta_q / m.rows.back().delta_q;
      Test(fmt::format("{}/iter_{}/test", name, r), predictor, row);
      m.rows.push_back(std::move(row));
      if (m.stop_iteration < 0) m.stop_iteration = StopIterationOf(m, s_.stop_rule, s_.phi, n_, h_);
      prev_scores = std::move(scores);
      const bool stopped = m.stop_iteration >= 0;
      if (r >= s_.min_iterations &&
          ((stopped && r >= m.stop_iteration + s_.extra_iterations) ||
           (!stopped && r >= s_.max_iterations)))
        break;
    }
    m.final_iteration = m.stop_iteration >= 0 ? m.stop_iteration : m.rows.back().iteration;
    m.stop_iteration_qhat = StopIterationOf(m, StopRule::kQHat, s_.phi, n_, h_);
    m.stop_iteration_q = StopIterationOf(m, StopRule::kQ, s_.phi, n_, h_);
    return Logged(std::move(m));
  }

  // ------------------------------------------------------------------ pieces

  IterationResult Row0(const std::vector<double>& q, const SetData& test) {
    IterationResult row;
    row.q = q;
    row.q_hat.assign(q.size(), kNaN);
    row.delta_q = kNaN;
    row.w1.assign(q.size(), kNaN);
    row.w1_norm = kNaN;
    row.contraction = kNaN;
    row.test_set = test.path;
    row.metrics = EvaluateSet(test, q);
    return row;
  }

  // The row after `prev` for estimate c: q = (1 − γ) q_prev + γ q̂, Δq, and W₁ between the
  // previous and the current calibration scores ((K, N, H) each) when both are given.
  IterationResult Smoothed(const IterationResult& prev, const Calibration& c, double gamma,
                           const std::vector<double>& prev_scores,
                           const std::vector<double>& scores) {
    IterationResult row;
    row.q_hat = c.q_hat;
    row.rank = c.rank;
    const SmoothingStep step = SmoothRadii(prev.q, c.q_hat, n_, h_, gamma);
    row.q = step.q;
    for (double& x : row.q) x = std::min(x, s_.radius_cap);  // only ∞ (set too small) reaches it
    // Agents nobody calibrates have q̂ = q = 0, so the filter's maximum over all agents is
    // the maximum over the calibrated ones.
    row.delta_q = step.delta_q;
    row.w1.assign(static_cast<size_t>(n_) * h_, kNaN);
    row.w1_norm = kNaN;
    row.contraction = kNaN;
    if (!prev_scores.empty() && !scores.empty()) {
      ScoreDistance d = Wasserstein(prev_scores, scores, n_, h_, calibrated_);
      row.w1 = std::move(d.w1);
      row.w1_norm = d.norm;
    }
    return row;
  }

  std::vector<double> ScoreMatrix(const SetData& set) const {
    std::vector<double> all;
    all.reserve(set.episodes.size() * static_cast<size_t>(n_) * h_);
    for (const EpisodeSummary& e : set.episodes) all.insert(all.end(), e.scores.begin(), e.scores.end());
    return all;
  }

  Calibration Calibrate(const SetData& cal) {
    const Calibration c = CalibrateSet(cal.episodes, calibrated_, n_, h_, s_.conformal, s_.score_mode);
    if (c.rank.too_small()) {
      units_.Log(fmt::format("  {}: calibration set too small for eps = {}, delta = {}: K = {} "
                             "gives p = {} > K, so q_hat = inf; the deployed radii are capped at "
                             "{} m",
                             cal.path, s_.conformal.epsilon, s_.conformal.delta, c.rank.k,
                             c.rank.p, s_.radius_cap));
    }
    return c;
  }

  void Test(const std::string& name, const PredictorSettings& predictor, IterationResult& row) {
    const SetData test = units_.RunSet({name, SetRole::kTest, s_.test_episodes, row.q, predictor,
                                 fmt::format("test: pi(q^({}))", row.iteration)});
    row.test_set = test.path;
    row.metrics = EvaluateSet(test, row.q);
  }

  EvaluationMetrics EvaluateSet(const SetData& set, const std::vector<double>& q) const {
    return Evaluate(set.episodes, n_, h_, q, calibrated_, cp_agents_, n_ > 2);
  }

  // `m`, after its rows are logged (one line each).
  MethodResult Logged(MethodResult m) const {
    for (const IterationResult& row : m.rows) {
      const EvaluationMetrics& e = row.metrics;
      units_.Log(fmt::format(
          "{} r={}: {}collision {:.2f}%  success {:.2f}%  misdetection {}  dev ego {:.2f} m / "
          "other {:.2f} m  nav {:.2f} s",
          m.name, row.iteration,
          row.iteration == 0
              ? ""
              : fmt::format("K={} p={} dq={:.3f}  ", row.rank.k, row.rank.p, row.delta_q),
          e.collision, e.success,
          std::isnan(e.misdetection) ? std::string("-") : fmt::format("{:.2f}%", e.misdetection),
          e.ego_deviation, e.other_deviation, e.nav_time));
    }
    return m;
  }

  const ProtocolSettings& s_;
  ProtocolUnits units_;
  const int n_, h_;
  std::vector<int> cp_agents_, calibrated_;
};

}  // namespace

ProtocolResult RunProtocol(const ProtocolSettings& settings, RunJournal& journal,
                           H5Content* output, const ProtocolObserver& observer,
                           const std::atomic<bool>* cancel, Collective* processes) {
  settings.Validate();
  Collective& ranks = processes != nullptr ? *processes : OneProcess();
  const Stopwatch clock;
  Runner runner(settings, journal, observer, cancel, ranks);
  ProtocolResult result;
  result.num_agents = settings.episode.num_agents();
  result.horizon = settings.episode.horizon();
  result.calibrated_agents = runner.calibrated_agents();
  try {
    result.methods = runner.RunMethods();
    // Rank 0 writes the run file; every rank learns whether it could.
    RunOnRoot(ranks, [&] {
      if (output != nullptr) WriteRunFile(*output, settings, result, runner.units().copies());
    });
  } catch (const Cancelled&) {
    result.cancelled = true;
  }
  const protocol::UnitCounts& counts = runner.units().counts();
  result.episodes_simulated = counts.episodes_simulated;
  result.units_resumed = counts.units_resumed;
  result.training_time_s = counts.training_time_s;
  result.wall_time_s = clock.Seconds();
  return result;
}

}  // namespace endocp
