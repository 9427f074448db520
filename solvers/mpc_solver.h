// Backend interface for the MPC problem. A backend instance belongs to one thread (one
// worker); it is built once and reused for every solve.
#pragma once

#include <cstdint>
#include <memory>
#include <string>

#include "common/bounds.h"
#include "solvers/mpc_problem.h"
#include "solvers/native_settings.h"

namespace endocp {

enum class SolveStatus : int8_t {
  kConverged = 0,         // KKT tolerance met
  kAcceptable = 1,        // met the backend's looser "acceptable" tolerance
  kMaxIterations = 2,     // iteration cap hit; the plan holds the last iterate
  kNumericalFailure = 3,  // the backend failed; the plan may be unusable
  kInvalidInput = 4,      // non-finite parameters; nothing was solved
  kNotSolved = 5,         // no solve at this step (e.g. fallback or terminal row)
};
inline constexpr int kNumSolveStatus = 6;
const char* ToString(SolveStatus s);
// True when the plan may be applied as the solver's answer.
inline bool IsUsable(SolveStatus s) {
  return s == SolveStatus::kConverged || s == SolveStatus::kAcceptable ||
         s == SolveStatus::kMaxIterations;
}

struct SolveInfo {
  SolveStatus status = SolveStatus::kNotSolved;
  int iterations = 0;             // backend iterations
  double solve_time_s = 0.0;      // wall time of the solve [s], lock waits excluded
  double lock_wait_s = 0.0;       // wall time spent waiting for a shared lock [s]
  double objective = 0.0;         // J at the returned plan
  double constraint_violation = 0.0;  // see MpcProblem::ConstraintViolation
};

class MpcSolver {
 public:
  virtual ~MpcSolver() = default;
  // Solves starting from `plan` (the warm start; InitialGuess/ShiftPlan fill it) and
  // overwrites it with the solution, or with the backend's last iterate on failure.
  // Never throws for numerical reasons; the outcome is in the returned status.
  virtual SolveInfo Solve(const MpcProblem& problem, const MpcParameters& params,
                          MpcPlan& plan) = 0;
  virtual std::string Name() const = 0;
};

enum class SolverKind {
  kNative,  // structured interior point with Riccati recursion (docs/native_solver.md)
  kIpopt,   // Ipopt 3.11 + MUMPS, the reference; serialised across threads
};
const char* ToString(SolverKind k);
SolverKind ParseSolverKind(const std::string& name);  // throws std::invalid_argument

struct IpoptSettings {
  int max_iterations = 100;      // Ipopt max_iter
  double tolerance = 1e-8;       // Ipopt tol (scaled NLP error)
  double acceptable_tolerance = 1e-6;  // Ipopt acceptable_tol
  double max_cpu_time = 10.0;    // Ipopt max_cpu_time per solve [s]
  int print_level = 0;           // Ipopt print_level (0 = silent)
  std::string derivative_test;   // "", "first-order" or "second-order" (tests only)
  std::string output_file;       // Ipopt output_file; empty for none (tests only)

  // Ranges of the fields above that the command line sets (Validate checks them).
  static constexpr Bounds kMaxIterationsBounds = Bounds::Above(0);
  static constexpr Bounds kToleranceBounds = Bounds::Above(0);

  void Validate() const;  // throws std::invalid_argument naming the field
};

struct SolverSettings {
  SolverKind kind = SolverKind::kNative;  // which backend MakeSolver builds
  IpoptSettings ipopt;                    // used when kind == kIpopt
  NativeSettings native;                  // used when kind == kNative

  void Validate() const;  // both backends' settings; throws std::invalid_argument
};

// Builds a backend. Ipopt 3.11.9 + MUMPS is not thread-safe: its backend serialises
// every solve behind one process-wide lock (see docs/solvers.md).
std::unique_ptr<MpcSolver> MakeSolver(const SolverSettings& settings);
std::unique_ptr<MpcSolver> MakeIpoptSolver(const IpoptSettings& settings);
std::unique_ptr<MpcSolver> MakeNativeSolver(const NativeSettings& settings);

// What the Ipopt backend's process-wide lock has seen since the last reset (always on, for
// tests): the most threads inside the locked region at once, which must be 1, and how
// many times a thread entered it (construction, every solve, destruction).
struct IpoptLockStats {
  int max_inside = 0;
  int64_t entries = 0;
};
IpoptLockStats IpoptLockStatistics();
void ResetIpoptLockStatistics();  // call while no Ipopt solver is in use

// Versions for provenance.
std::string IpoptVersion();

}  // namespace endocp
