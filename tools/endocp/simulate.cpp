// endocp simulate: run E episodes of N interacting agents and stream them to HDF5.
#include <algorithm>
#include <cmath>
#include <cstdlib>
#include <memory>
#include <sstream>
#include <vector>

#include <fmt/format.h>

#include "common/stopwatch.h"
#include "engine/batch.h"
#include "engine/episode_sets.h"
#include "engine/journal.h"
#include "engine/h5_output.h"
#include "engine/set_run.h"
#include "predictors/lstm_model.h"
#include "tools/endocp/commands.h"
#include "tools/endocp/console.h"
#include "tools/endocp/config_registry.h"
#include "tools/endocp/output_mode.h"
#include "tools/endocp/processes.h"
#include "tools/endocp/progress.h"
#include "tools/endocp/shared_options.h"
#include "tools/endocp/summary_json.h"
#include "tools/endocp/validators.h"

namespace endocp::cli {
namespace {

// What `simulate` runs: the library's settings, which most options bind to, and the inputs
// that only the command line has.
struct SimulateOptions {
  EpisodeSettings episode;      // all but q, which BuildRadii makes from --q and --q-agent
  SolverSettings solver;
  PredictorSettings predictor;
  BatchSettings batch;          // end_episode is --episodes, the run's E; threads is --threads
  H5Settings h5;
  std::vector<double> q{0.0};          // --q: 1 or H radii of every predicted agent [m]
  std::vector<std::string> q_agent;    // --q-agent: "J=R" or "J=R1,...,RH" for agent J
  std::string out = "simulate.h5";     // output file
  std::string episode_range;           // --episode-range "A:B": a shard of the run; "" = all
  int64_t checkpoint_episodes = SetRunSpec::kDefaultUnitEpisodes;  // per crash-safe checkpoint
  bool no_progress = false;
  OutputSettings output;
  bool no_checksum = false;            // h5.checksum = !no_checksum
  bool resume = false;
  bool print_config = false;
};

// Expands --q (1 or H values) and --q-agent "J=R[,R...]" into q (N, H); N and H must be
// valid.
std::vector<double> BuildRadii(const SimulateOptions& o, const ConfigRegistry& reg) {
  const int n = o.episode.num_agents(), h = o.episode.horizon();
  auto expand = [&](const std::vector<double>& v, const void* option, const std::string& what) {
    if (v.size() != 1 && v.size() != static_cast<size_t>(h))
      reg.Refuse(option, fmt::format("{}takes 1 or H = {} radii, got {}", what, h, v.size()));
    std::vector<double> row(h);
    for (int k = 0; k < h; ++k) {
      row[k] = v.size() == 1 ? v[0] : v[k];
      if (!(std::isfinite(row[k]) && row[k] >= 0))
        reg.Refuse(option, fmt::format("{}radius {} must be finite and >= 0", what, row[k]));
    }
    return row;
  };
  const std::vector<double> base = expand(o.q, &o.q, "");
  std::vector<double> q(static_cast<size_t>(n) * h);
  for (int j = 0; j < n; ++j) std::copy(base.begin(), base.end(), q.begin() + j * h);
  for (const std::string& spec : o.q_agent) {
    const size_t eq = spec.find('=');
    if (eq == std::string::npos || eq == 0)
      reg.Refuse(&o.q_agent, "expects J=R or J=R1,...,RH, got '" + spec + "'");
    char* end = nullptr;
    const long j = std::strtol(spec.c_str(), &end, 10);
    if (end != spec.c_str() + eq || j < 0 || j >= n)
      reg.Refuse(&o.q_agent, fmt::format("'{}': agent index must be in [0, {}]", spec, n - 1));
    std::vector<double> vals;
    std::stringstream ss(spec.substr(eq + 1));
    std::string item;
    while (std::getline(ss, item, ',')) {
      char* e2 = nullptr;
      const double r = std::strtod(item.c_str(), &e2);
      if (item.empty() || *e2 != '\0')
        reg.Refuse(&o.q_agent, "'" + spec + "': '" + item + "' is not a number");
      vals.push_back(r);
    }
    const std::vector<double> row = expand(vals, &o.q_agent, fmt::format("'{}': ", spec));
    std::copy(row.begin(), row.end(), q.begin() + j * h);
  }
  return q;
}

// The radii the episodes planned with, in a few words: "q = 0.25 m", "q 0.1 to 0.4 m" or
// "radii from ACI".
std::string RadiiText(const EpisodeSettings& es) {
  if (es.aci.enabled) return "radii from ACI online";
  if (es.q.empty()) return "q = 0 m";
  const auto [lo, hi] = std::minmax_element(es.q.begin(), es.q.end());
  if (*lo == *hi) return fmt::format("q = {:g} m", *lo);
  return fmt::format("q {:g} to {:g} m", *lo, *hi);
}

void PrintSummary(const SimulateOptions& o, const BatchResult& r, const std::string& out,
                  const RunProvenance& shard) {
  const AggregateMetrics& m = r.metrics;
  const double eps = r.wall_time_s > 0 ? r.episodes_done / r.wall_time_s : 0.0;
  const double sps = r.wall_time_s > 0 ? m.solves / r.wall_time_s : 0.0;
  const int ranks = Processes().size();
  fmt::print("\nendocp simulate: {} episodes{}{}, {} agents, seed {}, {}, solver {}, predictor {}, "
             "{} thread{}{}\n",
             m.episodes,
             shard.is_shard() ? fmt::format(" (the shard [{}, {}) of a run of {})", shard.shard_begin,
                                            shard.shard_end, shard.shard_run_episodes)
                              : "",
             m.episodes != r.episodes_done
                 ? fmt::format(" ({} simulated now, the rest resumed)", r.episodes_done)
                 : "",
             o.episode.num_agents(), o.episode.seed, RadiiText(o.episode),
             ToString(o.solver.kind), ToString(o.predictor.kind), r.threads,
             r.threads == 1 ? "" : "s", ranks > 1 ? fmt::format(" on each of {} ranks", ranks) : "");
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
  if (o.episode.aci.enabled) {
    fmt::print("  {:<28}{:>10.3f} m   (time-averaged, over episodes, agents j and steps k)\n",
               "aci mean radius", m.MeanRadius());
    fmt::print("  {:<28}{:>10.2f} %   ((episode, j, k) cells with an error above the radius)\n",
               "aci misses", 100 * m.MissRate());
    fmt::print("  {:<28}{:>10.2f} %   ((episode, j, k, t) errors above the radius used; ACI's eps)\n",
               "aci step misses", 100 * m.StepMissRate());
  }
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
  fmt::print("  {:<28}(not_solved: rows without a solve, such as each episode's last row, which "
             "holds no decision: N per episode)\n", "");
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


struct SimulateRun {
  SetRunResult result;
  double wall_time_s = 0;  // the simulation and, under MPI, the join [s]
};

// RunEpisodeSet with the command's progress lines: this process's episodes, the resume
// note, and under MPI rank 0's join of the units.
SimulateRun RunSimulation(const SetRunSpec& spec, RunJournal& journal, EpisodeSetWriter* writer,
                          const SimulateOptions& o, const CommandOutput& console) {
  Collective& ranks = Processes();
  const bool show = !o.no_progress && console.progress();
  std::unique_ptr<Progress> progress;
  SetRunObserver obs;
  obs.begin = [&](int64_t total) {
    progress = std::make_unique<Progress>(
        ranks.distributed() && ranks.rank() == 0
            ? fmt::format("episodes (rank 0 of {})", ranks.size())
            : std::string("episodes"),
        total, show);
  };
  obs.progress = [&](int64_t done, int64_t, const AggregateMetrics& m) {
    progress->Update(done, ProgressDetail(m));
  };
  obs.end = [&] { progress->Finish(); };
  obs.resumed = [&](int64_t held, int64_t total) {
    fmt::print("resuming: {} of {} episodes read back from {}{}\n", held, total,
               journal.directory(),
               ranks.distributed() ? fmt::format("; {} ranks simulate the others", ranks.size())
                                   : "");
  };
  obs.join_begin = [&](int64_t total) {
    progress = std::make_unique<Progress>("assembling episodes", total, show);
  };
  obs.join_progress = [&](int64_t done, int64_t) { progress->Update(done); };
  obs.join_end = [&] { progress->Finish(); };
  const Stopwatch clock;
  SimulateRun run;
  run.result = RunEpisodeSet(spec, &journal, writer, ranks, obs, &g_cancel);
  run.wall_time_s = clock.Seconds();
  return run;
}

}  // namespace

namespace {

// The agents' run: episodes, threads, the predictor and the radii.
void BindRun(ConfigRegistry& reg, SimulateOptions& o) {
  EpisodeSettings& episode = o.episode;
  reg.Add("episodes", o.batch.end_episode, BatchSettings::kEndEpisodeBounds,
           "Number of episodes E to simulate");
  reg.Add("threads", o.batch.threads, BatchSettings::kThreadsBounds,
           "Worker threads; 0 = all cores, at most 4 x the usable cores (results do not depend on it)", false);
  reg.Add("set-id", episode.set_id, "Episode-set id, part of every episode's seed");
  reg.AddChoice("predictor", o.predictor.kind,
                 {PredictorKind::kConstantVelocity, PredictorKind::kLstm},
                 "Trajectory predictor: cv (constant velocity) or lstm (needs --model)");
  reg.Add("model", o.predictor.model_path,
           "LSTM model file from 'endocp train' (with --predictor lstm); read, and a missing "
          "one refused, before any work");
  reg.Add("q", o.q, "Conformal radii [m]: one value, or H values (step 1..H), used for every "
           "predicted agent");
  reg.Add("q-agent", o.q_agent, "Per-agent radii 'J=R' or 'J=R1,...,RH' overriding --q for "
           "predicted agent J; repeatable");
  reg.AddFlag("others-use-q", episode.others_use_q,
               "Agents 1..N-1 also tighten with q (default: they plan with q = 0)");
  reg.AddFlag("ignore-others", episode.ignore_others,
               "Agents plan without collision constraints (ISCP iteration 0)");
}

void BindAci(ConfigRegistry& reg, AciSettings& aci) {
  reg.AddFlag("aci", aci.enabled,
               "Online adaptive CP (ACI, Gibbs & Candes 2021) instead of the fixed --q: per "
               "predicted agent j and step k, alpha += eta (eps - err) after each observed "
               "k-step error, radius = (1 - alpha) quantile of the last --aci-window errors");
  reg.Add("aci-epsilon", aci.epsilon, AciSettings::kEpsilonBounds,
           "ACI's target miscoverage eps, also its initial alpha (the default is calibrate's "
           "--eps default)");
  reg.Add("aci-eta", aci.learning_rate, AciSettings::kLearningRateBounds,
           "ACI's learning rate eta (larger adapts faster and swings more)");
  reg.Add("aci-window", aci.window, AciSettings::kWindowBounds,
           "ACI's window: the most recent k-step errors kept per (j, k)");
  reg.Add("aci-cap", aci.radius_cap, AciSettings::kRadiusCapBounds,
           "ACI's radius [m] while alpha <= 0 or before any error is observed (where the quantile would be infinite)");
}

void BindFaults(ConfigRegistry& reg, FaultSettings& faults) {
  reg.Add("fault-solve-fail", faults.solve_fail_fraction, FaultSettings::kFractionBounds,
           "For testing fault isolation: fraction of MPC solves made to fail (the agent "
           "applies the fallback plan)");
  reg.Add("fault-solve-nan", faults.solve_nan_fraction, FaultSettings::kFractionBounds,
           "For testing fault isolation: fraction of MPC solves made to return a NaN plan "
           "(detected, counted as failures, fallback applied)");
  reg.Add("fault-predictor-nan", faults.predictor_nan_fraction, FaultSettings::kFractionBounds,
           "For testing fault isolation: fraction of (step, agent) predictions replaced by NaN "
           "(replaced by 'stays where it is')");
  reg.Add("fault-seed", faults.seed,
           "For testing fault isolation: seed of the injected faults (independent of --seed)");
}

// The output file, its storage, the shard and the journal.
void BindFiles(ConfigRegistry& reg, SimulateOptions& o) {
  reg.Add("out", o.out, "Output HDF5 file; written to a temporary name, renamed when complete",
           false);
  reg.Add("chunk-rows", o.h5.chunk_rows, H5Settings::kChunkRowsBounds,
           "HDF5 chunk length of per-step datasets [rows]");
  reg.Add("deflate", o.h5.deflate_level, H5Settings::kDeflateLevelBounds,
           "HDF5 gzip level 0..9", true);
  RegisterChecksumOption(reg, o.no_checksum);
  reg.AddFlag("no-progress", o.no_progress, "Do not print progress", false);
  reg.Add("episode-range", o.episode_range,
           "Run only episodes A..B-1 of the run's E = --episodes episodes, as a shard: the same "
           "episodes, bit for bit, as in the whole run; 'endocp merge' joins the shards into "
           "the whole run's file (e.g. 0:250, 250:500, ... for a job array)", false);
  RegisterOutputOptions(reg, o.output, "Print the summary (metrics, throughput) as JSON");
  reg.Add("checkpoint-episodes", o.checkpoint_episodes, "Episodes per crash-safe checkpoint in "
           "<out>.parts/ (a kill loses at most this many)", false)
      ->check(Within(Bounds::Above(0)));
  reg.AddFlag("resume", o.resume, "Continue an interrupted run with this --out from its last "
               "checkpoint (same options required); the file is identical to an uninterrupted "
               "run's", false);
}

// Every settings struct, in order: N and H first, since BuildRadii sizes q by them.
void Validate(SimulateOptions& o, const ConfigRegistry& reg) {
  EpisodeSettings& es = o.episode;
  reg.Validate(es.scenario);
  reg.Validate(es.mpc);
  es.q = BuildRadii(o, reg);
  reg.Validate(es);
  // The set stores ACI's per-episode columns, so resumed and distributed runs report them.
  if (es.aci.enabled) reg.Validate(es.aci);
  reg.Validate(o.solver);
  reg.Validate(o.batch);
  o.h5.checksum = !o.no_checksum;
  reg.Validate(o.h5);
}

// Options that the others make pointless are refused, not dropped without a word (after
// --print-config, which prints any configuration it is given).
void RefuseIgnoredOptions(const SimulateOptions& o, const ConfigRegistry& reg) {
  const EpisodeSettings& es = o.episode;
  if (!o.predictor.model_path.empty() && o.predictor.kind != PredictorKind::kLstm)
    reg.Refuse(&o.predictor.model_path,
               fmt::format("is read only by --predictor lstm, and the predictor is {}: add "
                           "--predictor lstm, or leave --model out",
                           ToString(o.predictor.kind)));
  if (es.aci.enabled &&
      (!o.q_agent.empty() || std::any_of(o.q.begin(), o.q.end(), [](double v) { return v != 0; })))
    reg.Refuse(&o.q, "is not used with --aci, which sets the radii online from the errors "
                     "it sees: leave --q and --q-agent out");
}

// The model, loaded once (every worker shares the weights): no model given is exit 2; a
// missing, hostile or damaged file one line naming it, exit 1.
void LoadModel(PredictorSettings& predictor) {
  try {
    LoadPredictorModel(predictor);
  } catch (const std::invalid_argument& e) {
    throw UsageError(std::string("--model: ") + e.what());
  } catch (const std::exception& e) {
    throw std::runtime_error(std::string("--model: ") + e.what());
  }
}

// A model trained with fewer neighbours than this run's other agents sees only the nearest
// of them: said once, on stderr, so that a 2-agent model under --agents 3 is not a surprise.
void NoteModelReach(const SimulateOptions& o, const CommandOutput& console) {
  const std::shared_ptr<const LstmModel>& model = o.predictor.lstm_model;
  const int others = o.episode.num_agents() - 1;
  if (!model || model->config().neighbours >= others || !console.tables() ||
      Processes().rank() != 0)
    return;
  PrintErr("endocp simulate: note: the model (--model) sees the nearest {} of each agent's {} "
           "other agents (it was trained with neighbours = {})\n",
           model->config().neighbours, others, model->config().neighbours);
}

// The shard --episode-range names: episodes [begin, end) of the run's E, each keeping its
// global index, and with it its seed. Not a shard without the option.
RunProvenance ShardOf(const SimulateOptions& o, const ConfigRegistry& reg) {
  const int64_t run_episodes = o.batch.end_episode;
  RunProvenance shard;
  if (o.episode_range.empty()) return shard;
  ParseEpisodeRange(o.episode_range, "--episode-range", shard.shard_begin, shard.shard_end);
  if (shard.shard_end < 0) shard.shard_end = run_episodes;
  if (shard.shard_end > run_episodes || shard.shard_begin >= shard.shard_end)
    reg.Refuse(&o.episode_range,
               fmt::format("'{}' is not inside the run's episodes [0, {}) (--episodes {})",
                           o.episode_range, run_episodes, run_episodes));
  shard.shard_run_episodes = run_episodes;
  return shard;
}

SetRunSpec SpecOf(const SimulateOptions& o, int64_t begin, int64_t end) {
  const EpisodeSettings& es = o.episode;
  SetRunSpec spec;
  spec.episode = es;
  spec.solver = o.solver;
  spec.predictor = o.predictor;
  spec.info = MakeSetInfo(
      es, es.aci.enabled ? "endocp simulate; radii from ACI online (q unused)" : "endocp simulate");
  spec.info.first_episode_index = begin;
  spec.begin = begin;
  spec.end = end;
  spec.threads = o.batch.threads;
  spec.unit_episodes = o.checkpoint_episodes;
  return spec;
}

// The summary for people (rank 0, unless --json or --quiet) and the --json document.
void Report(const SimulateOptions& o, const SimulateRun& run, const RunProvenance& shard,
            const CommandOutput& console) {
  const SetRunResult& result = run.result;
  const Collective& ranks = Processes();
  BatchResult summary;  // the file's metrics, this invocation's throughput
  summary.metrics = result.metrics;
  summary.episodes_done = result.simulated;
  summary.wall_time_s = run.wall_time_s;
  summary.threads = result.threads;
  if (console.tables()) {
    PrintSummary(o, summary, o.out, shard);
    if (ranks.distributed())
      fmt::print("  {:<28}{:.1f} s (rank 0 wrote the file from the {} ranks' units)\n",
                 "assembly", result.join_s, ranks.size());
  }
  nlohmann::ordered_json doc = SimulateJson(summary, o.episode.num_agents(),
                                            ToString(o.solver.kind), ToString(o.predictor.kind),
                                            o.out);
  if (ranks.distributed()) {
    doc["ranks"] = ranks.size();
    doc["assembly_s"] = result.join_s;
  }
  if (shard.is_shard()) {
    doc["episode_range"] = {shard.shard_begin, shard.shard_end};
    doc["run_episodes"] = shard.shard_run_episodes;
  }
  if (o.episode.aci.enabled) {
    const AggregateMetrics& m = result.metrics;
    doc["aci_mean_radius_m"] = m.MeanRadius();
    doc["aci_miss_rate"] = m.MissRate();
    doc["aci_step_miss_rate"] = m.StepMissRate();
  }
  console.Emit(doc);
}

int Run(SimulateOptions& o, const ConfigRegistry& reg) {
  Validate(o, reg);
  if (o.print_config) {
    fmt::print("{}", reg.ToToml("simulate", false));
    return 0;
  }
  RefuseIgnoredOptions(o, reg);
  const bool lstm = o.predictor.kind == PredictorKind::kLstm;
  CheckOutputPath("--out", o.out,
                  lstm && !o.predictor.model_path.empty()
                      ? std::vector<std::string>{o.predictor.model_path}
                      : std::vector<std::string>{});
  const CommandOutput console(o.output);
  LoadModel(o.predictor);
  NoteModelReach(o, console);
  const RunProvenance shard = ShardOf(o, reg);
  const int64_t begin = shard.is_shard() ? shard.shard_begin : 0;
  const int64_t end = shard.is_shard() ? shard.shard_end : o.batch.end_episode;
  const std::string config = reg.ToToml("simulate", true);
  // The range is not in the stored config (a merged file must have the whole run's), but a
  // resume must be of the same shard.
  const std::string journal_config =
      shard.is_shard() ? config + fmt::format("episode-range = \"{}:{}\"\n", begin, end) : config;
  std::vector<RunJournal::InputFile> inputs;
  if (lstm) inputs.push_back({"--model", o.predictor.model_path});
  std::unique_ptr<RunJournal> journal = OpenRunJournal(o.out, journal_config, o.resume, inputs);
  const SetRunSpec spec = SpecOf(o, begin, end);
  // Rank 0 creates the output before any work, so an unwritable --out stops every rank.
  std::unique_ptr<H5Output> output;
  std::unique_ptr<EpisodeSetWriter> writer;
  OnRoot([&] {
    output = CreateOutput(o.out, o.h5, config, o.episode.seed, shard.is_shard() ? &shard : nullptr);
    writer = output->BeginSet("/", spec.info);
  });
  const SimulateRun run = RunSimulation(spec, *journal, writer.get(), o, console);
  const SetRunResult& result = run.result;
  if (!result.damaged.empty()) {
    // A unit damaged after its commit is never replayed: say so, and simulate it again.
    Warn(fmt::format("simulate: {}; that unit and the ones after it are simulated again",
                     result.damaged));
  }
  if (result.cancelled) {
    if (Processes().rank() == 0)
      PrintErr("endocp simulate: interrupted after {} of {} episodes; nothing written to {}; "
               "the completed checkpoints are kept in {}: add --resume to the same command "
               "(the same mpirun command, under MPI) to continue\n",
               result.replayed + result.simulated, end - begin, o.out, journal->directory());
    return 130;  // `output` is destroyed uncommitted: its temporary file is removed
  }
  OnRoot([&] {
    writer->Finish();
    output->Commit();
    RemoveJournal(*journal);
  });
  if (Processes().rank() == 0) Report(o, run, shard, console);
  return 0;
}

}  // namespace

std::function<int()> RegisterSimulate(CLI::App& app) {
  auto [opts, sub, reg] = AddSubcommand<SimulateOptions>(
      app, "simulate",
      "Run E independent episodes of N interacting agents in parallel and write every\n"
      "trajectory, prediction and per-episode metric to one HDF5 file (docs/file_format.md).\n"
      "Agent 0 is the ego agent. Each agent runs an MPC (horizon H) that keeps its distance to\n"
      "every other agent's predicted position >= d_safe + q[j,k]; the ego always uses the\n"
      "radii q, the others use q only with --others-use-q (the paper's 3-agent setup).\n"
      "Example: endocp simulate --agents 2 --episodes 1000 --q 0.4 --out run.h5");
  SimulateOptions& o = *opts;
  RegisterWorldOptions(*reg, o.episode, o.solver);
  BindRun(*reg, o);
  BindAci(*reg, o.episode.aci);
  BindFaults(*reg, o.episode.faults);
  BindFiles(*reg, o);
  AddPrintConfigFlag(sub, o.print_config);
  return [opts = opts, reg = reg]() -> int { return Run(*opts, *reg); };
}

}  // namespace endocp::cli
