#include "engine/protocol.h"

#include <algorithm>
#include <cmath>
#include <cstdio>
#include <limits>
#include <stdexcept>
#include <type_traits>
#include <utility>

#include <fmt/format.h>

#include "calibration/wasserstein.h"
#include "common/enum_names.h"
#include "common/machine.h"
#include "common/stopwatch.h"
#include "engine/batch.h"
#include "engine/episode_set_reader.h"
#include "engine/episode_sets.h"
#include "engine/h5_output.h"
#include "engine/journal.h"
#include "engine/set_run.h"
#include "predictors/lstm_model.h"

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

constexpr double kNaN = std::numeric_limits<double>::quiet_NaN();

struct Cancelled {};

// A truth within this distance of the region counts as inside it. The LSTM's first
// predicted step is the exact kinematic step, so step-1 errors are floating-point rounding
// (~1e-15 m) and q_1 is of the same size; without a tolerance, "misdetection" at k = 1
// would compare rounding noise with rounding noise (docs/protocol.md).
constexpr double kMisdetectionTolerance = 1e-9;  // [m]

// The SetId name of every test set: every method and iteration is tested on the same
// scenarios.
constexpr char kTestScenarios[] = "test";

// A training set keeps its states for a predictor; a test set draws the shared test
// scenarios; training and calibration sets draw their own (SetId of their name).
enum class SetRole { kTraining, kCalibration, kTest };

// One episode set: `episodes` episodes of the policy π(q) with `predictor`.
struct SetSpec {
  std::string name;  // "icp/iter_2/cal": run-file group /sets/<name>, journal unit set.<name>
  SetRole role = SetRole::kCalibration;
  int64_t episodes = 0;
  std::vector<double> q;         // (N, H) radii [m]
  PredictorSettings predictor;
  std::string description;       // the set's HDF5 description
  bool ignore_others = false;    // agents plan without collision constraints (ISCP iteration 0)
  bool aci = false;              // radii from ACI online (ProtocolSettings::aci), q unused
};

struct SetData {
  std::string path;  // run-file group
  std::vector<EpisodeSummary> episodes;
  std::vector<Trajectory> trajectories;  // only for training sets
};

struct Calibration {
  std::vector<double> q_hat;  // (N, H); 0 for agents nobody calibrates against
  ConformalRankChoice rank;
};

// W₁ between two calibration score sets of one method.
struct ScoreDistance {
  std::vector<double> w1;  // (N, H); NaN for agents nobody calibrates against
  double norm = 0;         // max_j ‖w1_j‖₂
};

// A journal unit name: the set's path with '.' for '/'.
std::string UnitName(std::string name) {
  for (char& c : name)
    if (c == '/') c = '.';
  return name;
}

// `data` with what `tee` collected moved into it.
SetData Collected(SetData data, CollectingWriter& tee) {
  data.episodes = std::move(tee.summaries);
  data.trajectories = std::move(tee.trajectories);
  return data;
}

// W₁ per (calibrated agent, step) between score sets a and b, (K, N, H) each.
ScoreDistance Wasserstein(const std::vector<double>& a_scores,
                          const std::vector<double>& b_scores, int n, int h,
                          const std::vector<int>& calibrated) {
  const size_t nh = static_cast<size_t>(n) * h;
  ScoreDistance d;
  d.w1.assign(nh, kNaN);
  const size_t ka = a_scores.size() / nh, kb = b_scores.size() / nh;
  std::vector<double> a(ka), b(kb);
  for (int j : calibrated) {
    double sq = 0.0;
    for (int s = 0; s < h; ++s) {
      const size_t cell = static_cast<size_t>(j) * h + s;
      for (size_t e = 0; e < ka; ++e) a[e] = a_scores[e * nh + cell];
      for (size_t e = 0; e < kb; ++e) b[e] = b_scores[e * nh + cell];
      const double w = EmpiricalWasserstein1(a, b);
      d.w1[cell] = w;
      sq += w * w;
    }
    d.norm = std::max(d.norm, std::sqrt(sq));
  }
  return d;
}

template <class T>
void Append(std::vector<T>& column, T value) {
  column.push_back(value);
}
template <class T, class U>
void Append(std::vector<T>& column, const std::vector<U>& values) {
  column.insert(column.end(), values.begin(), values.end());
}

// What a run-file column says about itself: its units, a line for people and its axes,
// given as the scale datasets of the method's group ("iteration", "agent", "step",
// "end_status").
struct ColumnMeta {
  const char* units;
  const char* long_name;
  std::vector<const char*> axes;
};

