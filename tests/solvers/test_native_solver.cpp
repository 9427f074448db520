// Tests of the native structured backend (solvers/native_solver.h) against independent
// references: a dense KKT solve of the linear-quadratic case, Ipopt on active-constraint,
// infeasible-start and 1000 random instances, the KKT conditions evaluated with the
// problem's own flat derivatives, plus allocation, threading, warm-start and status tests.
//
// The no-allocation test needs Eigen's malloc guard inside the code that solves. The
// guard only exists in translation units compiled with EIGEN_RUNTIME_NO_MALLOC, so this
// file includes eigen_malloc_guard.h before any Eigen header, and links
// endocp_native_nomalloc: the native core's files compiled again with that same header
// (tests/CMakeLists.txt). native_core.h then names that guarded copy, in its own inline
// namespace (no ODR clash with the copy in endocp_solvers). The header redefines
// eigen_assert to count the guard's failures because Release builds compile the default
// one away. Independently of Eigen, global operator new is replaced below to count every
// C++ heap allocation in the process, which covers the library's NativeSolver as well.

#include "tests/solvers/eigen_malloc_guard.h"

#include <algorithm>
#include <atomic>
#include <cmath>
#include <cstdio>
#include <cstdlib>
#include <limits>
#include <memory>
#include <new>
#include <random>
#include <thread>
#include <vector>

#include <Eigen/Dense>
#include <gtest/gtest.h>

#include "solvers/mpc_problem.h"
#include "solvers/mpc_solver.h"
#include "solvers/native_core.h"
#include "solvers/native_solver.h"
#include "tests/solvers/instances.h"
#include "tests/test_sizes.h"

// ---------------------------------------------------------------- allocation counters

// The replacements below pair malloc/posix_memalign with free consistently; GCC cannot see
// that once they are inlined into std::allocator and warns.
#pragma GCC diagnostic ignored "-Wmismatched-new-delete"

namespace endocp_test {
std::atomic<long> g_new_calls{0};
}  // namespace endocp_test

void* operator new(std::size_t n) {
  ++endocp_test::g_new_calls;
  if (void* p = std::malloc(n == 0 ? 1 : n)) return p;
  throw std::bad_alloc();
}
void* operator new[](std::size_t n) {
  ++endocp_test::g_new_calls;
  if (void* p = std::malloc(n == 0 ? 1 : n)) return p;
  throw std::bad_alloc();
}
void* operator new(std::size_t n, const std::nothrow_t&) noexcept {
  ++endocp_test::g_new_calls;
  return std::malloc(n == 0 ? 1 : n);
}
void* operator new[](std::size_t n, const std::nothrow_t&) noexcept {
  ++endocp_test::g_new_calls;
  return std::malloc(n == 0 ? 1 : n);
}
void* operator new(std::size_t n, std::align_val_t a) {
  ++endocp_test::g_new_calls;
  void* p = nullptr;
  if (posix_memalign(&p, std::max(sizeof(void*), static_cast<std::size_t>(a)), n == 0 ? 1 : n) == 0)
    return p;
  throw std::bad_alloc();
}
void* operator new[](std::size_t n, std::align_val_t a) { return operator new(n, a); }
void operator delete(void* p) noexcept { std::free(p); }
void operator delete[](void* p) noexcept { std::free(p); }
void operator delete(void* p, std::size_t) noexcept { std::free(p); }
void operator delete[](void* p, std::size_t) noexcept { std::free(p); }
void operator delete(void* p, std::align_val_t) noexcept { std::free(p); }
void operator delete[](void* p, std::align_val_t) noexcept { std::free(p); }
void operator delete(void* p, std::size_t, std::align_val_t) noexcept { std::free(p); }
void operator delete[](void* p, std::size_t, std::align_val_t) noexcept { std::free(p); }

