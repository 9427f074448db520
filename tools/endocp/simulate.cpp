// endocp simulate: run E episodes of N interacting agents and stream them to HDF5.
#include <cmath>
#include <cstdlib>
#include <memory>
#include <sstream>

#include <Eigen/Core>
#include <fmt/format.h>
#include <oneapi/tbb/version.h>

#include "engine/batch.h"
#include "engine/checkpoint_writer.h"
#include "engine/episode_sets.h"
#include "engine/journal.h"
#include "engine/h5_output.h"
#include "tools/endocp/commands.h"
#include "tools/endocp/config_registry.h"
#include "tools/endocp/progress.h"
#include "tools/endocp/shared_options.h"
#include "tools/endocp/validators.h"

namespace endocp::cli {
namespace {

struct SimulateOptions {
  WorldOptions world;
  int64_t episodes = 1000;
  int threads = 0;
  uint64_t set_id = 0;
  std::string predictor = "cv";
  std::string model;  // LSTM model file (--predictor lstm)
  std::vector<double> q{0.0};
  std::vector<std::string> q_agent;
  bool others_use_q = false;
  bool ignore_others = false;
  FaultSettings faults;  // fault injection, for testing fault isolation
  std::string out = "simulate.h5";
  // Output and display.
  int chunk_rows = 1024;
  int deflate = 4;
  int64_t checkpoint_episodes = 500;
  bool no_progress = false;
  bool resume = false;
  bool print_config = false;
};

// Expands --q (1 or H values) and --q-agent "J=R[,R...]" into q (N, H).
std::vector<double> BuildRadii(const SimulateOptions& o) {
  const int n = o.world.agents, h = o.world.horizon;
  auto expand = [&](const std::vector<double>& v, const std::string& what) {
    if (v.size() != 1 && v.size() != static_cast<size_t>(h))
      throw UsageError(fmt::format("{} takes 1 or H = {} radii, got {}", what, h, v.size()));
    std::vector<double> row(h);
    for (int k = 0; k < h; ++k) {
      row[k] = v.size() == 1 ? v[0] : v[k];
      if (!(std::isfinite(row[k]) && row[k] >= 0))
        throw UsageError(fmt::format("{}: radius {} must be finite and >= 0", what, row[k]));
    }
    return row;
  };
  const std::vector<double> base = expand(o.q, "--q");
  std::vector<double> q(static_cast<size_t>(n) * h);
  for (int j = 0; j < n; ++j) std::copy(base.begin(), base.end(), q.begin() + j * h);
  for (const std::string& spec : o.q_agent) {
    const size_t eq = spec.find('=');
    if (eq == std::string::npos || eq == 0)
      throw UsageError("--q-agent expects J=R or J=R1,...,RH, got '" + spec + "'");
    char* end = nullptr;
    const long j = std::strtol(spec.c_str(), &end, 10);
    if (end != spec.c_str() + eq || j < 0 || j >= n)
      throw UsageError(fmt::format("--q-agent '{}': agent index must be in [0, {}]", spec, n - 1));
    std::vector<double> vals;
    std::stringstream ss(spec.substr(eq + 1));
    std::string item;
    while (std::getline(ss, item, ',')) {
      char* e2 = nullptr;
      const double r = std::strtod(item.c_str(), &e2);
      if (item.empty() || *e2 != '\0')
        throw UsageError("--q-agent '" + spec + "': '" + item + "' is not a number");
      vals.push_back(r);
    }
    const std::vector<double> row = expand(vals, "--q-agent " + std::to_string(j));
    std::copy(row.begin(), row.end(), q.begin() + j * h);
  }
  return q;
}

void PrintSummary(const SimulateOptions& o, const BatchResult& r, const std::string& out) {
  const AggregateMetrics& m = r.metrics;
  const double eps = r.wall_time_s > 0 ? r.episodes_done / r.wall_time_s : 0.0;
  const double sps = r.wall_time_s > 0 ? m.solves / r.wall_time_s : 0.0;
  fmt::print("\nendocp simulate: {} episodes{}, {} agents, solver {}, predictor {}, {} threads\n",
             m.episodes,
             m.episodes != r.episodes_done
                 ? fmt::format(" ({} simulated now, the rest resumed)", r.episodes_done)
                 : "",
             o.world.agents, o.world.solver, o.predictor, r.threads);
  fmt::print("  {:<28}{:>10.2f} %   ({} of {} episodes)\n", "collision", 100 * m.CollisionRate(),
             m.collisions, m.episodes);
  fmt::print("  {:<28}{:>10.2f} %   ({} of {} agent-episodes)\n", "collision (per agent)",
             100 * m.AgentCollisionRate(), m.agent_collisions, m.agent_episodes);
  fmt::print("  {:<28}{:>10.2f} %   (ego at goal, no collision)\n", "success",
             100 * m.SuccessRate());
  fmt::print("  {:<28}{:>10.2f} s   (ego, successful episodes)\n", "avg navigation time",
             m.MeanEgoNavTime());
  fmt::print("  {:<28}{:>10.3f} m\n", "deviation, ego", m.MeanEgoDeviation());
  fmt::print("  {:<28}{:>10.3f} m\n", "deviation, other agents", m.MeanOtherDeviation());
  fmt::print("  {:<28}{:>10} of {} solves ({:.3f} %)\n", "solver failures", m.solver_failures,
             m.solves, m.solves ? 100.0 * m.solver_failures / m.solves : 0.0);
  fmt::print("  {:<28}{:>10} of {} predictions ({:.3f} %)\n", "predictor failures",
             m.predictor_failures, m.predictions,
             m.predictions ? 100.0 * m.predictor_failures / m.predictions : 0.0);
  std::string ss;
  for (int s = 0; s < kNumSolveStatus; ++s)
    ss += fmt::format("{}{} {}", s ? ", " : "", ToString(static_cast<SolveStatus>(s)),
                      m.solve_status_count[s]);
  fmt::print("  {:<28}{}\n", "solve status", ss);
  std::string st;
  for (int s = 0; s < kNumEpisodeStatus; ++s)
    st += fmt::format("{}{} {}", s ? ", " : "", ToString(static_cast<EpisodeStatus>(s)),
                      m.status_count[s]);
  fmt::print("  {:<28}{}\n", "episode end", st);
  fmt::print("  {:<28}{:.2f} episodes/s, {:.0f} solves/s, mean solve {:.2f} ms, wall {:.1f} s\n",
             "throughput", eps, sps, m.solves ? 1e3 * m.solve_time_s / m.solves : 0.0,
             r.wall_time_s);
  fmt::print("  {:<28}{}\n", "output", out);
}

}  // namespace

std::string LibraryVersions() {
  return fmt::format("tbb={}, eigen={}.{}.{}, ipopt={}, hdf5={}, fmt={}.{}.{}",
                     TBB_runtime_version(), EIGEN_WORLD_VERSION, EIGEN_MAJOR_VERSION,
                     EIGEN_MINOR_VERSION, IpoptVersion(), Hdf5Version(), FMT_VERSION / 10000,
                     FMT_VERSION / 100 % 100, FMT_VERSION % 100);
}

std::unique_ptr<H5Output> CreateOutput(const std::string& path, const H5Settings& settings,
                                       const std::string& config_toml, uint64_t seed) {
  std::unique_ptr<H5Output> output;
  try {
    output = H5Output::Create(path, settings);
  } catch (const std::runtime_error& e) {
    throw UsageError(std::string("--out: ") + e.what());  // an unwritable path, exit 2
  }
  RunProvenance prov;
  prov.version = ENDOCP_VERSION;
  prov.git_commit = ENDOCP_GIT_COMMIT;
  prov.config_text = config_toml;
  prov.library_versions = LibraryVersions();
  prov.seed = seed;
  output->WriteProvenance(prov);
  return output;
}

std::unique_ptr<RunJournal> OpenJournal(const std::string& out, const std::string& config_toml,
                                        bool resume) {
  try {
    return RunJournal::Open(out, {CodeVersion(), config_toml}, resume);
  } catch (const std::runtime_error& e) {
    throw UsageError(std::string("--out: ") + e.what());  // e.g. a missing directory, exit 2
  }
}

std::function<int()> RegisterSimulate(CLI::App& app) {
  auto opts = std::make_shared<SimulateOptions>();
  SimulateOptions& o = *opts;
  CLI::App* sub = app.add_subcommand(
      "simulate",
      "Run E independent episodes of N interacting agents in parallel and write every\n"
      "trajectory, prediction and per-episode metric to one HDF5 file (docs/file_format.md).\n"
      "Agent 0 is the ego agent. Each agent runs an MPC (horizon H) that keeps its distance to\n"
      "every other agent's predicted position >= d_safe + q[j,k]; the ego always uses the\n"
      "radii q, the others use q only with --others-use-q (the paper's 3-agent setup).\n"
      "Example: endocp simulate --agents 2 --episodes 1000 --q 0.4 --out run.h5");
  auto reg = std::make_shared<ConfigRegistry>(sub);

  RegisterWorldOptions(*reg, o.world);
  reg->Add("episodes", o.episodes, "Number of episodes E to simulate")
      ->check(Positive());
  reg->Add("threads", o.threads, "Worker threads; 0 = all cores (results do not depend on it)",
           false)->check(NonNegative());
  reg->Add("set-id", o.set_id, "Episode-set id, part of every episode's seed");
  reg->Add("predictor", o.predictor, "Trajectory predictor: cv (constant velocity) or lstm "
           "(needs --model)")->check(CLI::IsMember({"cv", "lstm"}));
  reg->Add("model", o.model, "LSTM model file from 'endocp train' (with --predictor lstm)");
  reg->Add("q", o.q, "Conformal radii [m]: one value, or H values (step 1..H), used for every "
           "predicted agent");
  reg->Add("q-agent", o.q_agent, "Per-agent radii 'J=R' or 'J=R1,...,RH' overriding --q for "
           "predicted agent J; repeatable");
  reg->AddFlag("others-use-q", o.others_use_q,
               "Agents 1..N-1 also tighten with q (default: they plan with q = 0)");
  reg->AddFlag("ignore-others", o.ignore_others,
               "Agents plan without collision constraints (ISCP iteration 0)");
  reg->Add("fault-solve-fail", o.faults.solve_fail_fraction,
           "For testing fault isolation: fraction of MPC solves made to fail (the agent "
           "applies the fallback plan)")->check(Between(0.0, 1.0));
  reg->Add("fault-solve-nan", o.faults.solve_nan_fraction,
           "For testing fault isolation: fraction of MPC solves made to return a NaN plan "
           "(detected, counted as failures, fallback applied)")->check(Between(0.0, 1.0));
  reg->Add("fault-predictor-nan", o.faults.predictor_nan_fraction,
           "For testing fault isolation: fraction of (step, agent) predictions replaced by NaN "
           "(replaced by 'stays where it is')")->check(Between(0.0, 1.0));
  reg->Add("fault-seed", o.faults.seed,
           "For testing fault isolation: seed of the injected faults (independent of --seed)");
  reg->Add("out", o.out, "Output HDF5 file; written to a temporary name, renamed when complete",
           false);
  reg->Add("chunk-rows", o.chunk_rows, "HDF5 chunk length of per-step datasets [rows]")
      ->check(Between(1, 65536));
  reg->Add("deflate", o.deflate, "HDF5 gzip level 0..9", true)->check(Between(0, 9));
  reg->AddFlag("no-progress", o.no_progress, "Do not print progress", false);
  reg->Add("checkpoint-episodes", o.checkpoint_episodes, "Episodes per crash-safe checkpoint in "
           "<out>.parts/ (a kill loses at most this many)", false)->check(Positive());
  reg->AddFlag("resume", o.resume, "Continue an interrupted run with this --out from its last "
               "checkpoint (same options required); the file is identical to an uninterrupted "
               "run's", false);
  sub->add_flag("--print-config", o.print_config,
                "Print the effective configuration as TOML (readable by --config) and exit");

  return [opts, reg]() -> int {
    SimulateOptions& o = *opts;
    if (o.print_config) {
      fmt::print("{}", reg->ToToml("simulate", false));
      return 0;
    }
    EpisodeSettings es = MakeEpisodeSettings(o.world);
    es.others_use_q = o.others_use_q;
    es.ignore_others = o.ignore_others;
    es.q = BuildRadii(o);
    es.set_id = o.set_id;
    es.faults = o.faults;
    es.Validate();  // std::invalid_argument → exit 2 with the message

    const SolverSettings solver = MakeSolverSettings(o.world);
    PredictorSettings predictor;
    predictor.kind = ParsePredictorKind(o.predictor);
    predictor.model_path = o.model;
    try {
      LoadPredictorModel(predictor);  // once; every worker shares the weights
    } catch (const std::exception& e) {
      throw UsageError(std::string("--model: ") + e.what());  // a bad input file, exit 2
    }
    BatchSettings batch;
    batch.num_episodes = o.episodes;
    batch.threads = o.threads;

    H5Settings h5;
    h5.chunk_rows = o.chunk_rows;
    h5.deflate_level = o.deflate;
    const std::string config = reg->ToToml("simulate", true);
    std::unique_ptr<RunJournal> journal = OpenJournal(o.out, config, o.resume);
    std::unique_ptr<H5Output> output = CreateOutput(o.out, h5, config, o.world.seed);
    const EpisodeSetInfo info = MakeSetInfo(es, "endocp simulate");
    std::unique_ptr<EpisodeSetWriter> writer = output->BeginSet("/", info);

    // Completed checkpoints of an interrupted run go into the output first, unchanged.
    AggregateMetrics totals;
    batch.first_episode = ReplayCheckpoints(*journal, info, o.episodes, *writer, totals);
    if (journal->resumed())
      fmt::print("resuming: {} of {} episodes read back from {}\n", batch.first_episode,
                 o.episodes, journal->directory());
    CheckpointedSetWriter checkpointed(*writer, *journal, info, o.checkpoint_episodes,
                                       batch.first_episode, &totals);
    BatchResult result;
    if (batch.first_episode < o.episodes) {
      Progress progress("episodes", o.episodes, !o.no_progress);
      result = RunBatch(
          es, solver, predictor, batch, &checkpointed,
          [&](int64_t done, int64_t, const AggregateMetrics&) {
            progress.Update(done, ProgressDetail(totals));
          },
          &g_cancel);
      progress.Finish();
    }
    if (result.cancelled) {
      fmt::print(stderr,
                 "endocp simulate: interrupted after {} of {} episodes; nothing written to {}; "
                 "the completed checkpoints are kept in {}: add --resume to the same command "
                 "to continue\n",
                 batch.first_episode + result.episodes_done, o.episodes, o.out,
                 journal->directory());
      return 130;  // `output` is destroyed uncommitted: its temporary file is removed
    }
    checkpointed.Finish();
    output->Commit();
    journal->Remove();
    result.metrics = totals;  // every episode of the file; throughput stays this invocation's
    PrintSummary(o, result, o.out);
    return 0;
  };
}

}  // namespace endocp::cli