// The dataset `path` of shape `dims` (leading dimension = one row per iteration), holding
// field(r) of every iteration r in order, described by `meta`; the scales are in `scales`.
template <class T, class Field>
void WriteColumn(H5Output& out, const std::string& path, const std::vector<int64_t>& dims,
                 const std::vector<IterationResult>& iterations, Field field,
                 const ColumnMeta& meta, const std::string& scales) {
  std::vector<T> column;
  for (const IterationResult& r : iterations) Append(column, field(r));
  if constexpr (std::is_same_v<T, double>) {
    out.WriteDoubles(path, dims, column);
  } else {
    out.WriteInts(path, dims, column);
  }
  std::vector<std::string> scale_paths;
  for (const char* axis : meta.axes) scale_paths.push_back(scales + "/" + axis);
  out.DescribeArray(path, meta.units, meta.long_name, scale_paths);
}

// The coordinates of a method's rows, agents, steps and end statuses, as dimension scales.
void WriteMethodScales(H5Output& out, const std::string& g, int64_t rows, int64_t n,
                       int64_t h) {
  auto range = [](int64_t first, int64_t count) {
    std::vector<int64_t> v(static_cast<size_t>(count));
    for (int64_t i = 0; i < count; ++i) v[static_cast<size_t>(i)] = first + i;
    return v;
  };
  out.WriteInts(g + "/iteration", {rows}, range(0, rows));
  out.WriteInts(g + "/agent", {n}, range(0, n));
  out.WriteInts(g + "/step", {h}, range(1, h));
  std::vector<std::string> statuses;
  for (int s = 0; s < kNumEpisodeStatus; ++s) {
    statuses.push_back(ToString(static_cast<EpisodeStatus>(s)));
  }
  out.WriteStrings(g + "/end_status", statuses);
  const std::pair<const char*, const char*> scales[] = {
      {"iteration", "row r: the policy deployed with the radii q of iteration r (0: q = 0)"},
      {"agent", "agent index i (0 is the ego agent)"},
      {"step", "prediction step k: time t + k dt"},
      {"end_status", "why a test episode ended"},
  };
  for (const auto& [name, long_name] : scales) {
    out.MarkScale(g + "/" + name);
    out.DescribeArray(g + "/" + name, "1", long_name, {});
  }
}

// One row per iteration: radii, estimates, Δq, W₁, the rank choice and the test set.
void WriteIterations(H5Output& out, const std::string& g,
                     const std::vector<IterationResult>& its, int64_t n, int64_t h) {
  const int64_t rows = static_cast<int64_t>(its.size());
  using R = const IterationResult&;
  const std::vector<const char*> rnh = {"iteration", "agent", "step"}, r1 = {"iteration"};
  WriteColumn<double>(out, g + "/q", {rows, n, h}, its, [](R r) { return r.q; },
                      {"m", "CP radius q_jk deployed at row r", rnh}, g);
  WriteColumn<double>(out, g + "/q_hat", {rows, n, h}, its, [](R r) { return r.q_hat; },
                      {"m", "CP estimate behind row r; NaN at row 0", rnh}, g);
  WriteColumn<double>(out, g + "/w1", {rows, n, h}, its, [](R r) { return r.w1; },
                      {"m", "empirical W1 between the calibration scores of rows r and r - 1",
                       rnh},
                      g);
  WriteColumn<double>(out, g + "/delta_q", {rows}, its, [](R r) { return r.delta_q; },
                      {"m", "largest change of the radii from row r - 1 over calibrated agents",
                       r1},
                      g);
  WriteColumn<double>(out, g + "/w1_norm", {rows}, its, [](R r) { return r.w1_norm; },
                      {"m", "largest norm of w1 over calibrated agents", r1}, g);
  WriteColumn<double>(out, g + "/contraction", {rows}, its, [](R r) { return r.contraction; },
                      {"1", "delta_q of row r over delta_q of row r - 1", r1}, g);
  WriteColumn<int64_t>(out, g + "/rank_k", {rows}, its, [](R r) { return r.rank.k; },
                       {"1", "calibration scores K of the order statistic", r1}, g);
  WriteColumn<int64_t>(out, g + "/rank_v", {rows}, its, [](R r) { return r.rank.v; },
                       {"1", "v of the order statistic", r1}, g);
  WriteColumn<int64_t>(out, g + "/rank_p", {rows}, its, [](R r) { return r.rank.p; },
                       {"1", "rank p of the order statistic", r1}, g);
  WriteColumn<double>(out, g + "/eps_effective", {rows}, its,
                      [](R r) { return r.rank.epsilon_effective; },
                      {"1", "effective miscoverage v / (K + 1)", r1}, g);
  std::vector<std::string> test;
  for (R r : its) test.push_back(r.test_set);
  out.WriteStrings(g + "/test_set", test);
  out.DescribeArray(g + "/test_set", "1", "group of row r's test set", {g + "/iteration"});
}

