#include "engine/protocol.h"

#include <algorithm>
#include <cmath>
#include <limits>
#include <stdexcept>
#include <utility>

#include <fmt/format.h>

#include "calibration/wasserstein.h"
#include "common/stopwatch.h"
#include "engine/batch.h"
#include "engine/episode_set_reader.h"
#include "engine/h5_output.h"
#include "engine/journal.h"
#include "predictors/lstm_model.h"

namespace endocp {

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
  RequireIn(radius_cap, kRadiusCapBounds, "ProtocolSettings.radius_cap");
  if (!(run_ncp || run_bcp || run_icp || run_iscp))
    throw std::invalid_argument("no method selected");
  RequireIn(threads, kThreadsBounds, "ProtocolSettings.threads");
}

namespace {

constexpr double kNaN = std::numeric_limits<double>::quiet_NaN();

struct Cancelled {};

// A truth within this distance of the region counts as inside it. The LSTM's first
// predicted step is the exact kinematic step, so step-1 errors are floating-point rounding
// (~1e-15 m) and q_1 is of the same size; without a tolerance, "misdetection" at k = 1
// would compare rounding noise with rounding noise (docs/protocol.md).
constexpr double kMisdetectionTolerance = 1e-9;  // [m]

// A stable episode-set id from the set's name (FNV-1a), so every set draws its own
// scenarios whatever other sets a run contains. Test sets share one name: every method
// and iteration is tested on the same scenarios.
uint64_t SetId(const std::string& name) {
  uint64_t h = 1469598103934665603ull;
  for (unsigned char c : name) h = (h ^ c) * 1099511628211ull;
  return h;
}
constexpr char kTestScenarios[] = "test";

// Forwards every episode to the HDF5 set and keeps what the protocol needs in memory:
// the per-episode summary (a few hundred bytes) and, for training sets, the states.
class CollectingWriter final : public EpisodeSetWriter {
 public:
  CollectingWriter(EpisodeSetWriter& inner, bool keep_states) : inner_(inner), keep_(keep_states) {}
  void Append(const EpisodeRecord& r) override {
    inner_.Append(r);
    const size_t n = static_cast<size_t>(r.num_agents), nh = n * r.horizon;
    EpisodeSummary s;
    s.status = static_cast<int8_t>(r.status);
    s.success = r.success;
    s.collided.assign(r.collided.begin(), r.collided.begin() + n);
    s.reached_goal.assign(r.reached_goal.begin(), r.reached_goal.begin() + n);
    s.nav_time.assign(r.nav_time.begin(), r.nav_time.begin() + n);
    s.deviation.assign(r.deviation.begin(), r.deviation.begin() + n);
    s.scores.assign(r.scores.begin(), r.scores.begin() + nh);
    summaries.push_back(std::move(s));
    if (keep_) {
      Trajectory t;
      t.num_agents = r.num_agents;
      t.num_rows = r.num_rows;
      t.state.assign(r.state.begin(), r.state.begin() + static_cast<size_t>(r.num_rows) * n * 4);
      trajectories.push_back(std::move(t));
    }
  }
  void Finish() override { inner_.Finish(); }
  int64_t num_episodes() const override { return inner_.num_episodes(); }

  std::vector<EpisodeSummary> summaries;
  std::vector<Trajectory> trajectories;

 private:
  EpisodeSetWriter& inner_;
  bool keep_;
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

class Runner {
 public:
  Runner(const ProtocolSettings& s, RunJournal& journal, H5Output& out,
         const ProtocolObserver& obs, const std::atomic<bool>* cancel)
      : s_(s), journal_(journal), out_(out), obs_(obs), cancel_(cancel), n_(s.episode.num_agents()),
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
      const std::vector<double> zero(static_cast<size_t>(n_) * h_, 0.0);
      PredictorSettings cv;  // constant velocity: the predictor before anything is learned
      if (s_.run_ncp || s_.run_bcp || s_.run_icp) {
        SetData tune = RunSet("bcp/tune", zero, false, cv, s_.tune_episodes, false, true,
                              "D_tune^BCP: pi(0), constant-velocity predictions");
        const PredictorSettings bcp = Train("bcp", {&tune});
        IterationResult row0 = Row0(zero, RunSet("ncp/test", zero, false, bcp, s_.test_episodes,
                                                 true, false, "test: pi(0), BCP predictor"));
        if (s_.run_ncp) Finish(MethodResult{"ncp", 1.0, {row0}, -1, 0});
        if (s_.run_bcp) RunBcp(row0, bcp);
        if (s_.run_icp) RunIcp(row0, bcp);
      }
      if (s_.run_iscp) RunIscp(cv);
      Assemble();
    } catch (const Cancelled&) {
      result_.cancelled = true;
    }
    result_.wall_time_s = clock.Seconds();
    return std::move(result_);
  }

