// Per-solve cost of the native backend against Ipopt on the SAME warm-started instances
// (H = 10, 1 and 2 obstacles).
//
// A closed-loop-like sequence is prepared outside the timed loops: 16 scenarios (agent
// driving to a goal ~6 m ahead, obstacles crossing its path at constant velocity), each
// simulated for 30 control steps with the native solver (apply u_0, advance the
// obstacles, ShiftPlan). Every step stores its parameters and its warm start (the
// shifted previous solution). Both backends then solve exactly these (parameters, warm
// start) pairs in order; the cold solve that opens each scenario is untimed. The native
// solver solving the sequence in order also finds its own duals of the previous step
// (the "dual_hits" counter is the fraction of solves that did).
//
//   BM_NativeWarmSolve / BM_IpoptWarmSolve: items_per_second = solves per second;
//     counters: iterations (mean), usable (fraction), median_us (median SolveInfo time).
//   BM_NativeVsIpopt: one pass of both over the sequence, median time per solve of each
//     and their ratio (ipopt_over_native).

#include <algorithm>
#include <chrono>
#include <cmath>
#include <memory>
#include <random>
#include <vector>

#include <benchmark/benchmark.h>

#include "solvers/mpc_problem.h"
#include "solvers/mpc_solver.h"
#include "solvers/native_solver.h"