// One row per iteration: the test set's evaluation metrics.
void WriteMetrics(H5Output& out, const std::string& g, const std::vector<IterationResult>& its,
                  int64_t h) {
  const std::string mg = g + "/metrics";
  const int64_t rows = static_cast<int64_t>(its.size());
  using R = const IterationResult&;
  const std::vector<const char*> r1 = {"iteration"};
  WriteColumn<double>(out, mg + "/collision", {rows}, its, [](R r) { return r.metrics.collision; },
                      {"%", "collisions, in the unit of the root's collision_unit", r1}, g);
  WriteColumn<double>(out, mg + "/collision_episode", {rows}, its,
                      [](R r) { return r.metrics.collision_episode; },
                      {"%", "test episodes with a collision", r1}, g);
  WriteColumn<double>(out, mg + "/success", {rows}, its, [](R r) { return r.metrics.success; },
                      {"%", "test episodes with the ego at its goal and no collision", r1}, g);
  WriteColumn<double>(out, mg + "/nav_time", {rows}, its, [](R r) { return r.metrics.nav_time; },
                      {"s", "navigation time of CP-using agents in successful episodes", r1}, g);
  WriteColumn<double>(out, mg + "/ego_deviation", {rows}, its,
                      [](R r) { return r.metrics.ego_deviation; },
                      {"m", "mean deviation of agent 0", r1}, g);
  WriteColumn<double>(out, mg + "/other_deviation", {rows}, its,
                      [](R r) { return r.metrics.other_deviation; },
                      {"m", "mean deviation of agents 1 to N - 1", r1}, g);
  WriteColumn<double>(out, mg + "/misdetection", {rows}, its,
                      [](R r) { return r.metrics.misdetection; },
                      {"%", "mean of misdetection_step; NaN at rows with q = 0", r1}, g);
  WriteColumn<double>(out, mg + "/misdetection_step", {rows, h}, its,
                      [](R r) { return r.metrics.misdetection_step; },
                      {"%", "(test episode, calibrated agent) pairs with U_jk > q_jk at step k",
                       {"iteration", "step"}},
                      g);
  WriteColumn<int64_t>(out, mg + "/episodes", {rows}, its,
                       [](R r) { return static_cast<int64_t>(r.metrics.episodes); },
                       {"1", "test episodes", r1}, g);
  WriteColumn<int64_t>(out, mg + "/status_count", {rows, kNumEpisodeStatus}, its,
                       [](R r) { return r.metrics.status_count; },
                       {"1", "test episodes per end status", {"iteration", "end_status"}}, g);
}

// /methods/<name>: its attributes, the coordinates, then the iteration and metric columns.
void WriteMethod(H5Output& out, const MethodResult& m, int n, int h) {
  const std::string g = "/methods/" + m.name;
  out.SetDoubleAttr(g, "gamma", m.gamma);
  out.SetIntAttr(g, "iterations", static_cast<int64_t>(m.rows.size()) - 1);
  out.SetIntAttr(g, "stop_iteration", m.stop_iteration);
  out.SetIntAttr(g, "final_iteration", m.final_iteration);
  out.SetIntAttr(g, "stop_iteration_qhat", m.stop_iteration_qhat);
  out.SetIntAttr(g, "stop_iteration_q", m.stop_iteration_q);
  WriteMethodScales(out, g, static_cast<int64_t>(m.rows.size()), n, h);
  WriteIterations(out, g, m.rows, n, h);
  WriteMetrics(out, g, m.rows, h);
}

// The processes when RunProtocol is given none.
Collective& OneProcess() {
  static SerialCollective one;
  return one;
}

// The first row of `m` at which `rule` holds for threshold φ; −1 if none.
int StopIterationOf(const MethodResult& m, StopRule rule, double phi, int n, int h) {
  std::vector<std::vector<double>> q, q_hat;
  for (const IterationResult& row : m.rows) {
    q.push_back(row.q);
    q_hat.push_back(row.q_hat);
  }
  return StopIteration(rule, q, q_hat, n, h, phi);
}

class Runner {
 public:
  Runner(const ProtocolSettings& s, RunJournal& journal, H5Output* out,
         const ProtocolObserver& obs, const std::atomic<bool>* cancel, Collective* processes)
      : s_(s), journal_(journal), out_(out), obs_(obs), cancel_(cancel),
        ranks_(processes != nullptr ? *processes : OneProcess()), n_(s.episode.num_agents()),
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

  ProtocolResult Run() {
    const Stopwatch clock;
    result_.num_agents = n_;
    result_.horizon = h_;
    result_.calibrated_agents = calibrated_;
    try {
      PredictorSettings cv;  // constant velocity: the predictor before anything is learned
      if (s_.run_ncp || s_.run_bcp || s_.run_icp || s_.run_aci || !s_.gamma_study.empty())
        RunWithBcpPredictor(cv);
      if (s_.run_iscp) RunIscp(cv);
      if (s_.run_aci) RunAci();
      // Rank 0 writes the run file; every rank learns whether it could.
      RunOnRoot(ranks_, [&] {
        if (out_ != nullptr) Assemble();
      });
    } catch (const Cancelled&) {
      result_.cancelled = true;
    }
    result_.wall_time_s = clock.Seconds();
    return std::move(result_);
  }