 private:
  // ------------------------------------------------------------------ methods

  void RunBcp(const IterationResult& row0, const PredictorSettings& bcp) {
    MethodResult m{"bcp", 1.0, {row0}, -1, 1};
    SetData cal = RunSet("bcp/cal", row0.q, false, bcp, s_.cal_episodes, false, false,
                         "D_cal^BCP: pi(0), BCP predictor");
    const Calibration c = Calibrate(cal);
    IterationResult row = Smoothed(m.rows.back(), c, 1.0, {}, {});
    row.iteration = 1;
    row.test_set = "";
    Test("bcp/test", bcp, false, row);
    m.rows.push_back(std::move(row));
    Finish(std::move(m));
  }

  void RunIcp(const IterationResult& row0, const PredictorSettings& bcp) {
    Iterate("icp", s_.gamma_icp, row0, [&](int r, const IterationResult& prev) {
      SetData cal = RunSet(fmt::format("icp/iter_{}/cal", r), prev.q, false, bcp,
                           s_.iteration_cal, false, false,
                           fmt::format("ICP D_cal^({}): pi(q^({})), BCP predictor", r, r - 1));
      return std::make_pair(std::move(cal), bcp);
    });
  }

  void RunIscp(const PredictorSettings& cv) {
    const std::vector<double> zero(static_cast<size_t>(n_) * h_, 0.0);
    // Iteration 0: the agents ignore each other (no collision constraints at all).
    std::vector<SetData> tune;
    tune.push_back(RunSet("iscp/iter_0/tune", zero, true, cv, s_.iteration_tune, false, true,
                          "ISCP training data, iteration 0: agents ignore each other"));
    IterationResult row0 = Row0(zero, RunSet("iscp/iter_0/test", zero, true, cv, s_.test_episodes,
                                             true, false, "test: agents ignore each other"));
    PredictorSettings current = cv;
    Iterate("iscp", s_.gamma_iscp, row0, [&](int r, const IterationResult& prev) {
      if (r >= 2) {
        // Training data of this iteration: the policy deployed at row r − 1.
        tune.push_back(RunSet(fmt::format("iscp/iter_{}/tune", r - 1), prev.q, false, current,
                              s_.iteration_tune, false, true,
                              fmt::format("ISCP training data: pi(q^({})), predictor {}", r - 1,
                                          r - 1)));
      }
      std::vector<const SetData*> data;
      for (const SetData& d : tune) data.push_back(&d);
      current = Train(fmt::format("iscp_{}", r), data);
      SetData cal = RunSet(fmt::format("iscp/iter_{}/cal", r), prev.q, r == 1, current,
                           s_.iteration_cal, false, false,
                           fmt::format("ISCP D_cal^({}): {}, predictor {}", r,
                                       r == 1 ? "agents ignore each other"
                                              : fmt::format("pi(q^({}))", r - 1),
                                       r));
      return std::make_pair(std::move(cal), current);
    });
  }

