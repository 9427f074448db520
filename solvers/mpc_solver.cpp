#include "solvers/mpc_solver.h"

#include "common/enum_names.h"
#include "solvers/native_solver.h"

#include <stdexcept>

namespace endocp {

const char* ToString(SolveStatus s) {
  switch (s) {
    case SolveStatus::kConverged: return "converged";
    case SolveStatus::kAcceptable: return "acceptable";
    case SolveStatus::kMaxIterations: return "max_iterations";
    case SolveStatus::kNumericalFailure: return "numerical_failure";
    case SolveStatus::kInvalidInput: return "invalid_input";
    case SolveStatus::kNotSolved: return "not_solved";
  }
  return "unknown";
}

constexpr EnumName<SolverKind> kSolverNames[] = {{SolverKind::kNative, "native"},
                                                  {SolverKind::kIpopt, "ipopt"}};

const char* ToString(SolverKind k) { return NameOf(k, kSolverNames); }

SolverKind ParseSolverKind(const std::string& name) {
  return ValueNamed(name, kSolverNames, "solver");
}

void IpoptSettings::Validate() const {
  RequireIn(max_iterations, kMaxIterationsBounds, "IpoptSettings.max_iterations");
  RequireIn(tolerance, kToleranceBounds, "IpoptSettings.tolerance");
  RequireIn(acceptable_tolerance, Bounds::Above(0), "IpoptSettings.acceptable_tolerance");
  RequireIn(max_cpu_time, Bounds::Above(0), "IpoptSettings.max_cpu_time");
}

void SolverSettings::Validate() const {
  ipopt.Validate();
  native.Validate();
}

std::unique_ptr<MpcSolver> MakeSolver(const SolverSettings& settings) {
  switch (settings.kind) {
    case SolverKind::kNative: return MakeNativeSolver(settings.native);
    case SolverKind::kIpopt: return MakeIpoptSolver(settings.ipopt);
  }
  throw std::invalid_argument("MakeSolver: unknown solver kind");
}

}  // namespace endocp
