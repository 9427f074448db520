// endocp bench: end-to-end throughput of the batch engine for each solver and thread
// count, on the same seeded episodes, in one run (so ratios are comparable on a noisy
// shared machine).
#include <algorithm>
#include <cmath>
#include <map>
#include <memory>
#include <optional>
#include <sstream>
#include <utility>
#include <vector>

#include <fmt/format.h>

#include "common/machine.h"
#include "engine/batch.h"
#include "engine/episode_sets.h"
#include "engine/h5_output.h"
#include "tools/endocp/console.h"
#include "tools/endocp/commands.h"
#include "tools/endocp/config_registry.h"
#include "tools/endocp/output_mode.h"
#include "tools/endocp/summary_json.h"
#include "tools/endocp/validators.h"

namespace endocp::cli {
namespace {

// The episodes every measurement runs (--agents and --seed bind to them), and what to
// measure.
struct BenchOptions {
  EpisodeSettings episode;
  int64_t episodes = 100;      // per measurement
  int64_t ipopt_episodes = 4;  // per measurement with ipopt
  std::vector<std::string> solvers{"native", "ipopt"};
  std::vector<int> threads{1, 2};
  bool write = false;
  bool compare_checksum = false;  // with --write: every measurement with and without
  int repeat = 1;                 // measurements per (solver, threads[, checksum])
  std::string scratch = "/tmp";
  OutputSettings output;
  bool print_config = false;
};

struct Row {
  std::string solver;
  int threads = 0;
  bool checksum = true;  // the file had Fletcher-32 checksums (with --write)
  BatchResult result;
};

// The wall time with checksums over the wall time without, for one (solver, threads):
// median, min and max over the pairs.
struct ChecksumCost {
  std::string solver;
  int threads = 0;
  size_t pairs = 0;
  double median = 0, min = 0, max = 0;
};

// Each pair is two adjacent runs of the same (solver, threads), so load drifts cancel.
std::vector<ChecksumCost> ChecksumCosts(const std::vector<Row>& rows) {
  std::map<std::pair<std::string, int>, std::vector<double>> ratios;
  for (size_t i = 0; i + 1 < rows.size(); ++i) {
    const Row& on = rows[i];
    const Row& off = rows[i + 1];
    if (on.checksum && !off.checksum && on.solver == off.solver && on.threads == off.threads) {
      ratios[{on.solver, on.threads}].push_back(on.result.wall_time_s / off.result.wall_time_s);
    }
  }
  std::vector<ChecksumCost> costs;
  for (auto& [key, r] : ratios) {
    std::sort(r.begin(), r.end());
    const double median = r.size() % 2 == 1 ? r[r.size() / 2]
                                             : 0.5 * (r[r.size() / 2 - 1] + r[r.size() / 2]);
    costs.push_back({key.first, key.second, r.size(), median, r.front(), r.back()});
  }
  return costs;
}

void PrintChecksumCost(const std::vector<ChecksumCost>& costs) {
  fmt::print("\nchecksum cost: wall time with / without Fletcher-32 (median of {} pairs)\n",
             costs.empty() ? 0 : costs.front().pairs);
  for (const ChecksumCost& c : costs)
    fmt::print("{:<8} {} thread(s): {:.3f} (min {:.3f}, max {:.3f})\n", c.solver, c.threads,
               c.median, c.min, c.max);
}

// The measurements and their ratios, as the table and the --json document show them.
struct Summary {
  struct Line {
    const Row* row;
    double episodes_per_s, solves_per_s, mean_solve_us;
    double speedup;  // over the latest 1-thread row of the solver; NaN without one
  };
  struct Ratio {
    std::string solver, reference;
    int threads;
    double ratio;  // episodes/s of solver over reference
  };
  std::vector<Line> lines;
  std::vector<Ratio> ratios;
};

Summary Summarise(const std::vector<Row>& rows) {
  Summary s;
  std::map<std::string, double> one_thread_rate;
  std::map<int, std::map<std::string, double>> rate_by_threads;
  for (const Row& r : rows) {
    const double eps = r.result.episodes_done / r.result.wall_time_s;
    const double sps = r.result.metrics.solves / r.result.wall_time_s;
    if (r.threads == 1) one_thread_rate[r.solver] = eps;
    rate_by_threads[r.threads][r.solver] = eps;
    const auto it = one_thread_rate.find(r.solver);
    s.lines.push_back(
        {&r, eps, sps,
         1e6 * r.result.metrics.solve_time_s / std::max<int64_t>(r.result.metrics.solves, 1),
         it != one_thread_rate.end() ? eps / it->second : std::nan("")});
  }
  for (const auto& [threads, by_solver] : rate_by_threads) {
    for (const auto& [a, ra] : by_solver)
      for (const auto& [b, rb] : by_solver)
        if (a != b && a != "ipopt" && b == "ipopt") s.ratios.push_back({a, b, threads, ra / rb});
  }
  return s;
}

void PrintTable(const Summary& s, bool compare_checksum) {
  fmt::print("\n{:<8} {:>7} {:>9} {:>9} {:>12} {:>11} {:>13} {:>15}{}\n", "solver", "threads",
             "episodes", "wall [s]", "episodes/s", "solves/s", "mean solve", "speed-up vs 1",
             compare_checksum ? "  checksum" : "");
  for (const Summary::Line& l : s.lines) {
    const Row& r = *l.row;
    const std::string speedup = std::isnan(l.speedup) ? "-" : fmt::format("{:.2f}", l.speedup);
    fmt::print("{:<8} {:>7} {:>9} {:>9.2f} {:>12.2f} {:>11.0f} {:>10.1f} us {:>15}{}\n", r.solver,
               r.threads, r.result.episodes_done, r.result.wall_time_s, l.episodes_per_s,
               l.solves_per_s, l.mean_solve_us, speedup,
               compare_checksum ? (r.checksum ? "  on" : "  off") : "");
  }
  for (const Summary::Ratio& r : s.ratios)
    fmt::print("{}/{} throughput ratio at {} thread(s): {:.1f}\n", r.solver, r.reference,
               r.threads, r.ratio);
}

// The --json document (docs/json.md).
nlohmann::ordered_json BenchJson(const Summary& s, const std::vector<ChecksumCost>& costs,
                                 const BenchOptions& o) {
  nlohmann::ordered_json measurements = nlohmann::ordered_json::array();
  for (const Summary::Line& l : s.lines) {
    const Row& r = *l.row;
    nlohmann::ordered_json m = {{"solver", r.solver},
                                {"threads", r.threads},
                                {"episodes", r.result.episodes_done},
                                {"wall_time_s", r.result.wall_time_s},
                                {"episodes_per_s", l.episodes_per_s},
                                {"solves_per_s", l.solves_per_s},
                                {"mean_solve_us", l.mean_solve_us},
                                {"speedup_vs_1_thread", JsonNumber(l.speedup)}};
    if (o.write) m["checksum"] = r.checksum;
    measurements.push_back(std::move(m));
  }
  nlohmann::ordered_json ratios = nlohmann::ordered_json::array();
  for (const Summary::Ratio& r : s.ratios)
    ratios.push_back({{"solver", r.solver}, {"reference", r.reference}, {"threads", r.threads},
                      {"ratio", r.ratio}});
  nlohmann::ordered_json doc = {{"agents", o.episode.num_agents()},
                                {"seed", o.episode.seed},
                                {"write", o.write},
                                {"repeat", o.repeat},
                                {"measurements", std::move(measurements)},
                                {"throughput_ratios", std::move(ratios)}};
  if (o.compare_checksum) {
    nlohmann::ordered_json c = nlohmann::ordered_json::array();
    for (const ChecksumCost& x : costs)
      c.push_back({{"solver", x.solver}, {"threads", x.threads}, {"pairs", x.pairs},
                   {"median", x.median}, {"min", x.min}, {"max", x.max}});
    doc["checksum_cost"] = std::move(c);
  }
  return doc;
}

void Bind(ConfigRegistry& reg, BenchOptions& o) {
  reg.Add("agents", o.episode.scenario.num_agents, ScenarioSettings::kNumAgentsBounds,
           "Agents per episode");
  reg.Add("episodes", o.episodes, "Episodes per measurement (solvers other than ipopt)")
      ->check(Within(Bounds::Above(0)));
  reg.Add("ipopt-episodes", o.ipopt_episodes, "Episodes per measurement with ipopt (slow)")
      ->check(Within(Bounds::Above(0)));
  reg.Add("solvers", o.solvers, "Solvers to measure, in order");
  reg.Add("threads", o.threads, "Thread counts to measure (integers, at most 4 x the usable cores)")
      ->check(Within(Bounds::AtLeast(1)));
  reg.Add("seed", o.episode.seed, "Run seed (every measurement runs the same episodes)");
  reg.AddFlag("write", o.write, "Also stream every episode to an HDF5 file in --scratch");
  reg.AddFlag("compare-checksum", o.compare_checksum,
               "With --write: run every measurement twice, with and without Fletcher-32 "
               "checksums, and print the wall-time ratio");
  reg.Add("repeat", o.repeat, "Repetitions of every measurement (the ratios are medians)")
      ->check(Within(Bounds::Closed(1, 1000)));
  reg.Add("scratch", o.scratch, "Directory for --write output (deleted afterwards)");
  RegisterOutputOptions(reg, o.output, "Print the measurements and ratios as JSON");
}

// Every measurement: each solver at each thread count (and with and without checksums),
// --repeat times; nullopt when interrupted.
std::optional<std::vector<Row>> Measure(BenchOptions& o, const CommandOutput& console) {
  const EpisodeSettings& es = o.episode;
  const PredictorSettings predictor;
  const std::vector<bool> checksums =
      o.compare_checksum ? std::vector<bool>{true, false} : std::vector<bool>{true};
  std::vector<Row> rows;
  for (int rep = 0; rep < o.repeat; ++rep) {
    for (const std::string& name : o.solvers) {
      SolverSettings solver;
      solver.kind = ParseSolverKind(name);
      for (const int t : o.threads) {
        for (const bool checksum : checksums) {
          BatchSettings b;
          b.threads = t;
          b.end_episode = name == "ipopt" ? o.ipopt_episodes : o.episodes;
          std::unique_ptr<H5Output> out;
          std::unique_ptr<EpisodeSetWriter> writer;
          if (o.write) {
            H5Settings h5;
            h5.checksum = checksum;
            out = H5Output::Create(o.scratch + "/endocp-bench.h5", h5);
            writer = out->BeginSet("/", MakeSetInfo(es, "endocp bench"));
          }
          if (console.progress())
            PrintErr("bench: {} at {} thread(s), {} episodes{} ...\n", name, b.threads,
                     b.end_episode,
                     o.write ? (checksum ? ", writing with checksums" : ", writing without") : "");
          Row row{name, b.threads, checksum,
                  RunBatch({es, solver, predictor, b}, writer.get(), {}, &g_cancel)};
          if (row.result.cancelled) return std::nullopt;
          rows.push_back(std::move(row));
          // `out` is destroyed uncommitted: the scratch file is removed.
        }
      }
    }
  }

  return rows;
}

int Run(BenchOptions& o, const ConfigRegistry& reg) {
  EpisodeSettings& es = o.episode;
  reg.Validate(es.scenario);  // N first, which the rest is checked against
  es.others_use_q = es.num_agents() > 2;
  reg.Validate(es);
  if (o.print_config) {
    fmt::print("{}", reg.ToToml("bench", false));
    return 0;
  }
  if (o.compare_checksum && !o.write) throw UsageError("--compare-checksum needs --write");
  for (const int t : o.threads) {
    if (t > MaxWorkerThreads())
      reg.Refuse(&o.threads, fmt::format("{} threads: at most 4 x the {} usable cores = {}", t,
                                         UsableCores(), MaxWorkerThreads()));
  }
  const CommandOutput console(o.output);
  const std::optional<std::vector<Row>> rows = Measure(o, console);
  if (!rows) return 130;
  const Summary summary = Summarise(*rows);
  const std::vector<ChecksumCost> costs = ChecksumCosts(*rows);
  if (console.tables()) {
    PrintTable(summary, o.compare_checksum);
    if (o.compare_checksum) PrintChecksumCost(costs);
  }
  console.Emit(BenchJson(summary, costs, o));
  return 0;
}

}  // namespace

std::function<int()> RegisterBench(CLI::App& app) {
  auto [opts, sub, reg] = AddSubcommand<BenchOptions>(
      app, "bench",
      "Measure end-to-end engine throughput (episodes/s, solves/s) for each solver at each\n"
      "thread count, on the same seeded episodes, and print the speed-ups and the solver\n"
      "throughput ratio. Example: endocp bench --solvers native ipopt --threads 1 2");
  Bind(*reg, *opts);
  AddPrintConfigFlag(sub, opts->print_config);
  return [opts = opts, reg = reg]() -> int { return Run(*opts, *reg); };
}

}  // namespace endocp::cli
