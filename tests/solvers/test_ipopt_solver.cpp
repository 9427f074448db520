// Tests of the Ipopt backend: Ipopt's own derivative checker on the problem, solutions
// with known qualitative answers, warm starts, status mapping, and concurrent use from
// several threads (which must serialise rather than crash).

#include <algorithm>
#include <atomic>
#include <chrono>
#include <cmath>
#include <cstdio>
#include <fstream>
#include <iterator>
#include <limits>
#include <random>
#include <sstream>
#include <string>
#include <thread>
#include <vector>

#include <unistd.h>

#include <gtest/gtest.h>

#include "solvers/mpc_problem.h"
#include "solvers/mpc_solver.h"
#include "tests/solvers/instances.h"

namespace endocp {
namespace {

IpoptSettings Quiet() { return IpoptSettings{}; }

// An obstacle moving at constant velocity from (x, y) at step 1.
void SetMovingObstacle(MpcParameters& p, int j, double x, double y, double vx, double vy,
                       double dt) {
  for (int k = 0; k < kMaxHorizon; ++k) {
    p.obstacle[j].col(k) << x + k * dt * vx, y + k * dt * vy;
    p.tightening[j](k) = 0.02 * k;
  }
}

// Random but well-posed instances: the agent moves, the goal is a few metres away and
// obstacles cross near its path (some predicted inside the margin).
MpcParameters RandomInstance(std::mt19937& rng, const MpcProblem& problem) {
  std::uniform_real_distribution<double> unit(-1.0, 1.0);
  MpcParameters p;
  p.x0 << 2 * unit(rng), 2 * unit(rng), M_PI * unit(rng), 1.0 + unit(rng);
  const double heading = p.x0(2) + 0.5 * unit(rng);
  const double range = 3.0 + 2.0 * unit(rng);
  p.goal << p.x0(0) + range * std::cos(heading), p.x0(1) + range * std::sin(heading),
      heading, 0.0;
  p.num_obstacles = std::uniform_int_distribution<int>(0, 2)(rng);
  for (int j = 0; j < p.num_obstacles; ++j) {
    const double ahead = 1.0 + 1.0 * unit(rng);
    SetMovingObstacle(p, j, p.x0(0) + ahead * std::cos(heading) + unit(rng),
                      p.x0(1) + ahead * std::sin(heading) + unit(rng), unit(rng), unit(rng),
                      problem.settings().model.dt);
  }
  return p;
}

// "a.b.c" with `parts` non-empty runs of digits.
bool IsDottedVersion(const std::string& v, int parts) {
  int seen = 0;
  size_t i = 0;
  while (i < v.size()) {
    const size_t start = i;
    while (i < v.size() && v[i] >= '0' && v[i] <= '9') ++i;
    if (i == start) return false;
    ++seen;
    if (i == v.size()) break;
    if (v[i] != '.' || ++i == v.size()) return false;
  }
  return seen == parts;
}

std::string ReadFile(const std::string& path) {
  std::ifstream in(path);
  return std::string(std::istreambuf_iterator<char>(in), std::istreambuf_iterator<char>());
}

TEST(IpoptSolver, VersionAndName) {
  EXPECT_TRUE(IsDottedVersion(IpoptVersion(), 3)) << IpoptVersion();
  EXPECT_FALSE(IsDottedVersion("3.14", 3));
  EXPECT_FALSE(IsDottedVersion("3.14.", 3));
  EXPECT_FALSE(IsDottedVersion("3.x.4", 3));
  EXPECT_EQ(MakeIpoptSolver(Quiet())->Name(), "ipopt");
  SolverSettings settings;
  EXPECT_EQ(MakeSolver(settings)->Name(), "native");  // the default backend
  settings.kind = ParseSolverKind("ipopt");
  EXPECT_EQ(MakeSolver(settings)->Name(), "ipopt");
  EXPECT_THROW(ParseSolverKind("cplex"), std::invalid_argument);
}

TEST(IpoptSolver, InvalidOptionThrowsAtConstruction) {
  IpoptSettings s;
  s.derivative_test = "no-such-test";
  EXPECT_THROW(MakeIpoptSolver(s), std::invalid_argument);
}

// Ipopt's own checker compares our first and second derivatives against its finite
// differences at a perturbed starting point. The message asserted on is the one
// Ipopt 3.11.9 writes when every entry is within derivative_test_tol.
TEST(IpoptSolver, DerivativeCheckerFindsNoErrors) {
  char path[] = "/tmp/endocp_ipopt_derivcheck_XXXXXX";
  const int fd = mkstemp(path);
  ASSERT_GE(fd, 0);
  close(fd);

  IpoptSettings s;
  s.derivative_test = "second-order";
  s.output_file = path;
  MpcSettings ms;
  // Ipopt's checker uses forward differences with a 1e-8 relative step, so its error on
  // ∇J grows like ε·|J|/1e-8. With ρ = 1000 and a slack of a few m², |J| ~ 1e4 and the
  // checker flags exact gradients at ~3e-4 (above its 1e-4 tolerance). A smaller ρ keeps
  // the slacks active while |J| stays small enough for a meaningful check.
  ms.slack_penalty = 10.0;
  const MpcProblem problem(ms);
  MpcParameters p;
  p.x0 << 0.0, 0.0, 0.2, 1.0;
  p.goal << 4.0, 1.0, 0.0, 0.0;
  p.num_obstacles = 2;
  SetMovingObstacle(p, 0, 1.5, 0.3, -0.5, 0.1, ms.model.dt);
  SetStaticObstacle(p, 1, 0.4, -0.6, 0.1);  // inside the margin: slack active
  MpcPlan plan;
  problem.InitialGuess(p, plan);
  {
    auto solver = MakeIpoptSolver(s);
    const SolveInfo info = solver->Solve(problem, p, plan);
    EXPECT_EQ(info.status, SolveStatus::kConverged);
  }  // the destructor closes the output file
  const std::string log = ReadFile(path);
  std::remove(path);
  EXPECT_NE(log.find("Starting derivative checker for first derivatives."), std::string::npos)
      << log.substr(0, 2000);
  EXPECT_NE(log.find("Starting derivative checker for second derivatives."), std::string::npos);
  EXPECT_NE(log.find("No errors detected by derivative checker."), std::string::npos)
      << log.substr(0, 4000);
  EXPECT_EQ(log.find("Derivative checker detected"), std::string::npos);
}

// At print_level 0 neither the banner nor the exit message reaches stdout.
TEST(IpoptSolver, SilentAtPrintLevelZero) {
  const MpcProblem problem{MpcSettings{}};
  MpcParameters p;
  p.goal << 3.0, 0.0, 0.0, 0.0;
  MpcPlan plan;
  problem.InitialGuess(p, plan);
  testing::internal::CaptureStdout();
  {
    auto solver = MakeIpoptSolver(Quiet());
    solver->Solve(problem, p, plan);
  }
  fflush(stdout);
  EXPECT_EQ(testing::internal::GetCapturedStdout(), "");
}

// The paper's MPC cost (Appendix, "MPC Cost Function") written out from its constants,
// sharing no code with MpcProblem: Σ_k (x_{k+1} − x_g)ᵀQ(x_{k+1} − x_g) + u_kᵀRu_k +
// 0.01 v_{k+1}, plus (x_H − x_g)ᵀQ_T(x_H − x_g) and ρ = 1000 per unit of collision slack.
double PaperObjective(const MpcPlan& plan, const Eigen::Vector4d& goal, int h, int obstacles) {
  const double q[4] = {1.0, 1.0, 0.001, 0.1}, r[2] = {0.001, 0.01};
  const double qt[4] = {5.0, 5.0, 0.01, 5.5};
  double j = 0;
  for (int k = 0; k < h; ++k) {
    for (int i = 0; i < 4; ++i) j += q[i] * (plan.x(i, k) - goal(i)) * (plan.x(i, k) - goal(i));
    for (int i = 0; i < 2; ++i) j += r[i] * plan.u(i, k) * plan.u(i, k);
    j += 0.01 * plan.x(3, k);
    for (int o = 0; o < obstacles; ++o) j += 1000.0 * plan.slack(o, k);
  }
  for (int i = 0; i < 4; ++i)
    j += qt[i] * (plan.x(i, h - 1) - goal(i)) * (plan.x(i, h - 1) - goal(i));
  return j;
}

TEST(IpoptSolver, LoneAgentAcceleratesTowardsGoal) {
  const MpcProblem problem{MpcSettings{}};
  MpcParameters p;  // at rest at the origin, heading +x
  p.goal << 3.0, 0.0, 0.0, 0.0;
  MpcPlan plan;
  problem.InitialGuess(p, plan);
  auto solver = MakeIpoptSolver(Quiet());
  const SolveInfo info = solver->Solve(problem, p, plan);
  ASSERT_EQ(info.status, SolveStatus::kConverged);
  EXPECT_GT(info.iterations, 0);
  EXPECT_GT(info.solve_time_s, 0.0);
  EXPECT_GT(plan.u(1, 0), 0.5);               // accelerates
  EXPECT_NEAR(plan.u(0, 0), 0.0, 1e-6);       // straight at the goal: no steering
  EXPECT_GT(plan.x(0, problem.horizon() - 1), 0.1);  // and moves towards it
  EXPECT_LT(problem.ConstraintViolation(p, plan), 1e-6);
  EXPECT_LT(info.constraint_violation, 1e-6);
  const double paper = PaperObjective(plan, p.goal, problem.horizon(), 0);
  EXPECT_NEAR(info.objective, paper, 1e-9 * std::abs(paper));
  // The initial guess (standing still) is worse than the solution.
  MpcPlan guess;
  problem.InitialGuess(p, guess);
  EXPECT_LT(info.objective, PaperObjective(guess, p.goal, problem.horizon(), 0));
}

// The straight path to the goal runs into a static obstacle: the collision constraint
// becomes active and is met without slack, at a cost over the obstacle-free solution.
TEST(IpoptSolver, StaticObstacleConstraintIsActiveAndSatisfied) {
  const MpcSettings ms;
  const MpcProblem problem(ms);
  MpcParameters free;
  free.goal << 3.0, 0.0, 0.0, 0.0;
  MpcParameters blocked = free;
  blocked.num_obstacles = 1;
  SetStaticObstacle(blocked, 0, 1.2, 0.1);  // slightly off-axis: no symmetric saddle

  auto solver = MakeIpoptSolver(Quiet());
  MpcPlan free_plan, plan;
  problem.InitialGuess(free, free_plan);
  problem.InitialGuess(blocked, plan);
  const SolveInfo free_info = solver->Solve(problem, free, free_plan);
  const SolveInfo info = solver->Solve(problem, blocked, plan);
  ASSERT_EQ(free_info.status, SolveStatus::kConverged);
  ASSERT_EQ(info.status, SolveStatus::kConverged);

  // Without the constraint the agent would come closer than d_safe.
  EXPECT_LT(MinDistance(problem, blocked, free_plan, 0), ms.safe_distance - 0.05);
  // With it, every step keeps d_safe, with no slack used, and it is active.
  for (int k = 0; k < problem.horizon(); ++k) {
    const double d = std::hypot(plan.x(0, k) - 1.2, plan.x(1, k) - 0.1);
    EXPECT_GE(d, ms.safe_distance - 1e-6) << "k=" << k;
  }
  EXPECT_NEAR(MinDistance(problem, blocked, plan, 0), ms.safe_distance, 1e-4);
  EXPECT_LT(MaxSlack(problem, blocked, plan), 1e-6);
  EXPECT_LT(problem.MaxMarginShortfall(blocked, plan), 1e-6);
  EXPECT_LT(info.constraint_violation, 1e-6);
  EXPECT_GE(info.objective, free_info.objective);
}

// An obstacle predicted on top of the agent cannot be avoided within one step: the
// softened problem still converges, reports the shortfall as slack, and stays finite.
TEST(IpoptSolver, ObstacleOnAgentIsSoftenedWithSlack) {
  const MpcSettings ms;
  const MpcProblem problem(ms);
  MpcParameters p;
  p.x0 << 1.0, -1.0, 0.5, 0.5;
  p.goal << 4.0, 1.0, 0.0, 0.0;
  p.num_obstacles = 1;
  SetStaticObstacle(p, 0, 1.0, -1.0);
  MpcPlan plan;
  problem.InitialGuess(p, plan);
  auto solver = MakeIpoptSolver(Quiet());
  const SolveInfo info = solver->Solve(problem, p, plan);
  ASSERT_EQ(info.status, SolveStatus::kConverged);
  EXPECT_TRUE(PlanFinite(problem, plan));
  EXPECT_GT(plan.slack(0, 0), 0.5);  // x_1 is at most 0.1 m from the obstacle
  EXPECT_GT(MaxSlack(problem, p, plan), 0.5);
  EXPECT_LT(info.constraint_violation, 1e-6);
  // The slacks are the exact shortfalls (the L1 penalty makes them as small as possible).
  for (int k = 0; k < problem.horizon(); ++k) {
    const double shortfall =
        std::max(0.0, -problem.CollisionValue(p, 0, k + 1, plan.x(0, k), plan.x(1, k)));
    EXPECT_NEAR(plan.slack(0, k), shortfall, 1e-6) << "k=" << k;
  }
}

// Warm-starting from the previous solution costs no more iterations than a cold start.
TEST(IpoptSolver, WarmStartNeedsNoMoreIterationsThanColdStart) {
  const MpcSettings ms;
  const MpcProblem problem(ms);
  auto solver = MakeIpoptSolver(Quiet());
  std::mt19937 rng(2024);
  int warm_total = 0, cold_total = 0;
  for (int trial = 0; trial < 5; ++trial) {
    SCOPED_TRACE(::testing::Message() << "trial " << trial);
    MpcParameters p = RandomInstance(rng, problem);
    MpcPlan previous;
    problem.InitialGuess(p, previous);
    ASSERT_EQ(solver->Solve(problem, p, previous).status, SolveStatus::kConverged);

    // A slightly perturbed problem (state estimate and predictions moved).
    MpcParameters q = p;
    q.x0 += State(0.01, -0.01, 0.005, 0.02);
    for (int j = 0; j < q.num_obstacles; ++j) q.obstacle[j].array() += 0.02;

    MpcPlan cold;
    problem.InitialGuess(q, cold);
    const SolveInfo cold_info = solver->Solve(problem, q, cold);
    MpcPlan warm = previous;
    const SolveInfo warm_info = solver->Solve(problem, q, warm);
    ASSERT_EQ(cold_info.status, SolveStatus::kConverged);
    ASSERT_EQ(warm_info.status, SolveStatus::kConverged);
    EXPECT_LE(warm_info.iterations, cold_info.iterations);
    EXPECT_NEAR(warm_info.objective, cold_info.objective,
                1e-5 * std::max(1.0, std::abs(cold_info.objective)));
    warm_total += warm_info.iterations;
    cold_total += cold_info.iterations;
  }
  RecordProperty("warm_iterations", warm_total);
  RecordProperty("cold_iterations", cold_total);
}

TEST(IpoptSolver, IterationCapMapsToMaxIterations) {
  IpoptSettings s;
  s.max_iterations = 1;
  const MpcProblem problem{MpcSettings{}};
  MpcParameters p;
  p.goal << 3.0, 2.0, 0.0, 0.0;
  p.num_obstacles = 1;
  SetStaticObstacle(p, 0, 1.0, 0.5);
  MpcPlan plan;
  problem.InitialGuess(p, plan);
  auto solver = MakeIpoptSolver(s);
  const SolveInfo info = solver->Solve(problem, p, plan);
  EXPECT_EQ(info.status, SolveStatus::kMaxIterations);
  EXPECT_TRUE(IsUsable(info.status));
  EXPECT_EQ(info.iterations, 1);
  EXPECT_TRUE(PlanFinite(problem, plan));  // the last iterate came back
}

TEST(IpoptSolver, NonFiniteParametersAreRejectedWithoutSolving) {
  const MpcProblem problem{MpcSettings{}};
  auto solver = MakeIpoptSolver(Quiet());
  MpcParameters good;
  good.goal << 3.0, 0.0, 0.0, 0.0;
  good.num_obstacles = 1;
  SetStaticObstacle(good, 0, 1.0, 1.0);

  MpcPlan guess;
  problem.InitialGuess(good, guess);
  auto expect_rejected = [&](const MpcParameters& bad, const char* what) {
    MpcPlan plan = guess;
    const SolveInfo info = solver->Solve(problem, bad, plan);
    EXPECT_EQ(info.status, SolveStatus::kInvalidInput) << what;
    EXPECT_EQ(info.iterations, 0) << what;
    EXPECT_EQ(plan.u, guess.u) << what << ": plan must be untouched";
    EXPECT_EQ(plan.x, guess.x) << what << ": plan must be untouched";
  };
  const double nan = std::numeric_limits<double>::quiet_NaN();
  MpcParameters bad = good;
  bad.x0(0) = nan;
  expect_rejected(bad, "NaN x0");
  bad = good;
  bad.goal(1) = std::numeric_limits<double>::infinity();
  expect_rejected(bad, "inf goal");
  bad = good;
  bad.obstacle[0](1, problem.horizon() - 1) = nan;
  expect_rejected(bad, "NaN track");
  bad = good;
  bad.tightening[0](0) = nan;
  expect_rejected(bad, "NaN tightening");

  // Garbage beyond the horizon or in inactive obstacles is never read: still solved.
  MpcParameters ok = good;
  ok.obstacle[0](0, problem.horizon()) = nan;
  ok.obstacle[3](0, 0) = nan;
  MpcPlan plan = guess;
  EXPECT_EQ(solver->Solve(problem, ok, plan).status, SolveStatus::kConverged);
}

// A NaN-filled or never-filled warm start falls back to the cold start.
TEST(IpoptSolver, BadWarmStartFallsBackToInitialGuess) {
  const MpcProblem problem{MpcSettings{}};
  auto solver = MakeIpoptSolver(Quiet());
  MpcParameters p;
  p.goal << 3.0, 0.0, 0.0, 0.0;
  MpcPlan unset;  // valid == false
  EXPECT_EQ(solver->Solve(problem, p, unset).status, SolveStatus::kConverged);
  MpcPlan nan_plan;
  problem.InitialGuess(p, nan_plan);
  nan_plan.x(2, 3) = std::numeric_limits<double>::quiet_NaN();
  EXPECT_EQ(solver->Solve(problem, p, nan_plan).status, SolveStatus::kConverged);
  EXPECT_TRUE(PlanFinite(problem, nan_plan));
}

// ---------------------------------------------------------------- threads

struct Outcome {
  SolveStatus status = SolveStatus::kNotSolved;
  int iterations = 0;
  double objective = 0.0;
  MpcPlan plan;
};

Outcome SolveOne(MpcSolver& solver, const MpcProblem& problem, const MpcParameters& p) {
  Outcome out;
  problem.InitialGuess(p, out.plan);
  const SolveInfo info = solver.Solve(problem, p, out.plan);
  out.status = info.status;
  out.iterations = info.iterations;
  out.objective = info.objective;
  return out;
}

class IpoptSolverThreads : public ::testing::TestWithParam<int> {};

// Each thread owns its solver (as an engine worker would) and solves its own instances
// concurrently with the others. The process-wide lock must keep MUMPS from crashing,
// and serialising must not change any answer.
TEST_P(IpoptSolverThreads, ConcurrentSolvesMatchSingleThreaded) {
  const int num_threads = GetParam();
  constexpr int kPerThread = 30;
  const MpcProblem problem{MpcSettings{}};
  std::mt19937 rng(77 + num_threads);
  std::vector<MpcParameters> instances;
  for (int i = 0; i < num_threads * kPerThread; ++i) {
    instances.push_back(RandomInstance(rng, problem));
  }

  std::vector<Outcome> reference(instances.size());
  {
    auto solver = MakeIpoptSolver(Quiet());
    for (size_t i = 0; i < instances.size(); ++i) {
      reference[i] = SolveOne(*solver, problem, instances[i]);
    }
  }

  std::vector<Outcome> concurrent(instances.size());
  std::vector<std::thread> threads;
  for (int t = 0; t < num_threads; ++t) {
    threads.emplace_back([&, t] {
      // Construction and destruction run concurrently with other threads' solves too.
      auto solver = MakeIpoptSolver(Quiet());
      for (size_t i = t; i < instances.size(); i += num_threads) {
        concurrent[i] = SolveOne(*solver, problem, instances[i]);
      }
    });
  }
  for (auto& th : threads) th.join();

  const int h = problem.horizon();
  for (size_t i = 0; i < instances.size(); ++i) {
    SCOPED_TRACE(::testing::Message() << "instance " << i);
    EXPECT_EQ(reference[i].status, SolveStatus::kConverged);
    EXPECT_EQ(concurrent[i].status, SolveStatus::kConverged);
    EXPECT_EQ(concurrent[i].iterations, reference[i].iterations);
    EXPECT_NEAR(concurrent[i].objective, reference[i].objective, 1e-9);
    EXPECT_LE((concurrent[i].plan.u.leftCols(h) - reference[i].plan.u.leftCols(h))
                  .cwiseAbs().maxCoeff(), 1e-9);
    EXPECT_LE((concurrent[i].plan.x.leftCols(h) - reference[i].plan.x.leftCols(h))
                  .cwiseAbs().maxCoeff(), 1e-9);
  }
}

INSTANTIATE_TEST_SUITE_P(Threads, IpoptSolverThreads, ::testing::Values(2, 4));

// The lock itself: with several threads calling Solve at once (their calls overlap in
// time, each waiting at the lock), the backend's in-region counter must never see two
// threads inside the locked region, and every construction, solve and destruction must
// have entered it.
TEST(IpoptSolverLock, AtMostOneSolveIsInsideTheLockedRegion) {
  constexpr int kThreads = 4;
  constexpr int kPerThread = 8;
  const MpcProblem problem{MpcSettings{}};
  std::mt19937 rng(2026);
  std::vector<MpcParameters> instances;
  for (int i = 0; i < kThreads * kPerThread; ++i) instances.push_back(RandomInstance(rng, problem));

  using Clock = std::chrono::steady_clock;
  struct Call {
    int thread;
    Clock::time_point begin, end;
  };
  std::vector<Call> calls(instances.size());
  std::atomic<int> ready{0};
  ResetIpoptLockStatistics();
  std::vector<std::thread> threads;
  for (int t = 0; t < kThreads; ++t) {
    threads.emplace_back([&, t] {
      auto solver = MakeIpoptSolver(Quiet());
      // Every thread starts solving at the same moment.
      ready.fetch_add(1);
      while (ready.load() < kThreads) std::this_thread::yield();
      for (size_t i = t; i < instances.size(); i += kThreads) {
        MpcPlan plan;
        problem.InitialGuess(instances[i], plan);
        calls[i].thread = t;
        calls[i].begin = Clock::now();
        solver->Solve(problem, instances[i], plan);
        calls[i].end = Clock::now();
      }
    });
  }
  for (auto& th : threads) th.join();
  const IpoptLockStats stats = IpoptLockStatistics();

  // Calls of different threads that overlapped in time: without them the counter could
  // not have seen two threads even with no lock, and the check below would prove nothing.
  int overlapping = 0;
  for (const Call& a : calls)
    for (const Call& b : calls)
      if (a.thread < b.thread && a.begin < b.end && b.begin < a.end) ++overlapping;
  EXPECT_GE(overlapping, kThreads * kPerThread / 2);
  EXPECT_EQ(stats.max_inside, 1) << "two Ipopt calls were inside the lock at once";
  EXPECT_EQ(stats.entries, kThreads * (kPerThread + 2));  // construct, solves, destroy
}

}  // namespace
}  // namespace endocp