namespace endocp {
namespace {

constexpr double kInfBound = 1e19;  // |bound| beyond this is "no bound" (flat view uses 2e19)

double RelDiff(double a, double ref) { return (a - ref) / std::max(1.0, std::abs(ref)); }

// Random instances of the brief: any heading, speed in [0, 2.5], goal 1–10 m away, 0–3
// obstacles starting within 3 m of the agent's straight path and moving at up to
// 1 m/s per axis (so predictions fall inside and outside the margin), q in [0, 1].
MpcParameters RandomInstance(std::mt19937& rng, const MpcProblem& problem) {
  std::uniform_real_distribution<double> u01(0.0, 1.0);
  MpcParameters p;
  p.x0 << 4 * u01(rng) - 2, 4 * u01(rng) - 2, M_PI * (2 * u01(rng) - 1), 2.5 * u01(rng);
  const double dir = M_PI * (2 * u01(rng) - 1), dist = 1.0 + 9.0 * u01(rng);
  p.goal << p.x0(0) + dist * std::cos(dir), p.x0(1) + dist * std::sin(dir),
      M_PI * (2 * u01(rng) - 1), 0.0;
  p.num_obstacles = std::uniform_int_distribution<int>(0, 3)(rng);
  const double dt = problem.settings().model.dt;
  for (int j = 0; j < p.num_obstacles; ++j) {
    const double along = 3.0 * u01(rng), side = 3.0 * (2 * u01(rng) - 1);
    const double c = std::cos(p.x0(2)), s = std::sin(p.x0(2));
    const double ox = p.x0(0) + along * c - side * s, oy = p.x0(1) + along * s + side * c;
    const double vx = 2 * u01(rng) - 1, vy = 2 * u01(rng) - 1;
    const double q0 = u01(rng), q1 = u01(rng);
    for (int k = 0; k < kMaxHorizon; ++k) {
      p.obstacle[j].col(k) << ox + (k + 1) * dt * vx, oy + (k + 1) * dt * vy;
      p.tightening[j](k) = q0 + (q1 - q0) * k / (kMaxHorizon - 1.0);
    }
  }
  return p;
}

// First-order optimality of `plan` with the solver's multipliers, evaluated only with the
// problem's flat view (derivatives verified against finite differences elsewhere):
//   stationarity ‖∇J + ∂gᵀλ − z_L + z_U‖∞, complementarity of bounds and collision rows,
//   and the smallest dual that must be ≥ 0 (z_L, z_U, −λ_collision).
struct FlatKkt {
  double stationarity = 0.0;
  double complementarity = 0.0;
  double min_dual = 0.0;
};

FlatKkt EvaluateFlatKkt(const MpcProblem& problem, const MpcParameters& p, const MpcPlan& plan,
                        const FlatMultipliers& mult) {
  const int m = p.num_obstacles;
  const int n = problem.NumVariables(m), nc = problem.NumConstraints(m);
  const int nnz = problem.NumJacobianNonzeros(m);
  std::vector<double> z(n), grad(n), lo(n), hi(n), g(nc), jac(nnz);
  std::vector<int> rows(nnz), cols(nnz);
  problem.PackPlan(plan, m, z.data());
  problem.FlatGradient(p, z.data(), grad.data());
  problem.FlatConstraints(p, z.data(), g.data());
  problem.JacobianStructure(m, rows.data(), cols.data());
  problem.JacobianValues(p, z.data(), jac.data());
  problem.VariableBounds(m, lo.data(), hi.data());
  std::vector<double> r = grad;
  for (int e = 0; e < nnz; ++e) r[cols[e]] += jac[e] * mult.constraint[rows[e]];
  FlatKkt out;
  out.min_dual = std::numeric_limits<double>::infinity();
  for (int i = 0; i < n; ++i) {
    r[i] += -mult.lower[i] + mult.upper[i];
    out.stationarity = std::max(out.stationarity, std::abs(r[i]));
    if (lo[i] > -kInfBound) {
      out.complementarity = std::max(out.complementarity, std::abs(mult.lower[i] * (z[i] - lo[i])));
      out.min_dual = std::min(out.min_dual, mult.lower[i]);
    }
    if (hi[i] < kInfBound) {
      out.complementarity = std::max(out.complementarity, std::abs(mult.upper[i] * (hi[i] - z[i])));
      out.min_dual = std::min(out.min_dual, mult.upper[i]);
    }
  }
  const int c = kNx + m;
  for (int k = 0; k < problem.horizon(); ++k) {
    for (int j = 0; j < m; ++j) {
      const int row = k * c + kNx + j;
      out.complementarity = std::max(out.complementarity, std::abs(mult.constraint[row] * g[row]));
      out.min_dual = std::min(out.min_dual, -mult.constraint[row]);
    }
  }
  return out;
}

FlatKkt SolverKkt(const NativeSolver& solver, const MpcProblem& problem, const MpcParameters& p,
                  const MpcPlan& plan) {
  auto mult = std::make_unique<FlatMultipliers>();
  solver.LastMultipliers(problem, p.num_obstacles, *mult);
  return EvaluateFlatKkt(problem, p, plan, *mult);
}

void ExpectKkt(const FlatKkt& kkt, const char* what) {
  EXPECT_LT(kkt.stationarity, 1e-5) << what;
  EXPECT_LT(kkt.complementarity, 1e-6) << what;
  EXPECT_GT(kkt.min_dual, -1e-9) << what;
}

double Quantile(std::vector<double> v, double q) {
  std::sort(v.begin(), v.end());
  return v[static_cast<size_t>(q * (v.size() - 1) + 0.5)];
}

// ---------------------------------------------------------------- settings, name

TEST(NativeSolver, NameFactoryAndSettingsValidation) {
  EXPECT_EQ(MakeNativeSolver(NativeSettings{})->Name(), "native");
  NativeSettings bad;
  bad.tolerance = -1.0;
  EXPECT_THROW(NativeSolver{bad}, std::invalid_argument);
  bad = NativeSettings{};
  bad.mu_superlinear_power = 2.5;
  EXPECT_THROW(MakeNativeSolver(bad), std::invalid_argument);
  bad = NativeSettings{};
  bad.acceptable_tolerance = 1e-12;  // below tolerance
  EXPECT_THROW(MakeNativeSolver(bad), std::invalid_argument);
  bad = NativeSettings{};
  bad.warm_far_error = std::numeric_limits<double>::quiet_NaN();
  EXPECT_THROW(MakeNativeSolver(bad), std::invalid_argument);
  bad = NativeSettings{};
  bad.warm_rescue_iterations = -1;
  EXPECT_THROW(MakeNativeSolver(bad), std::invalid_argument);
  bad = NativeSettings{};
  bad.mu_rescue = 0.0;
  EXPECT_THROW(MakeNativeSolver(bad), std::invalid_argument);
  NativeSettings never;  // infinity turns the far-start rescue off
  never.warm_far_error = std::numeric_limits<double>::infinity();
  EXPECT_NO_THROW(MakeNativeSolver(never));
}

// ---------------------------------------------------------------- linear-quadratic

// On the x-axis with heading 0 and the goal on the axis, the optimum keeps y = θ = φ = 0
// (mirror symmetry), where the bicycle is linear: X⁺ = X + Δ V, V⁺ = V + Δ a. The test
// builds that equality-constrained QP densely and solves its KKT system with an LU.
TEST(NativeSolver, LinearQuadraticCaseMatchesDenseKktSolution) {
  MpcSettings ms;
  ms.horizon = 12;
  ms.r_diag(1) = 1.0;  // a smooth answer that leaves every bound inactive
  const MpcProblem problem(ms);
  const int h = ms.horizon;
  const double dt = ms.model.dt, x0 = 0.0, v0 = 1.0, gx = 3.0;
  MpcParameters p;
  p.x0 << x0, 0.0, 0.0, v0;
  p.goal << gx, 0.0, 0.0, 0.0;

  // Unknowns ζ = [a_0..a_{H−1}, X_1..X_H, V_1..V_H]; cost ½ζᵀGζ + fᵀζ; Aζ = b.
  const int n = 3 * h;
  auto ia = [&](int k) { return k; };
  auto ix = [&](int k) { return h + k - 1; };      // X_k, k = 1..H
  auto iv = [&](int k) { return 2 * h + k - 1; };  // V_k
  Eigen::MatrixXd g = Eigen::MatrixXd::Zero(n, n), a = Eigen::MatrixXd::Zero(2 * h, n);
  Eigen::VectorXd f = Eigen::VectorXd::Zero(n), b = Eigen::VectorXd::Zero(2 * h);
  for (int k = 0; k < h; ++k) g(ia(k), ia(k)) = 2.0 * ms.r_diag(1);
  for (int k = 1; k <= h; ++k) {
    const double wx = ms.q_diag(0) + (k == h ? ms.qt_diag(0) : 0.0);
    const double wv = ms.q_diag(3) + (k == h ? ms.qt_diag(3) : 0.0);
    g(ix(k), ix(k)) = 2.0 * wx;
    f(ix(k)) = -2.0 * wx * gx;
    g(iv(k), iv(k)) = 2.0 * wv;
    f(iv(k)) = ms.speed_weight;
  }
  for (int k = 0; k < h; ++k) {  // X_{k+1} − X_k − Δ V_k = 0, V_{k+1} − V_k − Δ a_k = 0
    a(2 * k, ix(k + 1)) = 1.0;
    a(2 * k + 1, iv(k + 1)) = 1.0;
    a(2 * k + 1, ia(k)) = -dt;
    if (k == 0) {
      b(2 * k) = x0 + dt * v0;
      b(2 * k + 1) = v0;
    } else {
      a(2 * k, ix(k)) = -1.0;
      a(2 * k, iv(k)) = -dt;
      a(2 * k + 1, iv(k)) = -1.0;
    }
  }
  Eigen::MatrixXd kkt = Eigen::MatrixXd::Zero(n + 2 * h, n + 2 * h);
  kkt.topLeftCorner(n, n) = g;
  kkt.topRightCorner(n, 2 * h) = a.transpose();
  kkt.bottomLeftCorner(2 * h, n) = a;
  Eigen::VectorXd rhs(n + 2 * h);
  rhs << -f, b;
  const Eigen::VectorXd sol = kkt.fullPivLu().solve(rhs).head(n);
  // The reference is only the NLP's answer if it leaves every bound inactive.
  for (int k = 0; k < h; ++k) {
    ASSERT_GT(sol(ia(k)), ms.accel_min + 0.05);
    ASSERT_LT(sol(ia(k)), ms.accel_max - 0.05);
    ASSERT_GT(sol(iv(k + 1)), ms.speed_min + 0.05);
    ASSERT_LT(sol(iv(k + 1)), ms.speed_max - 0.05);
  }

  NativeSolver solver;
  MpcPlan plan;
  problem.InitialGuess(p, plan);
  const SolveInfo info = solver.Solve(problem, p, plan);
  ASSERT_EQ(info.status, SolveStatus::kConverged);
  double err = 0.0;
  // Dynamic copies: GCC's ASan build cannot see h <= kMaxHorizon and warns
  // (-Warray-bounds) about indexing the fixed-size plan in this loop.
  const Eigen::MatrixXd u = plan.u.leftCols(h), x = plan.x.leftCols(h);
  for (int k = 0; k < h; ++k) {
    err = std::max({err, std::abs(u(1, k) - sol(ia(k))), std::abs(u(0, k)),
                    std::abs(x(0, k) - sol(ix(k + 1))), std::abs(x(1, k)), std::abs(x(2, k)),
                    std::abs(x(3, k) - sol(iv(k + 1)))});
  }
  EXPECT_LT(err, 1e-6);
  const double j_ref = 0.5 * sol.dot(g * sol) + f.dot(sol) + h * ms.q_diag(0) * gx * gx +
                       ms.qt_diag(0) * gx * gx;
  EXPECT_NEAR(info.objective, j_ref, 1e-7 * std::abs(j_ref));
  EXPECT_LT(info.constraint_violation, 1e-8);
  ExpectKkt(SolverKkt(solver, problem, p, plan), "LQ");
}

// ---------------------------------------------------------------- active constraint

TEST(NativeSolver, StaticObstacleConstraintIsActiveWithZeroSlack) {
  const MpcSettings ms;
  const MpcProblem problem(ms);
  MpcParameters free;
  free.goal << 3.0, 0.0, 0.0, 0.0;
  MpcParameters blocked = free;
  blocked.num_obstacles = 1;
  SetStaticObstacle(blocked, 0, 1.2, 0.1);  // across the straight route

  NativeSolver solver;
  MpcPlan free_plan, plan;
  problem.InitialGuess(free, free_plan);
  problem.InitialGuess(blocked, plan);
  MpcPlan ipopt_plan = plan;
  const SolveInfo free_info = solver.Solve(problem, free, free_plan);
  const SolveInfo info = solver.Solve(problem, blocked, plan);
  ASSERT_EQ(free_info.status, SolveStatus::kConverged);
  ASSERT_EQ(info.status, SolveStatus::kConverged);
  const FlatKkt kkt = SolverKkt(solver, problem, blocked, plan);
  ExpectKkt(kkt, "active");

  EXPECT_LT(MinDistance(problem, blocked, free_plan, 0), ms.safe_distance - 0.05);
  EXPECT_NEAR(MinDistance(problem, blocked, plan, 0), ms.safe_distance, 1e-6);
  EXPECT_LT(MaxSlack(problem, blocked, plan), 1e-7);
  EXPECT_LT(problem.MaxMarginShortfall(blocked, plan), 1e-7);
  EXPECT_LT(info.constraint_violation, 1e-8);
  EXPECT_GE(info.objective, free_info.objective);

  auto ipopt = MakeIpoptSolver(IpoptSettings{});
  const SolveInfo ref = ipopt->Solve(problem, blocked, ipopt_plan);
  ASSERT_EQ(ref.status, SolveStatus::kConverged);
  EXPECT_NEAR(info.objective, ref.objective, 1e-6 * ref.objective);
  EXPECT_LT((plan.u.leftCols(ms.horizon) - ipopt_plan.u.leftCols(ms.horizon)).cwiseAbs().maxCoeff(),
            1e-3);
  EXPECT_LT((plan.x.leftCols(ms.horizon) - ipopt_plan.x.leftCols(ms.horizon)).cwiseAbs().maxCoeff(),
            1e-4);
}

// ---------------------------------------------------------------- infeasible starts

void ExpectSoftenedLikeIpopt(const MpcProblem& problem, const MpcParameters& p,
                             double min_first_slack, bool all_steps) {
  NativeSolver solver;
  auto ipopt = MakeIpoptSolver(IpoptSettings{});
  MpcPlan plan, ref_plan;
  problem.InitialGuess(p, plan);
  ref_plan = plan;
  const SolveInfo info = solver.Solve(problem, p, plan);
  const SolveInfo ref = ipopt->Solve(problem, p, ref_plan);
  ASSERT_EQ(info.status, SolveStatus::kConverged);
  ASSERT_EQ(ref.status, SolveStatus::kConverged);
  EXPECT_TRUE(PlanFinite(problem, plan));
  EXPECT_GT(plan.slack(0, 0), min_first_slack);
  EXPECT_LT(info.constraint_violation, 1e-8);
  EXPECT_LE(std::abs(RelDiff(info.objective, ref.objective)), 1e-4)
      << info.objective << " vs Ipopt " << ref.objective;
  for (int k = 0; k < problem.horizon(); ++k) {
    const double shortfall =
        std::max(0.0, -problem.CollisionValue(p, 0, k + 1, plan.x(0, k), plan.x(1, k)));
    EXPECT_NEAR(plan.slack(0, k), shortfall, 1e-7) << "k=" << k;  // L1: slack = shortfall
    if (all_steps) {
      EXPECT_GT(plan.slack(0, k), 0.1) << "k=" << k;
    }
  }
  ExpectKkt(SolverKkt(solver, problem, p, plan), "softened");
}

TEST(NativeSolver, ObstacleOnTopOfAgentConvergesWithPositiveSlack) {
  const MpcProblem problem{MpcSettings{}};
  MpcParameters p;
  p.x0 << 1.0, -1.0, 0.5, 0.5;
  p.goal << 4.0, 1.0, 0.0, 0.0;
  p.num_obstacles = 1;
  SetStaticObstacle(p, 0, 1.0, -1.0);
  ExpectSoftenedLikeIpopt(problem, p, 0.5, false);
}

TEST(NativeSolver, ObstacleInsideMarginAtEveryStepConvergesWithPositiveSlacks) {
  const MpcProblem problem{MpcSettings{}};
  MpcParameters p;
  p.x0 << 0.0, 0.0, 0.0, 1.0;
  p.goal << 5.0, 0.0, 0.0, 0.0;
  p.num_obstacles = 1;
  // Margin d_safe + q = 4 m around a point 0.5 m ahead: unreachable in H Δ = 1 s.
  SetStaticObstacle(p, 0, 0.5, 0.2, 3.0);
  ExpectSoftenedLikeIpopt(problem, p, 1.0, true);
}

// ---------------------------------------------------------------- 1000 random instances

// Both backends start from the same InitialGuess. On this nonconvex problem (heading,
// and the concave ℓ1 penalty inside the margins) two correct local solvers can end in
// different local minima. An instance where native ends more than 1e-4 above Ipopt is
// therefore checked to be such a case: native refining Ipopt's solution (small μ₀) must
// stay at Ipopt's objective (so native agrees on that minimum), and native's own point must
// satisfy the KKT conditions (so it is a genuine local solution, not a failure).
TEST(NativeSolver, RandomInstancesMatchIpopt) {
  constexpr int kInstances = endocp::test::Sized(1000, 250);  // tests/test_sizes.h
  const MpcProblem problem{MpcSettings{}};
  NativeSettings ns;
  ns.warm_start_duals = false;  // every instance is an independent cold solve
  NativeSolver native(ns);
  // Local refinement from a given point: a small barrier parameter and push keep the
  // iterate near it instead of re-centring (μ₀ = 3) as a cold start does.
  NativeSettings polish_settings = ns;
  polish_settings.mu_init = 1e-6;
  polish_settings.bound_push = 1e-6;
  NativeSolver polish(polish_settings);
  auto ipopt = MakeIpoptSolver(IpoptSettings{});
  std::mt19937 rng(20240917);
  std::vector<double> rel, viol;
  int native_converged = 0, ipopt_converged = 0, worse = 0, better = 0, with_slack = 0;
  int worse_explained = 0;
  long native_iterations = 0, ipopt_iterations = 0;
  double native_time = 0.0, ipopt_time = 0.0, worst_kkt = 0.0;
  for (int i = 0; i < kInstances; ++i) {
    const MpcParameters p = RandomInstance(rng, problem);
    MpcPlan plan, ref_plan;
    problem.InitialGuess(p, plan);
    ref_plan = plan;
    const SolveInfo info = native.Solve(problem, p, plan);
    const SolveInfo ref = ipopt->Solve(problem, p, ref_plan);
    native_converged += info.status == SolveStatus::kConverged;
    ipopt_converged += ref.status == SolveStatus::kConverged;
    EXPECT_EQ(info.status, SolveStatus::kConverged) << "instance " << i;
    EXPECT_EQ(ref.status, SolveStatus::kConverged) << "instance " << i;
    EXPECT_LE(info.constraint_violation, 1e-6) << "instance " << i;
    EXPECT_TRUE(PlanFinite(problem, plan)) << "instance " << i;
    const FlatKkt kkt = SolverKkt(native, problem, p, plan);
    worst_kkt = std::max(worst_kkt, kkt.stationarity);
    EXPECT_LT(kkt.stationarity, 1e-5) << "instance " << i;
    const double r = RelDiff(info.objective, ref.objective);
    rel.push_back(r);
    viol.push_back(info.constraint_violation);
    native_iterations += info.iterations;
    ipopt_iterations += ref.iterations;
    native_time += info.solve_time_s;
    ipopt_time += ref.solve_time_s;
    with_slack += MaxSlack(problem, p, plan) > 1e-6;
    better += r < -1e-4;
    if (r > 1e-4) {
      ++worse;
      MpcPlan from_ref = ref_plan;
      const SolveInfo again = polish.Solve(problem, p, from_ref);
      const bool explained = again.status == SolveStatus::kConverged &&
                             RelDiff(again.objective, ref.objective) <= 1e-4 &&
                             kkt.stationarity < 1e-5 && kkt.complementarity < 1e-6;
      worse_explained += explained;
      EXPECT_TRUE(explained) << "instance " << i << ": native " << info.objective
                             << ", Ipopt " << ref.objective << ", native from Ipopt's point "
                             << again.objective;
    }
  }
  std::printf(
      "[ native vs Ipopt ] %d instances, %d with slack > 0 | converged native %d, Ipopt %d\n"
      "  relative objective difference (native − Ipopt)/max(1,|Ipopt|):\n"
      "    min %.3g  median %.3g  95%% %.3g  max %.3g\n"
      "  native lower by > 1e-4: %d | higher by > 1e-4: %d (other local minimum: %d)\n"
      "  constraint violation: median %.3g  95%% %.3g  max %.3g | worst stationarity %.3g\n"
      "  mean iterations native %.1f, Ipopt %.1f | mean time native %.1f us, Ipopt %.1f us\n",
      kInstances, with_slack, native_converged, ipopt_converged, Quantile(rel, 0.0),
      Quantile(rel, 0.5), Quantile(rel, 0.95), Quantile(rel, 1.0), better, worse,
      worse_explained, Quantile(viol, 0.5), Quantile(viol, 0.95), Quantile(viol, 1.0),
      worst_kkt, double(native_iterations) / kInstances, double(ipopt_iterations) / kInstances,
      1e6 * native_time / kInstances, 1e6 * ipopt_time / kInstances);
  RecordProperty("worse_than_ipopt", worse);
  RecordProperty("better_than_ipopt", better);
  EXPECT_LE(worse, kInstances / 40) << "more than 2.5% of instances in a worse local minimum";
}

// ---------------------------------------------------------------- no heap allocation

// Solves of every shape (cold and warm, M = 0..7, H = 1..30, invalid input, a NaN warm
// start) with Eigen's malloc guard off and operator new counted: none may allocate.
TEST(NativeSolver, SolveNeverAllocates) {
  using endocp_test::g_eigen_assert_failures;
  using endocp_test::g_new_calls;
  // The guard works in this translation unit: a dynamic Eigen vector trips it.
  {
    const long before = g_eigen_assert_failures;
    Eigen::internal::set_is_malloc_allowed(false);
    Eigen::VectorXd probe(64);
    probe.setOnes();
    Eigen::internal::set_is_malloc_allowed(true);
    EXPECT_EQ(probe.sum(), 64.0);
    EXPECT_EQ(g_eigen_assert_failures - before, 1) << "EIGEN_RUNTIME_NO_MALLOC not effective";
    // And in the guarded copy of the native core's library.
    const long library_before = g_eigen_assert_failures;
    Eigen::internal::set_is_malloc_allowed(false);
    endocp_test::AllocateInGuardedLibrary();
    Eigen::internal::set_is_malloc_allowed(true);
    EXPECT_EQ(g_eigen_assert_failures - library_before, 1)
        << "guard not effective in endocp_native_nomalloc";
    const long new_before = g_new_calls;
    double* volatile probe_new = new double[4];  // volatile: the pair cannot be elided
    delete[] probe_new;
    EXPECT_EQ(g_new_calls - new_before, 1) << "operator new not counted";
  }

  std::mt19937 rng(4);
  bool regularized = false, corrected = false;  // the guarded solves cover these paths
  std::vector<MpcSettings> shapes(3);
  shapes[1].horizon = kMaxHorizon;
  shapes[2].horizon = 1;
  for (const MpcSettings& ms : shapes) {
    const MpcProblem problem(ms);
    // Built (and its workspace allocated) before the guarded region.
    native_detail::NativeCore core{NativeSettings{}};
    NativeSolver library_solver;
    std::vector<MpcParameters> instances;
    for (int m = 0; m <= kMaxObstacles; ++m) {
      MpcParameters p = RandomInstance(rng, problem);
      p.num_obstacles = m;
      for (int j = 0; j < m; ++j) {
        SetStaticObstacle(p, j, p.x0(0) + 0.8 * std::cos(j), p.x0(1) + 0.8 * std::sin(j), 0.1 * j);
      }
      instances.push_back(p);
    }
    // The first random instances of RandomInstancesMatchIpopt (some take a second-order
    // correction there).
    std::mt19937 random_rng(20240917);
    for (int i = 0; i < 60; ++i) instances.push_back(RandomInstance(random_rng, problem));
    MpcParameters invalid = instances[1];
    invalid.x0(0) = std::numeric_limits<double>::quiet_NaN();
    std::vector<MpcPlan> plans(instances.size()), library_plans(instances.size());

    const long asserts_before = g_eigen_assert_failures, new_before = g_new_calls;
    Eigen::internal::set_is_malloc_allowed(false);
    int usable = 0;
    for (size_t i = 0; i < instances.size(); ++i) {
      plans[i].valid = false;  // cold
      usable += IsUsable(core.Solve(problem, instances[i], plans[i]).status);
      regularized |= core.report().max_regularization > 0.0;
      corrected |= core.report().soc_accepted > 0;
      problem.ShiftPlan(instances[i], plans[i]);  // warm, with cached duals
      usable += IsUsable(core.Solve(problem, instances[i], plans[i]).status);
      library_plans[i].valid = false;
      usable += IsUsable(library_solver.Solve(problem, instances[i], library_plans[i]).status);
    }
    MpcPlan nan_plan = plans[2];
    nan_plan.x(0, 0) = std::numeric_limits<double>::quiet_NaN();
    usable += IsUsable(core.Solve(problem, instances[2], nan_plan).status);
    const SolveStatus rejected = core.Solve(problem, invalid, nan_plan).status;
    Eigen::internal::set_is_malloc_allowed(true);

    EXPECT_EQ(g_eigen_assert_failures - asserts_before, 0)
        << "H=" << ms.horizon << ": " << endocp_test::g_last_eigen_assert.load();
    EXPECT_EQ(g_new_calls - new_before, 0) << "H=" << ms.horizon;
    EXPECT_EQ(usable, 3 * static_cast<int>(instances.size()) + 1) << "H=" << ms.horizon;
    EXPECT_EQ(rejected, SolveStatus::kInvalidInput);
  }
  EXPECT_TRUE(regularized) << "no guarded solve needed δ > 0";
  EXPECT_TRUE(corrected) << "no guarded solve took a second-order correction";
}

// ---------------------------------------------------------------- threads

struct Outcome {
  SolveInfo info;
  MpcPlan plan;
};

Outcome SolveCold(MpcSolver& solver, const MpcProblem& problem, const MpcParameters& p) {
  Outcome out;
  problem.InitialGuess(p, out.plan);
  out.info = solver.Solve(problem, p, out.plan);
  return out;
}

bool SameBits(const Outcome& a, const Outcome& b, int h) {
  return a.info.status == b.info.status && a.info.iterations == b.info.iterations &&
         std::memcmp(&a.info.objective, &b.info.objective, sizeof(double)) == 0 &&
         std::memcmp(a.plan.u.data(), b.plan.u.data(), sizeof(double) * kNu * h) == 0 &&
         std::memcmp(a.plan.x.data(), b.plan.x.data(), sizeof(double) * kNx * h) == 0 &&
         std::memcmp(a.plan.slack.data(), b.plan.slack.data(),
                     sizeof(double) * kMaxObstacles * h) == 0;
}

// Two threads, each with its own solver, solve interleaved halves of the instances at
// the same time; every result must equal the single-threaded one bit for bit.
TEST(NativeSolver, TwoThreadsGiveBitIdenticalResults) {
  constexpr int kInstances = 200;
  const MpcProblem problem{MpcSettings{}};
  std::mt19937 rng(31);
  std::vector<MpcParameters> instances;
  for (int i = 0; i < kInstances; ++i) instances.push_back(RandomInstance(rng, problem));
  std::vector<Outcome> reference(kInstances), concurrent(kInstances);
  {
    NativeSolver solver;
    for (int i = 0; i < kInstances; ++i) reference[i] = SolveCold(solver, problem, instances[i]);
  }
  std::vector<std::thread> threads;
  for (int t = 0; t < 2; ++t) {
    threads.emplace_back([&, t] {
      NativeSolver solver;
      for (int i = t; i < kInstances; i += 2) concurrent[i] = SolveCold(solver, problem, instances[i]);
    });
  }
  for (auto& th : threads) th.join();
  int identical = 0;
  for (int i = 0; i < kInstances; ++i) {
    EXPECT_TRUE(IsUsable(reference[i].info.status)) << i;
    const bool same = SameBits(reference[i], concurrent[i], problem.horizon());
    identical += same;
    EXPECT_TRUE(same) << "instance " << i;
  }
  EXPECT_EQ(identical, kInstances);
}

// ---------------------------------------------------------------- warm start

struct ClosedLoop {
  MpcParameters p;
  Eigen::Vector2d obstacle_velocity[kMaxObstacles];
};

ClosedLoop CrossingScenario(std::mt19937& rng, int num_obstacles) {
  std::uniform_real_distribution<double> unit(-1.0, 1.0);
  ClosedLoop s;
  s.p.x0 << unit(rng), unit(rng), 0.3 * unit(rng), 1.0 + 0.5 * unit(rng);
  s.p.goal << 6.0 + unit(rng), unit(rng), 0.0, 0.0;
  s.p.num_obstacles = num_obstacles;
  for (int j = 0; j < num_obstacles; ++j) {
    const double side = j % 2 == 0 ? 1.0 : -1.0;
    const Eigen::Vector2d start(2.0 + 1.5 * j + 0.5 * unit(rng), 2.0 * side + 0.3 * unit(rng));
    s.obstacle_velocity[j] << 0.2 * unit(rng), -side * (1.0 + 0.3 * unit(rng));
    for (int k = 0; k < kMaxHorizon; ++k) {
      s.p.obstacle[j].col(k) = start + (k + 1) * 0.1 * s.obstacle_velocity[j];
      s.p.tightening[j](k) = 0.02 * (k + 1);
    }
  }
  return s;
}

void Advance(const MpcSettings& ms, const MpcPlan& plan, ClosedLoop& s) {
  s.p.x0 = BicycleStep(ms.model, s.p.x0, plan.u.col(0));
  for (int j = 0; j < s.p.num_obstacles; ++j) {
    for (int k = 0; k < kMaxHorizon; ++k) s.p.obstacle[j].col(k) += ms.model.dt * s.obstacle_velocity[j];
  }
}

// Closed loop of 50 steps (apply u_0 with BicycleStep, ShiftPlan, re-solve): warm solves
// (shifted primal + the per-plan duals) take fewer iterations than cold solves of the
// same instances.
TEST(NativeSolver, WarmStartTakesFewerIterationsInClosedLoop) {
  const MpcSettings ms;
  const MpcProblem problem(ms);
  NativeSettings warm_settings;
  warm_settings.warm_start_duals = true;
  NativeSolver warm(warm_settings);
  NativeSettings cold_settings;
  cold_settings.warm_start_duals = false;
  NativeSolver cold(cold_settings);
  std::mt19937 rng(8);
  long warm_iterations = 0, cold_iterations = 0, steps = 0, dual_hits = 0;
  for (int episode = 0; episode < 4; ++episode) {
    ClosedLoop s = CrossingScenario(rng, 1 + episode % 2);
    MpcPlan plan;
    for (int step = 0; step < 50; ++step) {
      problem.ShiftPlan(s.p, plan);
      MpcPlan cold_plan;
      problem.InitialGuess(s.p, cold_plan);
      const SolveInfo w = warm.Solve(problem, s.p, plan);
      const SolveInfo c = cold.Solve(problem, s.p, cold_plan);
      ASSERT_EQ(w.status, SolveStatus::kConverged) << "episode " << episode << " step " << step;
      ASSERT_EQ(c.status, SolveStatus::kConverged) << "episode " << episode << " step " << step;
      EXPECT_LT(w.constraint_violation, 1e-6);
      if (step > 0) {
        warm_iterations += w.iterations;
        cold_iterations += c.iterations;
        dual_hits += warm.last_report().warm_duals;
        ++steps;
      }
      Advance(ms, plan, s);
    }
  }
  const double warm_mean = double(warm_iterations) / steps, cold_mean = double(cold_iterations) / steps;
  std::printf("[ warm start ] %ld closed-loop steps: mean iterations warm %.2f, cold %.2f; "
              "dual cache hits %ld\n", steps, warm_mean, cold_mean, dual_hits);
  EXPECT_LT(warm_mean, cold_mean);
  EXPECT_GE(dual_hits, steps * 9 / 10);
}

// One solver serving two agents in turn (as an engine worker does) finds each agent's
// own duals: the results equal those of one solver per agent, bit for bit.
TEST(NativeSolver, DualCacheIsKeyedToThePlan) {
  const MpcSettings ms;
  const MpcProblem problem(ms);
  std::mt19937 rng(12);
  ClosedLoop agents[2] = {CrossingScenario(rng, 1), CrossingScenario(rng, 2)};
  ClosedLoop separate[2] = {agents[0], agents[1]};
  NativeSettings with_duals;
  with_duals.warm_start_duals = true;
  NativeSolver shared(with_duals), own[2] = {NativeSolver(with_duals), NativeSolver(with_duals)};
  MpcPlan plans[2], own_plans[2];
  int hits = 0;
  for (int step = 0; step < 20; ++step) {
    for (int a = 0; a < 2; ++a) {
      problem.ShiftPlan(agents[a].p, plans[a]);
      const SolveInfo si = shared.Solve(problem, agents[a].p, plans[a]);
      hits += shared.last_report().warm_duals;
      problem.ShiftPlan(separate[a].p, own_plans[a]);
      const SolveInfo oi = own[a].Solve(problem, separate[a].p, own_plans[a]);
      ASSERT_EQ(si.status, SolveStatus::kConverged);
      EXPECT_EQ(si.iterations, oi.iterations) << "agent " << a << " step " << step;
      EXPECT_EQ(std::memcmp(plans[a].u.data(), own_plans[a].u.data(), sizeof(double) * kNu * ms.horizon), 0)
          << "agent " << a << " step " << step;
      Advance(ms, plans[a], agents[a]);
      Advance(ms, own_plans[a], separate[a]);
    }
  }
  EXPECT_EQ(hits, 2 * 19);
}

// ---------------------------------------------------------------- statuses

TEST(NativeSolver, IterationCapReturnsBestFiniteIterate) {
  NativeSettings s;
  s.max_iterations = 2;
  const MpcProblem problem{MpcSettings{}};
  MpcParameters p;
  p.goal << 3.0, 2.0, 0.0, 0.0;
  p.num_obstacles = 1;
  SetStaticObstacle(p, 0, 1.0, 0.5);
  MpcPlan plan;
  problem.InitialGuess(p, plan);
  NativeSolver solver(s);
  const SolveInfo info = solver.Solve(problem, p, plan);
  EXPECT_EQ(info.status, SolveStatus::kMaxIterations);
  EXPECT_TRUE(IsUsable(info.status));
  EXPECT_EQ(info.iterations, 2);
  EXPECT_TRUE(PlanFinite(problem, plan));
  EXPECT_TRUE(plan.valid);
}

TEST(NativeSolver, NonFiniteParametersAreRejectedWithoutTouchingThePlan) {
  const MpcProblem problem{MpcSettings{}};
  NativeSolver solver;
  MpcParameters good;
  good.goal << 3.0, 0.0, 0.0, 0.0;
  good.num_obstacles = 1;
  SetStaticObstacle(good, 0, 1.0, 1.0);
  MpcPlan guess;
  problem.InitialGuess(good, guess);
  auto expect_rejected = [&](const MpcParameters& bad, const char* what) {
    MpcPlan plan = guess;
    const SolveInfo info = solver.Solve(problem, bad, plan);
    EXPECT_EQ(info.status, SolveStatus::kInvalidInput) << what;
    EXPECT_EQ(info.iterations, 0) << what;
    const int h = problem.horizon();
    EXPECT_EQ(plan.u.leftCols(h), guess.u.leftCols(h)) << what;
    EXPECT_EQ(plan.x.leftCols(h), guess.x.leftCols(h)) << what;
    EXPECT_EQ(plan.slack.leftCols(h), guess.slack.leftCols(h)) << what;
  };
  const double nan = std::numeric_limits<double>::quiet_NaN();
  MpcParameters bad = good;
  bad.x0(3) = nan;
  expect_rejected(bad, "NaN x0");
  bad = good;
  bad.goal(0) = -std::numeric_limits<double>::infinity();
  expect_rejected(bad, "inf goal");
  bad = good;
  bad.obstacle[0](0, problem.horizon() - 1) = nan;
  expect_rejected(bad, "NaN track");
  bad = good;
  bad.tightening[0](3) = nan;
  expect_rejected(bad, "NaN tightening");
  bad = good;
  bad.num_obstacles = kMaxObstacles + 1;
  expect_rejected(bad, "too many obstacles");

  MpcParameters ok = good;  // data beyond the horizon / inactive obstacles is never read
  ok.obstacle[0](0, problem.horizon()) = nan;
  ok.obstacle[4](0, 0) = nan;
  MpcPlan plan = guess;
  EXPECT_EQ(solver.Solve(problem, ok, plan).status, SolveStatus::kConverged);
}

TEST(NativeSolver, BadWarmStartFallsBackToInitialGuess) {
  const MpcProblem problem{MpcSettings{}};
  NativeSolver solver;
  MpcParameters p;
  p.goal << 3.0, 0.0, 0.0, 0.0;
  MpcPlan unset;
  EXPECT_EQ(solver.Solve(problem, p, unset).status, SolveStatus::kConverged);
  MpcPlan nan_plan;
  problem.InitialGuess(p, nan_plan);
  nan_plan.u(0, 2) = std::numeric_limits<double>::quiet_NaN();
  EXPECT_EQ(solver.Solve(problem, p, nan_plan).status, SolveStatus::kConverged);
  EXPECT_TRUE(PlanFinite(problem, nan_plan));
  // A wild but finite warm start (beyond every bound) still converges.
  MpcPlan wild;
  problem.InitialGuess(p, wild);
  wild.u.setConstant(5.0);
  wild.x.setConstant(-40.0);
  const SolveInfo info = solver.Solve(problem, p, wild);
  EXPECT_TRUE(IsUsable(info.status)) << ToString(info.status);
  EXPECT_TRUE(PlanFinite(problem, wild));
}

// Closed loops whose obstacle predictions jump from step to step (a predictor that
// changes its mind, as the LSTM does): a warm solve starts on the final barrier problem
// (mu_init_warm), and when the active set has changed its steps can jam at the boundary.
// With the rescue (μ raised once to mu_rescue when the warm start's E_0 exceeds
// warm_far_error or after warm_rescue_iterations) every solve
// converges, the rescued ones to a KKT point checked with the flat derivatives of
// MpcProblem; without it, some solves of the same scenarios run to the iteration cap.
TEST(NativeSolver, JammedWarmSolvesAreRescued) {
  const MpcSettings ms;
  const MpcProblem problem(ms);
  NativeSettings off;
  off.warm_far_error = std::numeric_limits<double>::infinity();
  off.warm_rescue_iterations = off.max_iterations + 1;
  struct Count {
    long solves = 0, capped = 0, rescued = 0, iterations = 0;
  };
  auto run = [&](const NativeSettings& settings, bool check_kkt) {
    NativeSolver solver(settings);
    std::mt19937 rng(31);
    std::normal_distribution<double> jump(0.0, 0.4);
    Count n;
    for (int episode = 0; episode < 40; ++episode) {
      ClosedLoop s = CrossingScenario(rng, 1 + episode % 3);
      MpcPlan plan;
      for (int step = 0; step < 40; ++step) {
        MpcParameters p = s.p;
        for (int j = 0; j < p.num_obstacles; ++j) {
          const Eigen::Vector2d off_j(jump(rng), jump(rng));
          for (int k = 0; k < kMaxHorizon; ++k) p.obstacle[j].col(k) += (k + 1) * 0.1 * off_j;
        }
        problem.ShiftPlan(p, plan);
        const SolveInfo info = solver.Solve(problem, p, plan);
        ++n.solves;
        n.iterations += info.iterations;
        n.capped += info.status == SolveStatus::kMaxIterations;
        const bool rescued = solver.last_report().rescued;
        n.rescued += rescued;
        if (check_kkt) {
          EXPECT_EQ(info.status, SolveStatus::kConverged) << episode << " " << step;
          if (rescued) ExpectKkt(SolverKkt(solver, problem, p, plan), "rescued solve");
        }
        Advance(ms, plan, s);
      }
    }
    return n;
  };
  const Count with = run(NativeSettings{}, true), without = run(off, false);
  std::printf("[ rescue ] %ld solves: with the rescue %ld rescued, %ld capped, %.2f iterations; "
              "without %ld capped, %.2f iterations\n", with.solves, with.rescued, with.capped,
              double(with.iterations) / with.solves, without.capped,
              double(without.iterations) / without.solves);
  EXPECT_GT(with.rescued, 0);
  EXPECT_EQ(without.rescued, 0);
  EXPECT_EQ(with.capped, 0);
  EXPECT_GT(without.capped, 0);
}

}  // namespace
}  // namespace endocp