 private:
  // ------------------------------------------------------------------ methods

  std::vector<double> Zero() const { return std::vector<double>(static_cast<size_t>(n_) * h_, 0.0); }

  // NCP, BCP and ICP share D_tune^BCP, the BCP predictor trained on it and row 0, the
  // test of π(0) with that predictor.
  void RunWithBcpPredictor(const PredictorSettings& cv) {
    const std::vector<double> zero = Zero();
    SetData tune = RunSet({"bcp/tune", SetRole::kTraining, s_.tune_episodes, zero, cv,
                           "D_tune^BCP: pi(0), constant-velocity predictions"});
    bcp_ = Train("bcp", {&tune});
    const PredictorSettings& bcp = bcp_;
    IterationResult row0 = Row0(zero, RunSet({"ncp/test", SetRole::kTest, s_.test_episodes, zero,
                                              bcp, "test: pi(0), BCP predictor"}));
    if (s_.run_ncp) Finish(MethodResult{"ncp", 1.0, {row0}, -1, 0});
    if (s_.run_bcp) RunBcp(row0, bcp);
    if (s_.run_icp) RunIcp("icp", s_.gamma_icp, row0, bcp);
    for (double gamma : s_.gamma_study) RunIcp(GammaStudyName(gamma), gamma, row0, bcp);
  }

  void RunBcp(const IterationResult& row0, const PredictorSettings& bcp) {
    MethodResult m{"bcp", 1.0, {row0}, -1, 1};
    SetData cal = RunSet({"bcp/cal", SetRole::kCalibration, s_.cal_episodes, row0.q, bcp,
                          "D_cal^BCP: pi(0), BCP predictor"});
    const Calibration c = Calibrate(cal);
    IterationResult row = Smoothed(m.rows.back(), c, 1.0, {}, {});
    row.iteration = 1;
    row.test_set = "";
    Test("bcp/test", bcp, row);
    m.rows.push_back(std::move(row));
    Finish(std::move(m));
  }

  void RunIcp(const std::string& name, double gamma, const IterationResult& row0,
              const PredictorSettings& bcp) {
    Iterate(name, gamma, row0, [&](int r, const IterationResult& prev) {
      SetData cal = RunSet({fmt::format("{}/iter_{}/cal", name, r), SetRole::kCalibration,
                            s_.iteration_cal, prev.q, bcp,
                            fmt::format("ICP D_cal^({}): pi(q^({})), BCP predictor", r, r - 1)});
      return std::make_pair(std::move(cal), bcp);
    });
  }

  void RunIscp(const PredictorSettings& cv) {
    const std::vector<double> zero = Zero();
    // Iteration 0: the agents ignore each other (no collision constraints at all).
    SetSpec tune0{"iscp/iter_0/tune", SetRole::kTraining, s_.iteration_tune, zero, cv,
                  "ISCP training data, iteration 0: agents ignore each other"};
    tune0.ignore_others = true;
    std::vector<SetData> tune;
    tune.push_back(RunSet(tune0));
    SetSpec test0{"iscp/iter_0/test", SetRole::kTest, s_.test_episodes, zero, cv,
                  "test: agents ignore each other"};
    test0.ignore_others = true;
    IterationResult row0 = Row0(zero, RunSet(test0));
    PredictorSettings current = cv;
    Iterate("iscp", s_.gamma_iscp, row0, [&](int r, const IterationResult& prev) {
      if (r >= 2) {
        // Training data of this iteration: the policy deployed at row r − 1.
        tune.push_back(RunSet({fmt::format("iscp/iter_{}/tune", r - 1), SetRole::kTraining,
                               s_.iteration_tune, prev.q, current,
                               fmt::format("ISCP training data: pi(q^({})), predictor {}", r - 1,
                                           r - 1)}));
      }
      std::vector<const SetData*> data;
      for (const SetData& d : tune) data.push_back(&d);
      current = Train(fmt::format("iscp_{}", r), data);
      // Row 0's q is 0: the interactive reading of D_cal^(1) is π(0).
      const bool ignore = r == 1 && s_.iscp_first_calibration == IscpFirstCalibration::kIgnore;
      SetSpec cal{fmt::format("iscp/iter_{}/cal", r), SetRole::kCalibration, s_.iteration_cal,
                  prev.q, current,
                  fmt::format("ISCP D_cal^({}): {}, predictor {}", r,
                              ignore ? "agents ignore each other" : fmt::format("pi(q^({}))", r - 1),
                              r)};
      cal.ignore_others = ignore;
      return std::make_pair(RunSet(cal), current);
    });
  }

