// NativeSolver: the MpcSolver face of the core in solvers/native_core.h, and the validation
// of NativeSettings.

#include "solvers/native_solver.h"

#include <cmath>
#include <stdexcept>
#include <string>

#include "solvers/native_core.h"

namespace endocp {
namespace {

void Require(bool ok, const char* field, const std::string& what) {
  if (!ok) throw std::invalid_argument(std::string("NativeSettings.") + field + ": " + what);
}

bool Positive(double v) { return std::isfinite(v) && v > 0.0; }
bool InOpenUnit(double v) { return std::isfinite(v) && v > 0.0 && v < 1.0; }

}  // namespace

void NativeSettings::Validate() const {
  Require(max_iterations >= 0, "max_iterations", "must be >= 0");
  Require(Positive(tolerance), "tolerance", "must be > 0");
  Require(Positive(acceptable_tolerance) && acceptable_tolerance >= tolerance,
          "acceptable_tolerance", "must be >= tolerance");
  Require(Positive(max_gradient), "max_gradient", "must be > 0");
  Require(Positive(mu_init), "mu_init", "must be > 0");
  Require(Positive(mu_init_warm), "mu_init_warm", "must be > 0");
  Require(warm_far_error > 0.0, "warm_far_error", "must be > 0 (infinity: never)");
  Require(warm_rescue_iterations >= 0, "warm_rescue_iterations", "must be >= 0");
  Require(Positive(mu_rescue), "mu_rescue", "must be > 0");
  Require(InOpenUnit(mu_linear_decrease), "mu_linear_decrease", "must be in (0, 1)");
  Require(std::isfinite(mu_superlinear_power) && mu_superlinear_power > 1.0 &&
              mu_superlinear_power < 2.0, "mu_superlinear_power", "must be in (1, 2)");
  Require(Positive(barrier_tolerance_factor), "barrier_tolerance_factor", "must be > 0");
  Require(InOpenUnit(tau_min), "tau_min", "must be in (0, 1)");
  Require(std::isfinite(dual_safeguard) && dual_safeguard > 1.0, "dual_safeguard",
          "must be > 1");
  Require(Positive(bound_push) && bound_push < 1.0, "bound_push", "must be in (0, 1)");
  Require(Positive(bound_push_warm) && bound_push_warm < 1.0, "bound_push_warm",
          "must be in (0, 1)");
  Require(std::isfinite(warm_key_tolerance) && warm_key_tolerance >= 0.0,
          "warm_key_tolerance", "must be >= 0");
  Require(std::isfinite(warm_state_tolerance) && warm_state_tolerance >= 0.0,
          "warm_state_tolerance", "must be >= 0");
  Require(Positive(filter_gamma_theta) && filter_gamma_theta < 1.0, "filter_gamma_theta",
          "must be in (0, 1)");
  Require(Positive(filter_gamma_phi) && filter_gamma_phi < 1.0, "filter_gamma_phi",
          "must be in (0, 1)");
  Require(Positive(filter_delta), "filter_delta", "must be > 0");
  Require(std::isfinite(filter_s_theta) && filter_s_theta > 1.0, "filter_s_theta",
          "must be > 1");
  Require(std::isfinite(filter_s_phi) && filter_s_phi >= 1.0, "filter_s_phi", "must be >= 1");
  Require(InOpenUnit(filter_eta_phi) && filter_eta_phi < 0.5, "filter_eta_phi",
          "must be in (0, 0.5)");
  Require(std::isfinite(filter_theta_max_factor) && filter_theta_max_factor > 1.0,
          "filter_theta_max_factor", "must be > 1");
  Require(InOpenUnit(filter_theta_min_factor), "filter_theta_min_factor", "must be in (0, 1)");
  Require(InOpenUnit(backtrack), "backtrack", "must be in (0, 1)");
  Require(InOpenUnit(min_step), "min_step", "must be in (0, 1)");
  Require(max_forced_steps >= 0, "max_forced_steps", "must be >= 0");
  Require(Positive(reg_first), "reg_first", "must be > 0");
  Require(Positive(reg_min) && reg_min <= reg_first, "reg_min", "must be in (0, reg_first]");
  Require(Positive(reg_max) && reg_max > reg_first, "reg_max", "must be > reg_first");
  Require(std::isfinite(reg_first_growth) && reg_first_growth > 1.0, "reg_first_growth",
          "must be > 1");
  Require(std::isfinite(reg_growth) && reg_growth > 1.0, "reg_growth", "must be > 1");
  Require(InOpenUnit(reg_decrease), "reg_decrease", "must be in (0, 1)");
  Require(Positive(pivot_tolerance), "pivot_tolerance", "must be > 0");
}

struct NativeSolver::Impl {
  explicit Impl(const NativeSettings& s) : core(s) {}
  native_detail::NativeCore core;
};

NativeSolver::NativeSolver(const NativeSettings& settings)
    : impl_(std::make_unique<Impl>(settings)) {}

NativeSolver::~NativeSolver() = default;

SolveInfo NativeSolver::Solve(const MpcProblem& problem, const MpcParameters& params,
                              MpcPlan& plan) {
  return impl_->core.Solve(problem, params, plan);
}

const NativeSettings& NativeSolver::settings() const { return impl_->core.settings(); }

const NativeReport& NativeSolver::last_report() const { return impl_->core.report(); }

void NativeSolver::LastMultipliers(const MpcProblem& problem, int num_obstacles,
                                   FlatMultipliers& out) const {
  impl_->core.Multipliers(problem, num_obstacles, out);
}

std::unique_ptr<MpcSolver> MakeNativeSolver(const NativeSettings& settings) {
  return std::make_unique<NativeSolver>(settings);
}

}  // namespace endocp