namespace endocp {
namespace {

constexpr int kHorizon = 10;
constexpr int kEpisodeSteps = 30;
constexpr int kNumScenarios = 16;

MpcSettings BenchSettings() {
  MpcSettings s;
  s.horizon = kHorizon;
  return s;
}

struct Instance {
  MpcParameters params;
  MpcPlan warm;       // shifted previous solution (InitialGuess at step 0)
  bool opens_episode;  // step 0: solved untimed, cold
};

void Predict(const MpcSettings& s, const Eigen::Vector2d& now, const Eigen::Vector2d& vel,
             MpcParameters& p, int j) {
  for (int k = 0; k < kMaxHorizon; ++k) {
    p.obstacle[j].col(k) = now + (k + 1) * s.model.dt * vel;
    p.tightening[j](k) = 0.02 * (k + 1);
  }
}

std::vector<Instance> MakeSequence(const MpcProblem& problem, int num_obstacles) {
  const MpcSettings& s = problem.settings();
  std::mt19937 rng(20240601 + num_obstacles);
  std::uniform_real_distribution<double> unit(-1.0, 1.0);
  NativeSolver solver;
  std::vector<Instance> out;
  out.reserve(kNumScenarios * kEpisodeSteps);
  for (int sc = 0; sc < kNumScenarios; ++sc) {
    MpcParameters p;
    p.x0 << unit(rng), unit(rng), 0.3 * unit(rng), 1.0 + 0.5 * unit(rng);
    p.goal << 6.0 + unit(rng), unit(rng), 0.0, 0.0;
    p.num_obstacles = num_obstacles;
    Eigen::Vector2d now[kMaxObstacles], vel[kMaxObstacles];
    for (int j = 0; j < num_obstacles; ++j) {
      const double side = j % 2 == 0 ? 1.0 : -1.0;
      now[j] << 2.0 + 1.5 * j + 0.5 * unit(rng), 2.0 * side + 0.3 * unit(rng);
      vel[j] << 0.2 * unit(rng), -side * (1.0 + 0.3 * unit(rng));
      Predict(s, now[j], vel[j], p, j);
    }
    MpcPlan plan;
    plan.valid = false;
    for (int step = 0; step < kEpisodeSteps; ++step) {
      problem.ShiftPlan(p, plan);  // InitialGuess at step 0
      out.push_back(Instance{p, plan, step == 0});
      solver.Solve(problem, p, plan);
      p.x0 = BicycleStep(s.model, p.x0, plan.u.col(0));
      for (int j = 0; j < num_obstacles; ++j) {
        now[j] += s.model.dt * vel[j];
        Predict(s, now[j], vel[j], p, j);
      }
    }
  }
  return out;
}

double Median(std::vector<double> v) {
  if (v.empty()) return 0.0;
  std::nth_element(v.begin(), v.begin() + v.size() / 2, v.end());
  return v[v.size() / 2];
}

// Solves the sequence in order, forever; only warm solves are timed.
void RunWarm(benchmark::State& state, MpcSolver& solver, bool native) {
  const MpcProblem problem(BenchSettings());
  const std::vector<Instance> seq = MakeSequence(problem, static_cast<int>(state.range(0)));
  std::vector<double> times;
  times.reserve(1 << 16);
  MpcPlan plan;
  size_t i = 0;
  long solves = 0, iterations = 0, usable = 0, hits = 0;
  for (auto _ : state) {
    if (seq[i].opens_episode) {
      state.PauseTiming();
      plan = seq[i].warm;
      solver.Solve(problem, seq[i].params, plan);
      i = (i + 1) % seq.size();
      state.ResumeTiming();
    }
    plan = seq[i].warm;
    const SolveInfo info = solver.Solve(problem, seq[i].params, plan);
    benchmark::DoNotOptimize(plan);
    iterations += info.iterations;
    usable += IsUsable(info.status) ? 1 : 0;
    if (native) hits += static_cast<NativeSolver&>(solver).last_report().warm_duals ? 1 : 0;
    if (times.size() < times.capacity()) times.push_back(info.solve_time_s);
    ++solves;
    i = (i + 1) % seq.size();
  }
  state.SetItemsProcessed(solves);
  const double n = solves > 0 ? static_cast<double>(solves) : 1.0;
  state.counters["iterations"] = iterations / n;
  state.counters["usable"] = usable / n;
  state.counters["median_us"] = 1e6 * Median(times);
  if (native) state.counters["dual_hits"] = hits / n;
}

void BM_NativeWarmSolve(benchmark::State& state) {
  NativeSolver solver;
  RunWarm(state, solver, true);
}

void BM_IpoptWarmSolve(benchmark::State& state) {
  auto solver = MakeIpoptSolver(IpoptSettings{});
  RunWarm(state, *solver, false);
}

// One pass of each backend over the same warm solves (8 scenarios × 29 steps), timed per
// solve with SolveInfo::solve_time_s; reports both medians and their ratio.
void BM_NativeVsIpopt(benchmark::State& state) {
  const MpcProblem problem(BenchSettings());
  std::vector<Instance> seq = MakeSequence(problem, static_cast<int>(state.range(0)));
  seq.resize(seq.size() / 2);
  for (auto _ : state) {
    std::vector<double> native_times, ipopt_times;
    NativeSolver native;
    auto ipopt = MakeIpoptSolver(IpoptSettings{});
    for (MpcSolver* solver : {static_cast<MpcSolver*>(&native), ipopt.get()}) {
      std::vector<double>& times = solver == &native ? native_times : ipopt_times;
      for (const Instance& in : seq) {
        MpcPlan plan = in.warm;
        const SolveInfo info = solver->Solve(problem, in.params, plan);
        if (!in.opens_episode) times.push_back(info.solve_time_s);
      }
    }
    const double mn = Median(native_times), mi = Median(ipopt_times);
    state.counters["native_median_us"] = 1e6 * mn;
    state.counters["ipopt_median_us"] = 1e6 * mi;
    state.counters["ipopt_over_native"] = mi / mn;
    state.SetItemsProcessed(static_cast<long>(native_times.size() + ipopt_times.size()));
  }
}

BENCHMARK(BM_NativeWarmSolve)->Arg(1)->Arg(2)->ArgName("obstacles")->Unit(benchmark::kMicrosecond);
BENCHMARK(BM_IpoptWarmSolve)->Arg(1)->Arg(2)->ArgName("obstacles")->Unit(benchmark::kMicrosecond);
BENCHMARK(BM_NativeVsIpopt)->Arg(1)->Arg(2)->ArgName("obstacles")->Iterations(1)->Unit(benchmark::kMillisecond);

}  // namespace
}  // namespace endocp