  // ACI (beyond the paper): ICP's predictor on the test scenarios, the radii online from
  // the errors each episode observes; one row, its q the mean radius over episodes and
  // decisions (0 for agents nobody calibrates against).
  void RunAci() {
    const AciSettings& a = s_.aci;
    SetSpec spec{"aci/test", SetRole::kTest, s_.test_episodes, Zero(), bcp_,
                 fmt::format("test: ACI radii online (eta = {}, window = {}, cap = {} m), BCP "
                             "predictor",
                             a.learning_rate, a.window, a.radius_cap)};
    spec.aci = true;
    const SetData test = RunSet(spec);
    std::vector<double> mean = Zero();
    for (const EpisodeSummary& e : test.episodes) {
      for (int j : calibrated_) {
        for (int k = 0; k < h_; ++k) {
          const size_t cell = static_cast<size_t>(j) * h_ + k;
          mean[cell] += e.aci_mean_radius[cell] / static_cast<double>(test.episodes.size());
        }
      }
    }
    Finish(MethodResult{kAciMethod, 1.0, {Row0(mean, test)}, -1, 0});
  }

  // Algorithm 1 from row 0: collect (callback), calibrate, smooth, test, until Δq ≤ φ
  // (plus extra_iterations) or the cap, and never before min_iterations.
  template <class Collect>
  void Iterate(const std::string& name, double gamma, const IterationResult& row0,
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
    Finish(std::move(m));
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
    // Scores of the calibrated agents only, (K, M, H), so that the joint mode takes its
    // maximum over them alone.
    const int m = static_cast<int>(calibrated_.size());
    std::vector<double> scores;
    scores.reserve(cal.episodes.size() * static_cast<size_t>(m) * h_);
    for (const EpisodeSummary& e : cal.episodes) {
      for (int j : calibrated_) {
        const auto* row = &e.scores[static_cast<size_t>(j) * h_];
        scores.insert(scores.end(), row, row + h_);
      }
    }
    const CalibrationResult r = CalibrateScores(std::move(scores), m, h_, s_.conformal, s_.score_mode);
    Calibration c;
    c.rank = r.rank;
    c.q_hat.assign(static_cast<size_t>(n_) * h_, 0.0);
    for (int a = 0; a < m; ++a) {
      std::copy(r.q.begin() + static_cast<size_t>(a) * h_, r.q.begin() + static_cast<size_t>(a + 1) * h_,
                c.q_hat.begin() + static_cast<size_t>(calibrated_[a]) * h_);
    }
    if (r.rank.too_small()) {
      Log(fmt::format("  {}: calibration set too small for eps = {}, delta = {}: K = {} gives "
                      "p = {} > K, so q_hat = inf; the deployed radii are capped at {} m",
                      cal.path, s_.conformal.epsilon, s_.conformal.delta, r.rank.k, r.rank.p,
                      s_.radius_cap));
    }
    return c;
  }

  void Test(const std::string& name, const PredictorSettings& predictor, IterationResult& row) {
    const SetData test = RunSet({name, SetRole::kTest, s_.test_episodes, row.q, predictor,
                                 fmt::format("test: pi(q^({}))", row.iteration)});
    row.test_set = test.path;
    row.metrics = EvaluateSet(test, row.q);
  }

  EvaluationMetrics EvaluateSet(const SetData& set, const std::vector<double>& q) const {
    return Evaluate(set.episodes, n_, h_, q, calibrated_, cp_agents_, n_ > 2);
  }

  // ------------------------------------------------------------------ units

  // The set from the journal if it holds it, else simulated and committed to the journal.
  SetData RunSet(const SetSpec& spec) {
    SetData data;
    data.path = "/sets/" + spec.name;
    const std::string unit = "set." + UnitName(spec.name);
    const std::string file = journal_.UnitPath(unit);
    copies_.push_back({file, "/set", data.path});
    const bool keep_states = spec.role == SetRole::kTraining;
    if (Held(unit)) return ReadSet(file, std::move(data), keep_states);
    return SimulateSet(spec, unit, file, std::move(data), keep_states);
  }

  // Whether the journal holds `unit`, as rank 0 sees it (one answer for every rank).
  bool Held(const std::string& unit) {
    std::string held = journal_.Has(unit) ? "1" : "0";
    ranks_.Broadcast(held, 0);
    return held == "1";
  }

  // The episodes of set `spec` (its q, predictor mode and scenarios).
  EpisodeSettings SetEpisodes(const SetSpec& spec) const {
    EpisodeSettings es = s_.episode;
    es.q = spec.q;
    es.ignore_others = spec.ignore_others;
    es.set_id = SetId(spec.role == SetRole::kTest ? kTestScenarios : spec.name);
    es.aci = s_.aci;
    es.aci.enabled = spec.aci;
    es.aci.epsilon = s_.conformal.epsilon;
    return es;
  }