  // Algorithm 1 from row 0: collect (callback), calibrate, smooth, test, until Δq ≤ φ
  // (plus extra_iterations) or the cap.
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
      Test(fmt::format("{}/iter_{}/test", name, r), predictor, false, row);
      if (m.stop_iteration < 0 && row.delta_q <= s_.phi) m.stop_iteration = r;
      m.rows.push_back(std::move(row));
      prev_scores = std::move(scores);
      const bool stopped = m.stop_iteration >= 0;
      if ((stopped && r >= m.stop_iteration + s_.extra_iterations) ||
          (!stopped && r >= s_.max_iterations))
        break;
    }
    m.final_iteration = m.stop_iteration >= 0 ? m.stop_iteration : m.rows.back().iteration;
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
      row.w1_norm = 0.0;
      const size_t nh = static_cast<size_t>(n_) * h_;
      const size_t ka = prev_scores.size() / nh, kb = scores.size() / nh;
      std::vector<double> a(ka), b(kb);
      for (int j : calibrated_) {
        double sq = 0.0;
        for (int s = 0; s < h_; ++s) {
          const size_t cell = static_cast<size_t>(j) * h_ + s;
          for (size_t e = 0; e < ka; ++e) a[e] = prev_scores[e * nh + cell];
          for (size_t e = 0; e < kb; ++e) b[e] = scores[e * nh + cell];
          const double w = EmpiricalWasserstein1(a, b);
          row.w1[cell] = w;
          sq += w * w;
        }
        row.w1_norm = std::max(row.w1_norm, std::sqrt(sq));
      }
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

  void Test(const std::string& name, const PredictorSettings& predictor, bool ignore_others,
            IterationResult& row) {
    const SetData test = RunSet(name, row.q, ignore_others, predictor, s_.test_episodes, true,
                                false, fmt::format("test: pi(q^({}))", row.iteration));
    row.test_set = test.path;
    row.metrics = EvaluateSet(test, row.q);
  }

  EvaluationMetrics EvaluateSet(const SetData& set, const std::vector<double>& q) const {
    return Evaluate(set.episodes, n_, h_, q, calibrated_, cp_agents_, n_ > 2);
  }

  SetData RunSet(const std::string& name, const std::vector<double>& q, bool ignore_others,
                 const PredictorSettings& predictor, int64_t count, bool test, bool keep_states,
                 const std::string& description) {
    EpisodeSettings es = s_.episode;
    es.q = q;
    es.ignore_others = ignore_others;
    es.set_id = SetId(test ? kTestScenarios : name);
    EpisodeSetInfo info;
    info.num_agents = n_;
    info.horizon = h_;
    info.dt = es.mpc.model.dt;
    info.q = q;
    for (int i = 0; i < n_; ++i) info.uses_cp.push_back(es.UsesCp(i) ? 1 : 0);
    info.description = description;
    SetData data;
    data.path = "/sets/" + name;
    const std::string unit = "set." + UnitName(name);
    const std::string file = journal_.UnitPath(unit);
    copies_.push_back({file, "/set", data.path});
    if (journal_.Has(unit)) return ReadSet(file, std::move(data), keep_states);
    std::unique_ptr<H5Output> part = H5Output::Create(file, s_.storage);
    std::unique_ptr<EpisodeSetWriter> writer = part->BeginSet("/set", info);
    CollectingWriter tee(*writer, keep_states);
    BatchSettings batch;
    batch.num_episodes = count;
    batch.threads = s_.threads;
    if (obs_.begin) obs_.begin(name, count);
    const BatchResult r = RunBatch(
        es, s_.solver, predictor, batch, &tee,
        [&](int64_t done, int64_t total, const AggregateMetrics& m) {
          if (obs_.progress)
            obs_.progress(done, total, fmt::format("collision {:.1f}%  success {:.1f}%",
                                                   100 * m.CollisionRate(), 100 * m.SuccessRate()));
        },
        cancel_);
    if (obs_.end) obs_.end();
    if (r.cancelled) throw Cancelled{};  // `part` is destroyed uncommitted: nothing is left
    tee.Finish();
    part->Commit();
    result_.episodes_simulated += r.episodes_done;
    data.episodes = std::move(tee.summaries);
    data.trajectories = std::move(tee.trajectories);
    return data;
  }

  // A set the journal already holds, read back episode by episode.
  SetData ReadSet(const std::string& file, SetData data, bool keep_states) {
    std::unique_ptr<EpisodeSetReader> reader = EpisodeSetReader::Open(file, "/set");
    EpisodeRecord rec;
    struct Null final : EpisodeSetWriter {
      void Append(const EpisodeRecord&) override {}
      void Finish() override {}
      int64_t num_episodes() const override { return 0; }
    } null;
    CollectingWriter tee(null, keep_states);
    for (int64_t e = 0; e < reader->summary().num_episodes; ++e) {
      reader->ReadEpisode(e, rec);
      tee.Append(rec);
    }
    data.episodes = std::move(tee.summaries);
    data.trajectories = std::move(tee.trajectories);
    ++result_.units_resumed;
    Log(fmt::format("  {}: {} episodes read back from the journal", data.path, data.episodes.size()));
    return data;
  }

  static std::string UnitName(std::string name) {
    for (char& c : name)
      if (c == '/') c = '.';
    return name;
  }

  PredictorSettings Train(const std::string& name, const std::vector<const SetData*>& sets) {
    const std::string unit = "predictor." + name;
    const std::string file = journal_.UnitPath(unit);
    const std::string group = "/predictors/" + name;
    copies_.push_back({file, "/model", group});
    PredictorSettings p;
    p.kind = PredictorKind::kLstm;
    if (journal_.Has(unit)) {
      p.lstm_model = LoadLstmModel(file, "/model");
      ++result_.units_resumed;
      Log(fmt::format("  predictor {}: read back from the journal", name));
      return p;
    }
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
        {}, cancel_);
    if (obs_.end) obs_.end();
    if (r.cancelled) throw Cancelled{};
    const double secs = clock.Seconds();
    result_.training_time_s += secs;
    r.model->training_info = fmt::format(
        "endocp reproduce: predictor {} trained on {} episodes; seed {}; best epoch {} of {}, "
        "validation loss {} m^2",
        name, count, ts.seed, r.best_epoch, r.epochs.size(), r.best_validation_loss);
    std::unique_ptr<H5Output> part = H5Output::Create(file, s_.storage);
    part->WithGroup("/model", [&](int64_t id) { WriteLstmModel(*r.model, id, file + ":/model"); });
    part->Commit();
    Log(fmt::format("  predictor {}: {} episodes, {} epochs (best {}), validation loss {:.5f} m^2, "
                    "{:.1f} s",
                    name, count, r.epochs.size(), r.best_epoch, r.best_validation_loss, secs));
    p.lstm_model = r.model;
    return p;
  }

  // ------------------------------------------------------------------ output

  void Log(const std::string& line) const {
    if (obs_.log) obs_.log(line);
  }

  // The run file, in one pass: root attributes, every unit in the order the protocol made
  // it, then the methods.
  void Assemble() {
    WriteRootAttributes();
    for (const Copy& c : copies_) out_.CopyGroup(c.file, c.src, c.dst);
    for (const MethodResult& m : result_.methods) WriteMethod(m);
  }

  void WriteRootAttributes() {
    out_.SetStringAttr("/", "format", "endocp-run");
    out_.SetIntAttr("/", "num_agents", n_);
    out_.SetIntAttr("/", "horizon", h_);
    out_.SetDoubleAttr("/", "epsilon", s_.conformal.epsilon);
    out_.SetDoubleAttr("/", "delta", s_.conformal.delta);
    out_.SetDoubleAttr("/", "phi", s_.phi);
    out_.SetStringAttr("/", "score_mode", s_.score_mode == ScoreMode::kJoint ? "joint" : "per-agent");
    out_.SetIntArrayAttr("/", "calibrated_agents",
                         std::vector<int64_t>(calibrated_.begin(), calibrated_.end()));
    out_.SetStringAttr("/", "collision_unit", n_ > 2 ? "agent-episode" : "episode");
    std::string methods;
    for (auto [on, name] : {std::pair{s_.run_ncp, "ncp"}, std::pair{s_.run_bcp, "bcp"},
                            std::pair{s_.run_icp, "icp"}, std::pair{s_.run_iscp, "iscp"}}) {
      if (on) methods += (methods.empty() ? "" : ",") + std::string(name);
    }
    out_.SetStringAttr("/", "methods", methods);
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

  void WriteMethod(const MethodResult& m) {
    const std::string g = "/methods/" + m.name;
    const int64_t rows = static_cast<int64_t>(m.rows.size()), n = n_, h = h_;
    std::vector<double> q, q_hat, w1, dq, w1n, contraction, eps;
    std::vector<int64_t> rk, rv, rp;
    std::vector<std::string> test;
    std::vector<double> coll, coll_ep, succ, nav, dev_e, dev_o, mis, mis_step;
    std::vector<int64_t> episodes, status;
    for (const IterationResult& r : m.rows) {
      q.insert(q.end(), r.q.begin(), r.q.end());
      q_hat.insert(q_hat.end(), r.q_hat.begin(), r.q_hat.end());
      w1.insert(w1.end(), r.w1.begin(), r.w1.end());
      dq.push_back(r.delta_q);
      w1n.push_back(r.w1_norm);
      contraction.push_back(r.contraction);
      rk.push_back(r.rank.k);
      rv.push_back(r.rank.v);
      rp.push_back(r.rank.p);
      eps.push_back(r.rank.epsilon_effective);
      test.push_back(r.test_set);
      const EvaluationMetrics& e = r.metrics;
      coll.push_back(e.collision);
      coll_ep.push_back(e.collision_episode);
      succ.push_back(e.success);
      nav.push_back(e.nav_time);
      dev_e.push_back(e.ego_deviation);
      dev_o.push_back(e.other_deviation);
      mis.push_back(e.misdetection);
      mis_step.insert(mis_step.end(), e.misdetection_step.begin(), e.misdetection_step.end());
      episodes.push_back(e.episodes);
      status.insert(status.end(), e.status_count.begin(), e.status_count.end());
    }
    out_.SetDoubleAttr(g, "gamma", m.gamma);
    out_.SetIntAttr(g, "iterations", rows - 1);
    out_.SetIntAttr(g, "stop_iteration", m.stop_iteration);
    out_.SetIntAttr(g, "final_iteration", m.final_iteration);
    out_.WriteDoubles(g + "/q", {rows, n, h}, q);
    out_.WriteDoubles(g + "/q_hat", {rows, n, h}, q_hat);
    out_.WriteDoubles(g + "/w1", {rows, n, h}, w1);
    out_.WriteDoubles(g + "/delta_q", {rows}, dq);
    out_.WriteDoubles(g + "/w1_norm", {rows}, w1n);
    out_.WriteDoubles(g + "/contraction", {rows}, contraction);
    out_.WriteInts(g + "/rank_k", {rows}, rk);
    out_.WriteInts(g + "/rank_v", {rows}, rv);
    out_.WriteInts(g + "/rank_p", {rows}, rp);
    out_.WriteDoubles(g + "/eps_effective", {rows}, eps);
    out_.WriteStrings(g + "/test_set", test);
    const std::string mg = g + "/metrics";
    out_.WriteDoubles(mg + "/collision", {rows}, coll);
    out_.WriteDoubles(mg + "/collision_episode", {rows}, coll_ep);
    out_.WriteDoubles(mg + "/success", {rows}, succ);
    out_.WriteDoubles(mg + "/nav_time", {rows}, nav);
    out_.WriteDoubles(mg + "/ego_deviation", {rows}, dev_e);
    out_.WriteDoubles(mg + "/other_deviation", {rows}, dev_o);
    out_.WriteDoubles(mg + "/misdetection", {rows}, mis);
    out_.WriteDoubles(mg + "/misdetection_step", {rows, h}, mis_step);
    out_.WriteInts(mg + "/episodes", {rows}, episodes);
    out_.WriteInts(mg + "/status_count", {rows, kNumEpisodeStatus}, status);
  }

  struct Copy {
    std::string file, src, dst;
  };

  const ProtocolSettings& s_;
  RunJournal& journal_;
  H5Output& out_;
  const ProtocolObserver& obs_;
  const std::atomic<bool>* cancel_;
  const int n_, h_;
  std::vector<int> cp_agents_, calibrated_;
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
    coll_ep += e.status == static_cast<int8_t>(EpisodeStatus::kCollision);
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
        miss[k] += e.scores[cell] > q[cell] + kMisdetectionTolerance;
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
  bool any_radius = false;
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
                           H5Output& output, const ProtocolObserver& observer,
                           const std::atomic<bool>* cancel) {
  settings.Validate();
  Runner runner(settings, journal, output, observer, cancel);
  return runner.Run();
}

}  // namespace endocp
