// endocp reproduce: the paper's protocol end to end (engine/protocol.h), its tables beside
// the published ones, and the figures (tools/report/endocp_report.py).
#include <algorithm>
#include <cmath>
#include <cstdlib>
#include <memory>

#include <fmt/format.h>

#include "common/stopwatch.h"
#include "engine/h5_output.h"
#include "engine/journal.h"
#include "engine/protocol.h"
#include "engine/seed_study.h"
#include "tools/endocp/console.h"
#include "tools/endocp/commands.h"
#include "tools/endocp/config_file.h"
#include "tools/endocp/config_registry.h"
#include "tools/endocp/output_mode.h"
#include "tools/endocp/paper_tables.h"
#include "tools/endocp/processes.h"
#include "tools/endocp/progress.h"
#include "tools/endocp/report_tool.h"
#include "tools/endocp/seed_tables.h"
#include "tools/endocp/shared_options.h"
#include "tools/endocp/summary_json.h"

namespace endocp::cli {
namespace {

// The protocol's methods, in the order they run, and the flag that selects each.
struct Method {
  const char* name;
  bool ProtocolSettings::*run;
};
constexpr Method kMethods[] = {{"ncp", &ProtocolSettings::run_ncp},
                               {"bcp", &ProtocolSettings::run_bcp},
                               {"icp", &ProtocolSettings::run_icp},
                               {"iscp", &ProtocolSettings::run_iscp},
                               {kAciMethod, &ProtocolSettings::run_aci}};

// The names of the methods `s` selects; all of them with `selected_only` = false.
std::vector<std::string> MethodNames(const ProtocolSettings& s, bool selected_only = true) {
  std::vector<std::string> names;
  for (const Method& m : kMethods)
    if (!selected_only || s.*m.run) names.push_back(m.name);
  return names;
}

// What `reproduce` runs: the protocol's settings, which most options bind to, and the
// inputs that only the command line has.
struct ReproduceOptions {
  // All but the run_* flags (from --methods), episode.q (zeros: the protocol sets q per set)
  // and train.horizon (the episode's H).
  ProtocolSettings protocol;
  std::vector<std::string> methods = MethodNames(ProtocolSettings{});
  std::string out = "reproduce.h5";
  std::string report_dir;  // empty = <out stem>_report
  bool no_report = false;
  std::string python;      // empty = $ENDOCP_PYTHON, else python3 on PATH
  bool no_progress = false;
  OutputSettings output;
  bool no_checksum = false;  // protocol.storage.checksum = !no_checksum
  bool resume = false;
  bool print_config = false;
  std::vector<std::string> seeds;  // --seeds lists; empty = one run with --seed
};

PaperMetrics Ours(const EvaluationMetrics& m) {
  return {m.collision, m.ego_deviation, m.other_deviation, m.misdetection, m.nav_time, m.success};
}

void MetricsHeader(const std::string& first, bool paper) {
  const int w = paper ? 17 : 9;
  fmt::print("  {:<8}{:>{w}}{:>{w}}{:>{w}}{:>{w}}{:>{w}}{:>{w}}\n", first, "Collision %",
             "Dev. ego m", "Dev. other m", "Misdet. %", "Nav time s", "Success %", fmt::arg("w", w));
}

// One table row; with `paper_columns` every cell is "ours | paper", the paper's part blank
// when it has no such row (`p` null).
void MetricsRow(const std::string& first, const PaperMetrics& o, const PaperMetrics* p,
                bool paper_columns) {
  auto cell = [&](double ours, double PaperMetrics::*field) {
    if (!paper_columns) return fmt::format("{:>7}", TableCell(ours, 2));
    return fmt::format("{:>7} | {:<7}", TableCell(ours, 2), p ? TableCell(p->*field, 2) : "");
  };
  const int w = paper_columns ? 17 : 9;
  fmt::print("  {:<8}{:>{w}}{:>{w}}{:>{w}}{:>{w}}{:>{w}}{:>{w}}\n", first,
             cell(o.collision, &PaperMetrics::collision),
             cell(o.ego_deviation, &PaperMetrics::ego_deviation),
             cell(o.other_deviation, &PaperMetrics::other_deviation),
             cell(o.misdetection, &PaperMetrics::misdetection),
             cell(o.nav_time, &PaperMetrics::nav_time), cell(o.success, &PaperMetrics::success),
             fmt::arg("w", w));
}

const MethodResult* Find(const ProtocolResult& r, const std::string& name) {
  for (const MethodResult& m : r.methods)
    if (m.name == name) return &m;
  return nullptr;
}

std::string StopText(int r) { return r >= 0 ? std::to_string(r) : "never"; }

// Where each reading of the stop rule holds first among the rows run.
std::string StopRulesText(const MethodResult& m) {
  return fmt::format("||q_hat^(r) - q^(r-1)|| <= phi first at r = {}, ||q^(r) - q^(r-1)|| <= phi "
                     "at r = {}",
                     StopText(m.stop_iteration_qhat), StopText(m.stop_iteration_q));
}

void PrintTables(const ProtocolResult& r, const ReproduceOptions& o) {
  const PaperTables* paper = PaperTablesFor(r.num_agents);
  const bool have = paper != nullptr;
  const std::string unit = r.num_agents > 2 ? "collision and misdetection per (episode, agent)"
                                            : "every rate per test episode";
  fmt::print("\nPerformance metrics comparison for {} agents ({} test episodes; {}){}\n",
             r.num_agents, o.protocol.test_episodes, unit, have ? "; ours | paper" : "");
  MetricsHeader("Method", have);
  bool beyond = false;
  for (const MethodResult& m : r.methods) {
    const IterationResult& row = m.rows[m.final_iteration];
    MetricsRow(m.name == "icp" || m.name == "iscp"
                   ? fmt::format("{} r={}", UpperName(m.name), m.final_iteration)
                   : MethodLabel(m.name),
               Ours(row.metrics), PaperComparisonRow(paper, m.name), have);
    beyond |= !InPaper(m.name);
  }
  if (beyond) fmt::print("{}\n", kBeyondPaperNote);

  for (const char* name : {"icp", "iscp"}) {
    const MethodResult* m = Find(r, name);
    if (m == nullptr) continue;
    const std::vector<PaperIterationRow>* prow =
        have ? (std::string(name) == "icp" ? &paper->icp : &paper->iscp) : nullptr;
    const std::vector<PaperStepRow>* psteps =
        have ? (std::string(name) == "icp" ? &paper->icp_steps : &paper->iscp_steps) : nullptr;
    fmt::print("\nPerformance metrics over iterations of the {} framework (gamma = {}; stop at "
               "r = {} by the {} rule; {}){}\n",
               UpperName(name), m->gamma, StopText(m->stop_iteration), ToString(o.protocol.stop_rule),
               StopRulesText(*m), have ? "; ours | paper" : "");
    MetricsHeader("r", have);
    for (const IterationResult& row : m->rows) {
      const PaperMetrics* p = nullptr;
      if (prow) {
        for (const PaperIterationRow& pr : *prow)
          if (pr.iteration == row.iteration) p = &pr.metrics;
      }
      MetricsRow(std::to_string(row.iteration), Ours(row.metrics), p, have);
    }

    fmt::print("\nMisdetection rate (%) of {} over the H = {} prediction steps{}\n", UpperName(name),
               r.horizon, have ? " (paper row below ours)" : "");
    std::string head = fmt::format("  {:<9}{:>7}", "r", "All");
    for (int k = 1; k <= r.horizon; ++k) head += fmt::format("{:>7}", fmt::format("k={}", k));
    fmt::print("{}\n", head);
    for (const IterationResult& row : m->rows) {
      if (row.iteration == 0) continue;
      std::string line = fmt::format("  {:<9}{:>7}", row.iteration, TableCell(row.metrics.misdetection, 2));
      for (double v : row.metrics.misdetection_step) line += fmt::format("{:>7}", TableCell(v, 2));
      fmt::print("{}\n", line);
      if (psteps) {
        for (const PaperStepRow& ps : *psteps) {
          if (ps.iteration != row.iteration) continue;
          std::string pl = fmt::format("  {:<9}{:>7}", "  paper", TableCell(ps.all_steps, 2));
          for (double v : ps.step) pl += fmt::format("{:>7}", TableCell(v, 2));
          fmt::print("{}\n", pl);
        }
      }
    }
  }

  fmt::print("\nConvergence (beyond the paper): dq = ||q_hat^(r) - q^(r-1)||, W1 = max_j "
             "||W1(U^(r)_j, U^(r-1)_j)||_2 over steps,\nratio = dq^(r) / dq^(r-1) (an empirical "
             "estimate of L_MPC * L_CP); K, p, eps' of the order statistic\n");
  fmt::print("  {:<6}{:>4}{:>10}{:>10}{:>10}{:>7}{:>7}{:>9}   q_k (k = 1, H/2, H) of each calibrated agent\n",
             "method", "r", "dq", "W1", "ratio", "K", "p", "eps'");
  for (const MethodResult& m : r.methods) {
    for (const IterationResult& row : m.rows) {
      if (row.iteration == 0) continue;
      std::string qs;
      for (int j : r.calibrated_agents) {
        const double* q = &row.q[static_cast<size_t>(j) * r.horizon];
        qs += fmt::format("  j={}: {} {} {}", j, TableCell(q[0], 2), TableCell(q[r.horizon / 2 - (r.horizon > 1)], 2),
                          TableCell(q[r.horizon - 1], 2));
      }
      fmt::print("  {:<6}{:>4}{:>10}{:>10}{:>10}{:>7}{:>7}{:>9}{}\n", m.name, row.iteration,
                 TableCell(row.delta_q, 3), TableCell(row.w1_norm, 3), TableCell(row.contraction, 2), row.rank.k,
                 row.rank.p, TableCell(row.rank.epsilon_effective, 4), qs);
    }
  }
}

// The γ study (configs/paper-3agent-gamma.toml): per γ, every row's Δq, metrics and radii.
// The paper shows this study as figures only, so there is no paper column.
void PrintGammaStudy(const ProtocolResult& r) {
  for (const MethodResult& m : r.methods) {
    if (m.name.rfind("icp_gamma_", 0) != 0) continue;
    fmt::print("\nGamma study: ICP with gamma = {} (run to r = {}; {})\n", m.gamma,
               m.rows.back().iteration, StopRulesText(m));
    fmt::print("  {:>3}{:>9}{:>11}{:>10}{:>10}{:>9}   q_k (k = 1, H/2, H) of each calibrated agent\n",
               "r", "dq", "Misdet. %", "Coll. %", "Succ. %", "Dev. m");
    for (const IterationResult& row : m.rows) {
      std::string qs;
      for (int j : r.calibrated_agents) {
        const double* q = &row.q[static_cast<size_t>(j) * r.horizon];
        qs += fmt::format("  j={}: {} {} {}", j, TableCell(q[0], 2),
                          TableCell(q[r.horizon / 2 - (r.horizon > 1)], 2), TableCell(q[r.horizon - 1], 2));
      }
      fmt::print("  {:>3}{:>9}{:>11}{:>10}{:>10}{:>9}{}\n", row.iteration, TableCell(row.delta_q, 3),
                 TableCell(row.metrics.misdetection, 2), TableCell(row.metrics.collision, 2),
                 TableCell(row.metrics.success, 2), TableCell(row.metrics.ego_deviation, 2), qs);
    }
  }
}

// Runs the report tool when the chosen Python has h5py, numpy and matplotlib; otherwise
// says in one line what is missing and how to draw the figures later.
void RunReport(const std::string& run, const std::string& dir, const std::string& python_flag) {
  const std::string script = FindDataFile("report/endocp_report.py");
  if (script.empty()) {
    fmt::print("\nfigures: skipped: the report tool (share/endocp/report/endocp_report.py beside "
               "this binary) is missing\n");
    return;
  }
  const PythonChoice python = FindReportPython(python_flag, std::getenv("ENDOCP_PYTHON"),
                                               std::getenv("PATH"));
  const std::string manual =
      fmt::format("{} {} {} --out {}", python.path.empty() ? "python3" : python.path, script, run, dir);
  if (python.path.empty()) {
    fmt::print("\nfigures: skipped: {}; to draw them later run: {}\n", python.error, manual);
    return;
  }
  const std::string& missing = python.missing;
  if (!missing.empty()) {
    fmt::print("\nfigures: skipped: {} (from {}) cannot import {} (apt-get install python3-{}, or "
               "choose another Python with --python or ENDOCP_PYTHON); to draw them later run: {}\n",
               python.path, python.source, missing, missing, manual);
    return;
  }
  if (python.fallback) PrintErr("endocp reproduce: note: drawing with {}\n", python.source);
  fmt::print("\nfigures: {}\n", dir);
  std::fflush(stdout);
  if (RunProgram({python.path, script, run, "--out", dir, "--quiet"}) != 0)
    fmt::print("figures: the report tool failed; run it by hand to see why:\n  {}\n", manual);
}

// The agents' use of CP: who uses it, ε, δ, the rank rule and the score.
void BindConformal(ConfigRegistry& reg, ProtocolSettings& ps) {
  reg.AddFlag("others-use-q", ps.episode.others_use_q,
               "Agents 1..N-1 also plan with conformal radii (the paper's 3-agent setup); "
               "default: only the ego does");
  reg.Add("eps", ps.conformal.epsilon, ConformalSettings::kProbabilityBounds,
           "Target misdetection probability epsilon");
  reg.Add("delta", ps.conformal.delta, ConformalSettings::kProbabilityBounds,
           "Probability delta that a calibration set is unlucky (Beta adjustment)");
  RegisterRankOption(reg, ps.conformal.rank);
  reg.AddChoice("score", ps.score_mode, {ScoreMode::kPerAgent, ScoreMode::kJoint},
                 "Radii per predicted agent (per-agent) or one set for all (joint)");
}

// The episode budgets of the methods.
void BindBudgets(ConfigRegistry& reg, ProtocolSettings& ps) {
  using Protocol = ProtocolSettings;
  reg.Add("tune-episodes", ps.tune_episodes, Protocol::kEpisodeCountBounds,
           "|D_tune^BCP|: episodes the BCP/ICP predictor is trained on");
  reg.Add("cal-episodes", ps.cal_episodes, Protocol::kEpisodeCountBounds,
           "|D_cal^BCP|: BCP's calibration episodes");
  reg.Add("iteration-cal", ps.iteration_cal, Protocol::kEpisodeCountBounds,
           "K: calibration episodes per ICP/ISCP iteration");
  reg.Add("iteration-tune", ps.iteration_tune, Protocol::kEpisodeCountBounds,
           "K_tune: training episodes added per ISCP iteration");
  reg.Add("test-episodes", ps.test_episodes, Protocol::kEpisodeCountBounds,
           "Test episodes of every evaluation (the same scenarios for every method and "
           "iteration)");
}

// Algorithm 1: smoothing, stopping, the iteration caps and the γ study.
void BindIteration(ConfigRegistry& reg, ProtocolSettings& ps) {
  using Protocol = ProtocolSettings;
  reg.Add("gamma-icp", ps.gamma_icp, Protocol::kGammaBounds, "Smoothing gamma of ICP");
  reg.Add("gamma-iscp", ps.gamma_iscp, Protocol::kGammaBounds, "Smoothing gamma of ISCP");
  reg.Add("phi", ps.phi, Protocol::kPhiBounds, "Stop when dq <= phi [m]");
  reg.AddChoice("stop-rule", ps.stop_rule, {StopRule::kQHat, StopRule::kQ},
                 "What dq is: qhat = ||q_hat^(r) - q^(r-1)||, Algorithm 1's dq (the default); q "
                 "= ||q^(r) - q^(r-1)||, the paper's convergence equation (= gamma times the "
                 "former unless radii are capped, so it stops no later). The run file and the "
                 "tables give the iteration at which each rule stops");
  reg.AddChoice("iscp-first-calibration", ps.iscp_first_calibration,
                 {IscpFirstCalibration::kIgnore, IscpFirstCalibration::kInteractive},
                 "The policy of ISCP's r = 1 calibration set. Algorithm 1 collects D_cal^(r) "
                 "with pi(q^(r-1)), and ISCP's iteration 0 is 'agents ignoring other agents': "
                 "ignore = the agents ignore each other (the default, q^(0)'s policy as iteration "
                 "0 runs it); interactive = pi(0), the agents avoid each other's predictions");
  reg.Add("max-iterations", ps.max_iterations, Protocol::kMaxIterationsBounds,
           "Iteration cap of ICP and ISCP when dq never reaches phi");
  reg.Add("extra-iterations", ps.extra_iterations, Protocol::kExtraIterationsBounds,
           "Iterations to run past the stop (the paper's gamma study); the tables still "
           "report the stop");
  reg.Add("min-iterations", ps.min_iterations, Protocol::kMinIterationsBounds,
           "Run at least this many iterations whatever dq says (with max-iterations equal to "
           "it: a fixed number, as the paper's gamma study runs past its stop); 0 = stop by "
           "the rule alone");
  reg.Add("gamma-study", ps.gamma_study,
           "The paper's gamma study: run ICP once more for each smoothing gamma listed, in "
           "(0, 1], as method icp_gamma_<gamma> with the BCP predictor and ICP's row 0; "
           "printed as its own tables (configs/paper-3agent-gamma.toml)");
  reg.Add("radius-cap", ps.radius_cap, Protocol::kRadiusCapBounds,
           "Deployed radius when a calibration set is too small for (eps, delta) and q_hat = "
           "inf [m]");
}

// Which methods run, and ACI's online radii.
void BindMethods(ConfigRegistry& reg, ReproduceOptions& o) {
  ProtocolSettings& ps = o.protocol;
  reg.Add("methods", o.methods, "Methods to run, any of ncp bcp icp iscp aci (aci: the online "
           "baseline beyond the paper; the gamma study's runs come in addition)")
      ->check(CLI::IsMember(MethodNames(ps, false)));
  reg.Add("aci-eta", ps.aci.learning_rate, AciSettings::kLearningRateBounds,
           "Method aci: learning rate eta of alpha <- alpha + eta (eps - err) per (agent j, "
           "step k)");
  reg.Add("aci-window", ps.aci.window, AciSettings::kWindowBounds,
           "Method aci: the most recent k-step errors whose quantile is the radius");
  reg.Add("aci-cap", ps.aci.radius_cap, AciSettings::kRadiusCapBounds,
           "Method aci: radius [m] before any error is observed or while alpha <= 0");
}

// Threads, the run file, its figures, the seeds and the journal.
void BindFiles(ConfigRegistry& reg, ReproduceOptions& o) {
  ProtocolSettings& ps = o.protocol;
  using Protocol = ProtocolSettings;
  reg.Add("threads", ps.threads, Protocol::kThreadsBounds,
           "Worker threads; 0 = all cores, at most 4 x the usable cores (results do not depend on it)", false);
  reg.Add("out", o.out, "Run file (HDF5); written to a temporary name, renamed when complete",
           false);
  reg.Add("deflate", ps.storage.deflate_level, H5Settings::kDeflateLevelBounds,
           "HDF5 gzip level 0..9", true);
  RegisterChecksumOption(reg, o.no_checksum);
  reg.Add("report-dir", o.report_dir, "Directory for the figures; empty = <out without .h5>_report",
           false);
  reg.AddFlag("no-report", o.no_report, "Do not draw the figures", false);
  reg.Add("python", o.python,
           "Python interpreter for the figures (needs h5py, numpy, matplotlib); empty = "
           "$ENDOCP_PYTHON if set, else python3 on PATH",
           false);
  reg.AddFlag("no-progress", o.no_progress, "Do not print progress", false);
  RegisterOutputOptions(reg, o.output, "Print every method's rows (metrics beside the paper's, "
                        "radii, convergence) and the run's totals as JSON");
  reg.Add("seeds", o.seeds,
           "Run the whole protocol once per run seed of this list (e.g. 1-10, 1,3,7 or "
           "2-4,9; each as --seed gives it) and print every table as mean +- the 95 % "
           "Student-t interval over the seeds beside the paper's value, with '*' where the "
           "paper's value is outside it. One run file: seed s under /seeds/<s>/ (the "
           "single-seed layout), the aggregated tables under /summary (docs/file_format.md). "
           "Overrides a config file's seed; refused with --seed on the command line");
  reg.AddFlag("resume", o.resume, "Continue an interrupted run with this --out from its last "
               "completed episode set or predictor (same options required); the result is "
               "identical to an uninterrupted run", false);
}

// Every setting checked, in order (N and H first, which the rest is checked against), and the seeds: one
// run with --seed, or the list of --seeds.
std::vector<uint64_t> Validate(ReproduceOptions& o, const ConfigRegistry& reg, CLI::App* sub) {
  ProtocolSettings& ps = o.protocol;
  reg.Validate(ps.episode.scenario);
  reg.Validate(ps.episode.mpc);
  ps.train.horizon = ps.episode.horizon();
  for (const Method& m : kMethods)
    ps.*m.run = std::find(o.methods.begin(), o.methods.end(), m.name) != o.methods.end();
  ps.storage.checksum = !o.no_checksum;
  reg.Validate(ps);
  if (o.seeds.empty()) return {ps.episode.seed};
  const CLI::Option* seed = sub->get_option("--seed");
  if (seed->count() > 0 && ConfigFileReader::OriginIn(sub, seed).empty())
    reg.Refuse(&o.seeds, "give either --seed (one run) or --seeds (one run per seed), not both");
  try {
    return ParseSeedList(o.seeds);
  } catch (const std::invalid_argument& e) {
    reg.Refuse(&o.seeds, e.what());
  }
}

// The run's first lines: the setup and the open readings in force.
void PrintHeader(const ReproduceOptions& o) {
  const ProtocolSettings& ps = o.protocol;
  fmt::print("endocp reproduce: {} agents ({}), eps = {}, delta = {}, phi = {}, methods {}, "
             "output {}\n",
             ps.episode.num_agents(),
             ps.episode.others_use_q ? "every agent uses CP" : "only the ego uses CP",
             ps.conformal.epsilon, ps.conformal.delta, ps.phi, fmt::join(o.methods, " "), o.out);
  fmt::print("  open readings (docs/reproduction.md): rank = {}, stop-rule = {}, "
             "iscp-first-calibration = {}, on-collision = {}, collision-distance = {} m\n",
             ToString(ps.conformal.rank), ToString(ps.stop_rule),
             ToString(ps.iscp_first_calibration), ToString(ps.episode.on_collision),
             ps.episode.collision_distance);
  std::fflush(stdout);
}

// The progress line of every unit, and the protocol's result lines on stdout.
class ProgressLines {
 public:
  explicit ProgressLines(bool show) : show_(show) {
    obs_.begin = [this](const std::string& what, int64_t total) {
      stage_ = what;
      progress_ = std::make_unique<Progress>(fmt::format("[{:3.0f}s] {}", clock_.Seconds(), what),
                                             total, show_);
    };
    obs_.progress = [this](int64_t done, int64_t, const std::string& detail) {
      if (progress_) progress_->Update(done, detail);
    };
    obs_.end = [this] {
      if (progress_) progress_->Finish();
      progress_.reset();
    };
    obs_.log = [](const std::string& line) {
      fmt::print("{}\n", line);
      std::fflush(stdout);
    };
  }
  const ProtocolObserver& observer() const { return obs_; }
  const std::string& stage() const { return stage_; }  // the unit in progress or last begun