  // Set `spec` simulated (engine/set_run.h) into its unit `file`, which rank 0 commits to the
  // journal: one process writes it directly and keeps what the protocol needs of it as it
  // goes; several each simulate a block of it into a unit of their own
  // ("<unit>.part.<first>-<last>"), which rank 0 joins into the set's unit, and every rank
  // reads the set back.
  SetData SimulateSet(const SetSpec& spec, const std::string& unit, const std::string& file,
                      SetData data, bool keep_states) {
    SetRunSpec run;
    run.episode = SetEpisodes(spec);
    run.solver = s_.solver;
    run.predictor = spec.predictor;
    run.info = MakeSetInfo(run.episode, spec.description);
    run.end = spec.episodes;
    run.threads = s_.threads;
    run.unit_prefix = unit + ".part";
    run.unit_storage = s_.storage;
    run.unit_storage.deflate_level = 0;  // temporary, like every checkpoint unit
    run.remove_units = true;             // the set's unit holds them once joined
    std::unique_ptr<H5Output> part;
    std::unique_ptr<EpisodeSetWriter> writer;
    RunOnRoot(ranks_, [&] {
      part = H5Output::Create(file, s_.storage);
      writer = part->BeginSet("/set", run.info);
    });
    std::unique_ptr<CollectingWriter> tee;
    if (!ranks_.distributed())
      tee = std::make_unique<CollectingWriter>(*writer, keep_states, run.episode.aci.enabled);
    SetRunObserver observer;
    observer.begin = [&](int64_t total) {
      if (obs_.begin) obs_.begin(spec.name, total);
    };
    observer.progress = [&](int64_t done, int64_t total, const AggregateMetrics& m) {
      if (obs_.progress) obs_.progress(done, total, ProgressDetail(m));
    };
    observer.end = [&] {
      if (obs_.end) obs_.end();
    };
    const SetRunResult r = RunEpisodeSet(run, &journal_, tee ? tee.get() : writer.get(), ranks_,
                                         observer, cancel_);
    if (r.cancelled) throw Cancelled{};  // `part` is destroyed uncommitted: nothing is left
    result_.episodes_simulated += r.simulated;
    RunOnRoot(ranks_, [&] {
      writer->Finish();
      part->Commit();
    });
    if (tee) return Collected(std::move(data), *tee);
    return ReadSet(file, std::move(data), keep_states, false);
  }

  // A set the journal holds, read back episode by episode (`resumed`: it was there before
  // this run, so it counts and is logged as resumed).
  SetData ReadSet(const std::string& file, SetData data, bool keep_states, bool resumed = true) {
    std::unique_ptr<EpisodeSetReader> reader = EpisodeSetReader::Open(file, "/set");
    EpisodeRecord rec;
    NullSetWriter null;
    CollectingWriter tee(null, keep_states, reader->info().aci);
    for (int64_t e = 0; e < reader->summary().num_episodes; ++e) {
      reader->ReadEpisode(e, rec);
      tee.Append(rec);
    }
    data = Collected(std::move(data), tee);
    if (!resumed) return data;
    ++result_.units_resumed;
    Log(fmt::format("  {}: {} episodes read back from the journal", data.path, data.episodes.size()));
    return data;
  }

  // Predictor `name` from the journal if it holds it, else trained on the states of `sets`
  // and committed to the journal.
  PredictorSettings Train(const std::string& name, const std::vector<const SetData*>& sets) {
    const std::string unit = "predictor." + name;
    const std::string file = journal_.UnitPath(unit);
    const std::string group = "/predictors/" + name;
    copies_.push_back({file, "/model", group});
    PredictorSettings p;
    p.kind = PredictorKind::kLstm;
    if (Held(unit)) {
      p.lstm_model = LoadLstmModel(file, "/model");
      ++result_.units_resumed;
      Log(fmt::format("  predictor {}: read back from the journal", name));
      return p;
    }
    p.lstm_model = TrainPredictor(name, file, sets);
    return p;
  }

