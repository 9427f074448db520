// Native structured backend of MpcSolver: a primal-dual interior-point method on the
// MPC NLP of mpc_problem.h whose Newton systems are solved by a Riccati recursion over
// the horizon (docs/native_solver.md). It solves exactly the problem Ipopt solves (same
// cost, dynamics, bounds, softened collision constraints and ρ penalty), allocates all
// of its memory when it is built, never allocates in Solve, and holds no global or
// static mutable state: each thread may own one instance and solve concurrently.
//
// MakeSolver builds it for SolverKind::kNative (the default); NativeSettings lives in
// native_settings.h so that SolverSettings can hold it.
#pragma once

#include <memory>
#include <string>

#include "solvers/mpc_problem.h"
#include "solvers/mpc_solver.h"
#include "solvers/native_settings.h"

namespace endocp {

// Details of the last solve beyond SolveInfo (for tests, logs and the benchmark).
struct NativeReport {
  double stationarity = 0.0;     // ‖∇L‖∞ / s_d at the last iterate (scaled problem)
  double feasibility = 0.0;      // max(‖h‖∞, ‖d − t‖∞) at the last iterate
  double complementarity = 0.0;  // ‖t ∘ z‖∞ / s_c at the last iterate
  double mu = 0.0;               // final barrier parameter
  double max_regularization = 0.0;  // largest δ used
  int factorizations = 0;        // Riccati factorisations (incl. regularisation retries)
  int backtracks = 0;            // rejected line-search trials
  int soc_accepted = 0;          // accepted second-order corrections
  bool warm_duals = false;       // true when duals came from the per-plan cache
  bool rescued = false;          // a warm solve raised μ to mu_rescue (NativeSettings)
};

// Multipliers of the last solve in the flat layout of MpcProblem (block size 6 + M):
//   ∇J(z) + ∂g/∂zᵀ λ − z_L + z_U = 0
// with λ over the flat constraint rows (dynamics rows λ_k, collision rows λ = −z_c ≤ 0,
// Ipopt's sign), z_L, z_U ≥ 0 over the variables (zero where a bound is infinite).
struct FlatMultipliers {
  double constraint[kMaxHorizon * (kNx + kMaxObstacles)];        // λ, NumConstraints(M)
  double lower[kMaxHorizon * (kNx + kNu + kMaxObstacles)];       // z_L, NumVariables(M)
  double upper[kMaxHorizon * (kNx + kNu + kMaxObstacles)];       // z_U, NumVariables(M)
};

class NativeSolver final : public MpcSolver {
 public:
  explicit NativeSolver(const NativeSettings& settings = NativeSettings{});  // validates
  ~NativeSolver() override;
  NativeSolver(const NativeSolver&) = delete;
  NativeSolver& operator=(const NativeSolver&) = delete;

  SolveInfo Solve(const MpcProblem& problem, const MpcParameters& params,
                  MpcPlan& plan) override;
  std::string Name() const override { return "native"; }

  const NativeSettings& settings() const;
  const NativeReport& last_report() const;
  // Multipliers at the point returned by the last solve (flat layout, see above).
  void LastMultipliers(const MpcProblem& problem, int num_obstacles,
                       FlatMultipliers& out) const;

 private:
  struct Impl;  // the core of solvers/native_core.h
  std::unique_ptr<Impl> impl_;
};


}  // namespace endocp
