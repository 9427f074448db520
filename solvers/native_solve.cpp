// Native core: Solve as a list of phases (after Ipopt's IpoptAlgorithm::Optimize), the
// returned plan and the multipliers in the flat layout.

#include <algorithm>
#include <cmath>
#include <iterator>
#include <optional>

#include "common/stopwatch.h"
#include "solvers/native_core.h"

namespace endocp {
namespace native_detail {
inline namespace ENDOCP_NATIVE_CORE_NS {
NativeCore::NativeCore(const NativeSettings& settings)
    : settings_(settings), ws_(std::make_unique<Workspace>()) {
  settings_.Validate();
}

SolveInfo NativeCore::Solve(const MpcProblem& problem, const MpcParameters& params,
                            MpcPlan& plan) {
  const Stopwatch clock;
  report_ = NativeReport{};
  if (!problem.ParametersFinite(params)) {
    SolveInfo info;
    info.status = SolveStatus::kInvalidInput;
    info.solve_time_s = clock.Seconds();
    return info;
  }
  Setup(problem, params);
  if (!(plan.valid && problem.PlanFinite(plan, ctx_.m))) problem.InitialGuess(params, plan);
  ScaleObjective(plan);

  auto [progress, values] = InitializeIterate(plan);
  SolveStatus status = SolveStatus::kMaxIterations;
  int iter = 0;
  for (;; ++iter) {
    const KktError error = ComputeKktError();
    if (const std::optional<SolveStatus> done = CheckConvergence(error, values, iter, progress)) {
      status = *done;
      break;
    }
    UpdateBarrierParameter(error, iter, progress);
    const std::optional<Direction> direction = ComputeSearchDirection(progress);
    const std::optional<StepLengths> step =
        direction ? ComputeAcceptableTrialPoint(*direction, values, progress) : std::nullopt;
    if (!step) {
      status = progress.best_error <= settings_.acceptable_tolerance
                   ? SolveStatus::kAcceptable
                   : SolveStatus::kNumericalFailure;
      break;
    }
    values = AcceptTrialPoint(*step, progress.mu);
  }
  report_.mu = progress.mu;
  report_.rescued = progress.rescued;

  SolveInfo info = Finish(problem, params, status, iter, progress, plan);
  info.solve_time_s = clock.Seconds();
  return info;
}

void NativeCore::Setup(const MpcProblem& problem, const MpcParameters& params) {
  const MpcSettings& s = problem.settings();
  Context& c = ctx_;
  c.h = std::clamp(problem.horizon(), 1, kMaxHorizon);  // validated by MpcSettings
  c.m = params.num_obstacles;
  c.nineq = 6 + 2 * c.m;
  c.model = s.model;
  c.x0 = params.x0;
  c.goal = params.goal;
  c.q2 = 2.0 * s.q_diag;
  c.qt2 = 2.0 * (s.q_diag + s.qt_diag);
  c.r2 = 2.0 * s.r_diag;
  c.wv = s.speed_weight;
  c.rho = s.slack_penalty;
  c.steer_max = s.steer_max;
  c.accel_min = s.accel_min;
  c.accel_max = s.accel_max;
  c.speed_min = s.speed_min;
  c.speed_max = s.speed_max;
  const int h = c.h, m = c.m;  // locals: Margin could change ctx_ for all the compiler knows
  for (int k = 0; k < h; ++k) {
    Block& bk = ws_->blk[k];
    for (int j = 0; j < m; ++j) {
      bk.ox[j] = params.obstacle[j](0, k);
      bk.oy[j] = params.obstacle[j](1, k);
      const double r = problem.Margin(params, j, k + 1);
      bk.rr[j] = r * r;
    }
  }
}

// Records E_0's parts in the report and keeps Block::best up to date; returns the status
// when the solve ends at this iterate.
std::optional<SolveStatus> NativeCore::CheckConvergence(const KktError& error,
                                                        const PointValues& values, int iter,
                                                        Progress& progress) {
  const NativeSettings& s = settings_;
  report_.stationarity = error.stationarity;
  report_.feasibility = error.feasibility;
  report_.complementarity = error.complementarity;
  const double e0 = error.Overall();
  if (!std::isfinite(e0) || !std::isfinite(values.objective)) {
    return SolveStatus::kNumericalFailure;
  }
  if (e0 < progress.best_error) {
    progress.best_error = e0;
    for (int k = 0; k < ctx_.h; ++k) ws_->blk[k].best = ws_->blk[k].cur;
  }
  if (e0 <= s.tolerance) return SolveStatus::kConverged;
  if (iter >= s.max_iterations) return SolveStatus::kMaxIterations;
  return std::nullopt;
}

// Monotone barrier update (possibly several decreases at once); each new barrier problem
// starts with an empty filter. A warm solve starts on the final barrier problem
// (mu_init_warm). When its warm start is far from the solution (E_0 above
// warm_far_error) or it has not converged after warm_rescue_iterations, the active set
// has changed and the steps toward t∘z ≈ μ_min can jam at the boundary; μ is then raised
// once to mu_rescue and goes down from there as usual.
void NativeCore::UpdateBarrierParameter(const KktError& error, int iter, Progress& progress) {
  const NativeSettings& s = settings_;
  const bool far = iter == 0 && error.Overall() > s.warm_far_error;
  if (progress.dual_slot >= 0 && !progress.rescued && progress.mu < s.mu_rescue &&
      (far || iter >= s.warm_rescue_iterations)) {
    progress.mu = s.mu_rescue;
    progress.rescued = true;
    filter_.Reset();
    return;
  }
  const double mu_min = s.tolerance / 10.0;
  double mu = progress.mu;
  while (mu > mu_min && BarrierError(mu, error) <= s.barrier_tolerance_factor * mu) {
    mu = std::max(mu_min, std::min(s.mu_linear_decrease * mu,
                                   std::pow(mu, s.mu_superlinear_power)));
    filter_.Reset();
  }
  progress.mu = mu;
}

// Writes the plan (the converged iterate, else the best one), caches its duals and fills
// SolveInfo but for the time.
SolveInfo NativeCore::Finish(const MpcProblem& problem, const MpcParameters& params,
                             SolveStatus status, int iterations, const Progress& progress,
                             MpcPlan& plan) {
  const Context& c = ctx_;
  Workspace& w = *ws_;
  SolveInfo info;
  if (status != SolveStatus::kConverged && !std::isfinite(progress.best_error)) {
    // Nothing finite was ever evaluated: fall back to the (finite) starting plan.
    info.status = SolveStatus::kNumericalFailure;
  } else {
    for (int k = 0; k < c.h; ++k) {
      Block& bk = w.blk[k];
      if (status == SolveStatus::kConverged) bk.best = bk.cur;  // multipliers read best
      plan.u.col(k) = bk.best.u;
      plan.x.col(k) = bk.best.x;
      for (int j = 0; j < kMaxObstacles; ++j) plan.slack(j, k) = j < c.m ? bk.best.s(j) : 0.0;
    }
    plan.valid = true;
    info.status = status;
    have_solution_ = true;
    last_h_ = c.h;
    last_m_ = c.m;
    last_scale_ = c.scale;
    if (IsUsable(status) && settings_.warm_start_duals) StoreDuals(plan, progress.dual_slot);
  }
  info.iterations = iterations;
  info.objective = problem.Objective(params, plan);
  info.constraint_violation = problem.ConstraintViolation(params, plan);
  return info;
}

void NativeCore::Multipliers(const MpcProblem& problem, int num_obstacles,
                             FlatMultipliers& out) const {
  const int m = num_obstacles, h = problem.horizon();
  const int nb = problem.BlockSize(m), nc = kNx + m;
  std::fill(std::begin(out.constraint), std::end(out.constraint), 0.0);
  std::fill(std::begin(out.lower), std::end(out.lower), 0.0);
  std::fill(std::begin(out.upper), std::end(out.upper), 0.0);
  if (!have_solution_ || h != last_h_ || m != last_m_) return;
  const double inv = 1.0 / last_scale_;
  for (int k = 0; k < h; ++k) {
    const Iterate& best = ws_->blk[k].best;
    const Vec4 pi_best = inv * best.pi;
    const IneqVec z_best = inv * best.z;
    for (int i = 0; i < kNx; ++i) out.constraint[k * nc + i] = -pi_best(i);
    for (int j = 0; j < m; ++j) out.constraint[k * nc + kNx + j] = -z_best(CollisionRow(j));
    double* lo = out.lower + k * nb;
    double* up = out.upper + k * nb;
    lo[0] = z_best(kSteerLo);
    up[0] = z_best(kSteerHi);
    lo[1] = z_best(kAccelLo);
    up[1] = z_best(kAccelHi);
    lo[5] = z_best(kSpeedLo);
    up[5] = z_best(kSpeedHi);
    for (int j = 0; j < m; ++j) lo[6 + j] = z_best(SlackRow(j));
  }
}

}  // namespace ENDOCP_NATIVE_CORE_NS
}  // namespace native_detail
}  // namespace endocp