  std::shared_ptr<LstmModel> TrainPredictor(const std::string& name, const std::string& file,
                                            const std::vector<const SetData*>& sets) {
    std::vector<Trajectory> episodes;
    for (const SetData* s : sets)
      episodes.insert(episodes.end(), s->trajectories.begin(), s->trajectories.end());
    const int64_t count = static_cast<int64_t>(episodes.size());
    InMemoryTrajectorySource source(std::move(episodes), s_.episode.mpc.model.dt);
    LstmTrainSettings ts = s_.train;
    ts.model.neighbours = std::min(n_ - 1, kLstmMaxNeighbours);
    ts.seed = s_.train.seed ^ SetId("predictor/" + name);
    ts.threads = s_.threads;
    const std::string stage = fmt::format("train predictor {} ({} episodes)", name, count);
    if (obs_.begin) obs_.begin(stage, ts.epochs);
    const Stopwatch clock;
    LstmTrainResult r = TrainLstm(
        source, ts,
        [&](const LstmEpochReport& e) {
          if (obs_.progress)
            obs_.progress(e.epoch, ts.epochs,
                          fmt::format("val {:.5f} m^2{}", e.validation_loss, e.improved ? " *" : ""));
        },
        {}, cancel_, nullptr, {}, &ranks_);
    if (obs_.end) obs_.end();
    if (r.cancelled) throw Cancelled{};
    const double secs = clock.Seconds();
    result_.training_time_s += secs;
    r.model->training_info = fmt::format(
        "endocp reproduce: predictor {} trained on {} episodes; seed {}; best epoch {} of {}, "
        "validation loss {} m^2",
        name, count, ts.seed, r.best_epoch, r.epochs.size(), r.best_validation_loss);
    // Every rank has the same model; rank 0 commits it.
    RunOnRoot(ranks_, [&] {
      std::unique_ptr<H5Output> part = H5Output::Create(file, s_.storage);
      part->WithGroup("/model", [&](int64_t id) {
        WriteLstmModel(*r.model, id, file + ":/model", s_.storage.checksum);
      });
      part->Commit();
    });
    Log(fmt::format("  predictor {}: {} episodes, {} epochs (best {}), validation loss {:.5f} m^2, "
                    "{:.1f} s",
                    name, count, r.epochs.size(), r.best_epoch, r.best_validation_loss, secs));
    return r.model;
  }

  // ------------------------------------------------------------------ output

  void Log(const std::string& line) const {
    if (obs_.log) obs_.log(line);
  }

  // The run file, in one pass: root attributes, every unit in the order the protocol made
  // it, then the methods.
  void Assemble() {
    WriteRootAttributes();
    for (const Copy& c : copies_) out_->CopyGroup(c.file, c.src, c.dst);
    for (const MethodResult& m : result_.methods) {
      WriteMethod(*out_, m, n_, h_);
      if (m.name == kAciMethod) WriteAciAttributes("/methods/" + m.name);
    }
  }

  // The online radii's settings, as the aci method ran them.
  void WriteAciAttributes(const std::string& g) {
    out_->SetDoubleAttr(g, "aci_epsilon", s_.conformal.epsilon);
    out_->SetDoubleAttr(g, "aci_eta", s_.aci.learning_rate);
    out_->SetIntAttr(g, "aci_window", s_.aci.window);
    out_->SetDoubleAttr(g, "aci_cap", s_.aci.radius_cap);
  }

  void WriteRootAttributes() {
    out_->SetStringAttr("/", "format", kRunFileFormat);
    out_->SetIntAttr("/", "num_agents", n_);
    out_->SetIntAttr("/", "horizon", h_);
    out_->SetDoubleAttr("/", "epsilon", s_.conformal.epsilon);
    out_->SetDoubleAttr("/", "delta", s_.conformal.delta);
    out_->SetDoubleAttr("/", "phi", s_.phi);
    out_->SetStringAttr("/", "score_mode", s_.score_mode == ScoreMode::kJoint ? "joint" : "per-agent");
    out_->SetStringAttr("/", "rank", ToString(s_.conformal.rank));
    out_->SetStringAttr("/", "stop_rule", ToString(s_.stop_rule));
    out_->SetStringAttr("/", "iscp_first_calibration", ToString(s_.iscp_first_calibration));
    out_->SetStringAttr("/", "on_collision", ToString(s_.episode.on_collision));
    out_->SetDoubleAttr("/", "collision_distance", s_.episode.collision_distance);
    out_->SetIntArrayAttr("/", "calibrated_agents",
                         std::vector<int64_t>(calibrated_.begin(), calibrated_.end()));
    out_->SetStringAttr("/", "collision_unit", n_ > 2 ? "agent-episode" : "episode");
    std::string methods;
    for (auto [on, name] : {std::pair{s_.run_ncp, "ncp"}, std::pair{s_.run_bcp, "bcp"},
                            std::pair{s_.run_icp, "icp"}, std::pair{s_.run_iscp, "iscp"},
                            std::pair{s_.run_aci, kAciMethod}}) {
      if (on) methods += (methods.empty() ? "" : ",") + std::string(name);
    }
    out_->SetStringAttr("/", "methods", methods);
    std::string study;  // the γ study's methods, apart from `methods` (the paper's four)
    for (double gamma : s_.gamma_study) study += (study.empty() ? "" : ",") + GammaStudyName(gamma);
    out_->SetStringAttr("/", "gamma_study", study);
    out_->SetIntAttr("/", "min_iterations", s_.min_iterations);
  }