 private:
  bool show_;
  Stopwatch clock_;
  std::unique_ptr<Progress> progress_;
  std::string stage_;
  ProtocolObserver obs_;
};

// The tables (unless --json or --quiet), the totals, the figures and the --json document.
void Report(const ReproduceOptions& o, const SeedStudyResult& study, bool multi,
            const CommandOutput& console) {
  const std::vector<ProtocolResult>& results = study.runs;
  int64_t simulated = 0, resumed = 0;
  double training = 0, wall = 0;
  for (const ProtocolResult& r : results) {
    simulated += r.episodes_simulated;
    resumed += r.units_resumed;
    training += r.training_time_s;
    wall += r.wall_time_s;
  }
  if (console.tables()) {
    if (multi) {
      PrintSeedTables(study.summary, o.protocol.test_episodes);
    } else {
      PrintTables(results[0], o);
      PrintGammaStudy(results[0]);
    }
  }
  fmt::print("\n{} episodes simulated, {:.0f} s training, {:.0f} s wall{}; run file {}\n",
             simulated, training, wall,
             resumed > 0 ? fmt::format(" ({} units read back from the interrupted run)", resumed)
                         : "",
             o.out);
  std::string report_dir;  // where the figures were asked for; empty with --no-report
  if (!o.no_report) {
    report_dir = o.report_dir;
    if (report_dir.empty()) {
      report_dir = o.out;
      if (report_dir.size() > 3 && report_dir.compare(report_dir.size() - 3, 3, ".h5") == 0)
        report_dir.resize(report_dir.size() - 3);
      report_dir += "_report";
    }
    RunReport(o.out, report_dir, o.python);
  }
  nlohmann::ordered_json doc = multi ? SeedStudyJson(study.summary, results, o.out)
                                     : ReproduceJson(results[0], o.out);
  doc["report_dir"] = report_dir.empty() ? nlohmann::ordered_json(nullptr)
                                         : nlohmann::ordered_json(report_dir);
  console.Emit(doc);
}

int Run(ReproduceOptions& o, const ConfigRegistry& reg, CLI::App* sub) {
  const std::vector<uint64_t> seeds = Validate(o, reg, sub);
  const bool multi = !o.seeds.empty();
  if (o.print_config) {
    fmt::print("{}", reg.ToToml("reproduce", false));
    return 0;
  }
  CheckOutputPath("--out", o.out);
  const CommandOutput console(o.output);
  const std::string config = reg.ToToml("reproduce", true);
  // Under mpirun every rank runs the protocol alike, each set in blocks over the ranks and
  // each training data-parallel over them; rank 0 alone writes the run file.
  Collective& ranks = Processes();
  std::unique_ptr<RunJournal> journal = OpenRunJournal(o.out, config, o.resume);
  std::unique_ptr<H5Output> output;
  OnRoot([&] { output = CreateOutput(o.out, o.protocol.storage, config, seeds[0]); });
  if (journal->resumed()) fmt::print("resuming the interrupted run in {}\n", journal->directory());
  PrintHeader(o);
  ProgressLines lines(!o.no_progress && console.progress());
  // One protocol run per seed: with --seeds each in its own journal namespace and run-file
  // group; without, the single-seed run at the root.
  const SeedStudyResult study = RunSeedStudy(
      o.protocol, seeds, multi, *journal, output.get(), lines.observer(),
      [&](uint64_t seed, size_t index) {
        if (!multi) return;
        fmt::print("\nseed {} ({} of {})\n", seed, index + 1, seeds.size());
        std::fflush(stdout);
      },
      &g_cancel, &ranks);
  if (study.cancelled) {
    if (ranks.rank() == 0)
      PrintErr("endocp reproduce: interrupted during {}{}; nothing written to {}; the completed "
               "episode sets and predictors are kept in {}: add --resume to the same command to "
               "continue\n",
               multi ? fmt::format("seed {}, ", seeds[study.runs.size() - 1]) : "", lines.stage(),
               o.out, journal->directory());
    return 130;  // `output` is destroyed uncommitted: its temporary file is removed
  }
  OnRoot([&] {  // the other ranks wait for rank 0's commit, so all end alike
    output->Commit();
    RemoveJournal(*journal);
  });
  if (ranks.rank() == 0) Report(o, study, multi, console);  // the tables and the report are rank 0's
  return 0;
}

}  // namespace

std::function<int()> RegisterReproduce(CLI::App& app) {
  auto [opts, sub, reg] = AddSubcommand<ReproduceOptions>(
      app, "reproduce",
      "Run the paper's whole protocol and print its tables beside the published ones:\n"
      "collect D_tune with pi(0) and train the LSTM; NCP = pi(0); BCP = one calibration on\n"
      "D_cal; ICP = Algorithm 1 from q = 0 with K episodes per iteration; ISCP = Algorithm 1\n"
      "with the predictor retrained every iteration, starting from agents that ignore each\n"
      "other; beyond the paper, ACI = radii adapted online within each episode, with ICP's\n"
      "predictor. Every method and iteration is tested on the same fresh test scenarios. Writes\n"
      "one HDF5 run file (every episode set, radii, predictors, metrics) and its figures.\n"
      "With no options: the 2-agent setup. The 3-agent setup:\n"
      "  endocp reproduce --config configs/paper-3agent.toml\n"
      "Protocol and every choice the paper leaves open: docs/protocol.md.");
  ReproduceOptions& o = *opts;
  RegisterWorldOptions(*reg, o.protocol.episode, o.protocol.solver);
  BindConformal(*reg, o.protocol);
  BindBudgets(*reg, o.protocol);
  BindIteration(*reg, o.protocol);
  BindMethods(*reg, o);
  RegisterLstmOptions(*reg, o.protocol.train, "train-");
  BindFiles(*reg, o);
  AddPrintConfigFlag(sub, o.print_config);
  return [opts = opts, reg = reg, sub = sub]() -> int { return Run(*opts, *reg, sub); };
}

}  // namespace endocp::cli
