// Per-solve cost of the Ipopt backend on the H = 10 MPC problem.
//
//   cold: every solve starts from InitialGuess (zero controls rolled out from x0);
//   warm: closed loop — apply u_0, advance the obstacles one step, ShiftPlan the previous
//         solution and solve again, as the engine does every control step.
//
// Instances are fixed (seeded); problems, solvers and episodes are built outside the
// timed loop. items_per_second is solves per second; the "iterations" counter is the
// mean Ipopt iteration count per solve.

#include <cmath>
#include <memory>
#include <random>
#include <vector>

#include <benchmark/benchmark.h>

#include "solvers/mpc_problem.h"
#include "solvers/mpc_solver.h"

namespace endocp {
namespace {

constexpr int kHorizon = 10;
constexpr int kEpisodeSteps = 30;  // closed-loop steps before the warm episode restarts
constexpr int kNumInstances = 16;

MpcSettings BenchSettings() {
  MpcSettings s;
  s.horizon = kHorizon;
  return s;
}

// One episode start: the agent drives towards a goal ~6 m ahead while obstacles cross
// its path at constant velocity.
struct Scenario {
  MpcParameters params;
  Eigen::Vector2d obstacle_velocity[kMaxObstacles];
};

// Predictions of obstacle j from its position at the current step.
void PredictObstacle(const MpcSettings& s, const Eigen::Vector2d& now,
                     const Eigen::Vector2d& vel, MpcParameters& p, int j) {
  for (int k = 0; k < kMaxHorizon; ++k) {
    p.obstacle[j].col(k) = now + (k + 1) * s.model.dt * vel;
    p.tightening[j](k) = 0.02 * (k + 1);
  }
}

std::vector<Scenario> MakeScenarios(const MpcSettings& s, int num_obstacles) {
  std::mt19937 rng(20240601 + num_obstacles);
  std::uniform_real_distribution<double> unit(-1.0, 1.0);
  std::vector<Scenario> out(kNumInstances);
  for (Scenario& sc : out) {
    MpcParameters& p = sc.params;
    p.x0 << unit(rng), unit(rng), 0.3 * unit(rng), 1.0 + 0.5 * unit(rng);
    p.goal << 6.0 + unit(rng), unit(rng), 0.0, 0.0;
    p.num_obstacles = num_obstacles;
    for (int j = 0; j < num_obstacles; ++j) {
      // Starts beside the route and crosses it about 1.5–3 m ahead of the agent.
      const double side = j % 2 == 0 ? 1.0 : -1.0;
      const Eigen::Vector2d start(2.0 + 1.5 * j + 0.5 * unit(rng), 2.0 * side + 0.3 * unit(rng));
      sc.obstacle_velocity[j] << 0.2 * unit(rng), -side * (1.0 + 0.3 * unit(rng));
      PredictObstacle(s, start, sc.obstacle_velocity[j], p, j);
    }
  }
  return out;
}

void ReportCounters(benchmark::State& state, long solves, long iterations, long usable) {
  state.SetItemsProcessed(solves);
  state.counters["iterations"] = solves > 0 ? static_cast<double>(iterations) / solves : 0.0;
  state.counters["usable"] = solves > 0 ? static_cast<double>(usable) / solves : 0.0;
}

void BM_IpoptColdSolve(benchmark::State& state) {
  const MpcSettings settings = BenchSettings();
  const MpcProblem problem(settings);
  const std::vector<Scenario> scenarios =
      MakeScenarios(settings, static_cast<int>(state.range(0)));
  auto solver = MakeIpoptSolver(IpoptSettings{});
  MpcPlan plan;
  long solves = 0, iterations = 0, usable = 0;
  for (auto _ : state) {
    const MpcParameters& p = scenarios[solves % kNumInstances].params;
    problem.InitialGuess(p, plan);
    const SolveInfo info = solver->Solve(problem, p, plan);
    benchmark::DoNotOptimize(plan);
    iterations += info.iterations;
    usable += IsUsable(info.status) ? 1 : 0;
    ++solves;
  }
  ReportCounters(state, solves, iterations, usable);
}

void BM_IpoptWarmSolve(benchmark::State& state) {
  const MpcSettings settings = BenchSettings();
  const MpcProblem problem(settings);
  const std::vector<Scenario> scenarios =
      MakeScenarios(settings, static_cast<int>(state.range(0)));
  auto solver = MakeIpoptSolver(IpoptSettings{});

  MpcParameters p;
  Eigen::Vector2d obstacle_now[kMaxObstacles];
  MpcPlan plan;
  int scenario = 0, step = kEpisodeSteps;  // forces a restart on the first iteration
  auto restart = [&] {
    const Scenario& sc = scenarios[scenario++ % kNumInstances];
    p = sc.params;
    for (int j = 0; j < p.num_obstacles; ++j) obstacle_now[j] = p.obstacle[j].col(0);
    problem.InitialGuess(p, plan);
    // One untimed cold solve so that every timed solve starts from a previous solution.
    solver->Solve(problem, p, plan);
    step = 0;
  };

  long solves = 0, iterations = 0, usable = 0;
  for (auto _ : state) {
    state.PauseTiming();
    if (step >= kEpisodeSteps) restart();
    // Advance one control step: apply u_0 (the plant is the model), move the obstacles.
    p.x0 = plan.x.col(0);
    const Scenario& sc = scenarios[(scenario - 1) % kNumInstances];
    for (int j = 0; j < p.num_obstacles; ++j) {
      obstacle_now[j] += settings.model.dt * sc.obstacle_velocity[j];
      PredictObstacle(settings, obstacle_now[j], sc.obstacle_velocity[j], p, j);
    }
    state.ResumeTiming();

    problem.ShiftPlan(p, plan);
    const SolveInfo info = solver->Solve(problem, p, plan);
    benchmark::DoNotOptimize(plan);
    iterations += info.iterations;
    usable += IsUsable(info.status) ? 1 : 0;
    ++solves;
    ++step;
  }
  ReportCounters(state, solves, iterations, usable);
}

BENCHMARK(BM_IpoptColdSolve)->Arg(1)->Arg(2)->ArgName("obstacles")->Unit(benchmark::kMillisecond);
BENCHMARK(BM_IpoptWarmSolve)->Arg(1)->Arg(2)->ArgName("obstacles")->Unit(benchmark::kMillisecond);

}  // namespace
}  // namespace endocp