  void Finish(MethodResult m) {
    for (const IterationResult& row : m.rows) {
      const EvaluationMetrics& e = row.metrics;
      Log(fmt::format("{} r={}: {}collision {:.2f}%  success {:.2f}%  misdetection {}  "
                      "dev ego {:.2f} m / other {:.2f} m  nav {:.2f} s",
                      m.name, row.iteration,
                      row.iteration == 0 ? ""
                                         : fmt::format("K={} p={} dq={:.3f}  ", row.rank.k,
                                                       row.rank.p, row.delta_q),
                      e.collision, e.success,
                      std::isnan(e.misdetection) ? std::string("-")
                                                 : fmt::format("{:.2f}%", e.misdetection),
                      e.ego_deviation, e.other_deviation, e.nav_time));
    }
    result_.methods.push_back(std::move(m));
  }

  struct Copy {
    std::string file, src, dst;
  };

  const ProtocolSettings& s_;
  RunJournal& journal_;
  H5Output* out_;  // null but on rank 0
  const ProtocolObserver& obs_;
  const std::atomic<bool>* cancel_;
  Collective& ranks_;
  const int n_, h_;
  std::vector<int> cp_agents_, calibrated_;
  PredictorSettings bcp_;     // the BCP predictor, once trained (ICP's and ACI's)
  std::vector<Copy> copies_;  // journal units to copy into the run file, in protocol order
  ProtocolResult result_;
};

}  // namespace

EvaluationMetrics Evaluate(const std::vector<EpisodeSummary>& episodes, int num_agents,
                           int horizon, const std::vector<double>& q,
                           const std::vector<int>& calibrated_agents,
                           const std::vector<int>& cp_agents, bool per_agent_collisions) {
  EvaluationMetrics m;
  const int64_t e_count = static_cast<int64_t>(episodes.size());
  m.episodes = e_count;
  m.status_count.assign(kNumEpisodeStatus, 0);
  m.misdetection_step.assign(horizon, 0.0);
  if (e_count == 0) return m;
  int64_t coll_ep = 0, coll_agent = 0, succ = 0, nav_n = 0, other_n = 0;
  double nav = 0, dev_e = 0, dev_o = 0;
  std::vector<int64_t> miss(horizon, 0);
  for (const EpisodeSummary& e : episodes) {
    m.status_count[e.status] += 1;
    coll_ep += AnyCollided(e.collided.data(), num_agents);
    for (int i = 0; i < num_agents; ++i) coll_agent += e.collided[i] != 0;
    if (e.success) {
      ++succ;
      for (int i : cp_agents) {
        if (e.reached_goal[i]) {
          nav += e.nav_time[i];
          ++nav_n;
        }
      }
    }
    dev_e += e.deviation[0];
    for (int i = 1; i < num_agents; ++i) {
      dev_o += e.deviation[i];
      ++other_n;
    }
    for (int j : calibrated_agents) {
      for (int k = 0; k < horizon; ++k) {
        const size_t cell = static_cast<size_t>(j) * horizon + k;
        miss[k] += e.aci_missed.empty() ? e.scores[cell] > q[cell] + kMisdetectionTolerance
                                        : e.aci_missed[cell] != 0;
      }
    }
  }
  const double e_d = static_cast<double>(e_count);
  m.collision_episode = 100.0 * coll_ep / e_d;
  m.collision = per_agent_collisions ? 100.0 * coll_agent / (e_d * num_agents) : m.collision_episode;
  m.success = 100.0 * succ / e_d;
  m.nav_time = nav_n > 0 ? nav / nav_n : kNaN;
  m.ego_deviation = dev_e / e_d;
  m.other_deviation = other_n > 0 ? dev_o / other_n : kNaN;
  // With q = 0 every error is a "misdetection"; the paper prints "-" there.
  bool any_radius = !episodes[0].aci_missed.empty();  // ACI's radii are never all 0
  for (int j : calibrated_agents)
    for (int k = 0; k < horizon; ++k) any_radius |= q[static_cast<size_t>(j) * horizon + k] > 0;
  const double pairs = e_d * static_cast<double>(calibrated_agents.size());
  double all = 0;
  for (int k = 0; k < horizon; ++k) {
    m.misdetection_step[k] = any_radius && pairs > 0 ? 100.0 * miss[k] / pairs : kNaN;
    all += m.misdetection_step[k];
  }
  m.misdetection = all / horizon;
  return m;
}

ProtocolResult RunProtocol(const ProtocolSettings& settings, RunJournal& journal,
                           H5Output* output, const ProtocolObserver& observer,
                           const std::atomic<bool>* cancel, Collective* processes) {
  settings.Validate();
  Runner runner(settings, journal, output, observer, cancel, processes);
  return runner.Run();
}

}  // namespace endocp
