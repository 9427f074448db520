#include "solvers/mpc_solver.h"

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

const char* ToString(SolverKind k) {
  switch (k) {
    case SolverKind::kNative: return "native";
    case SolverKind::kIpopt: return "ipopt";
  }
  return "unknown";
}

SolverKind ParseSolverKind(const std::string& name) {
  if (name == "native") return SolverKind::kNative;
  if (name == "ipopt") return SolverKind::kIpopt;
  throw std::invalid_argument("unknown solver '" + name + "' (available: native, ipopt)");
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
