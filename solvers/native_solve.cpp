// Native core: the solve loop, the returned plan and the multipliers in the flat layout.

#include <algorithm>
#include <chrono>
#include <cmath>
#include <iterator>
#include <limits>

#include "solvers/native_core.h"

namespace endocp {
namespace native_detail {
inline namespace ENDOCP_NATIVE_CORE_NS {

namespace {

bool PlanUsable(const MpcProblem& problem, const MpcPlan& plan, int m) {
  return plan.valid && problem.PlanFinite(plan, m);
}

}  // namespace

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
  const int h = c.h, m = c.m;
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

void NativeCore::SaveBest() {
  const Context& c = ctx_;
  for (int k = 0; k < c.h; ++k) {
    Block& bk = ws_->blk[k];
    bk.u_best = bk.u;
    bk.x_best = bk.x;
    bk.s_best.head(c.m) = bk.s.head(c.m);
    bk.z_best.head(c.nineq) = bk.z.head(c.nineq);
    bk.pi_best = bk.pi;
  }
}

void NativeCore::Output(bool use_best, MpcPlan& plan) {
  const Context& c = ctx_;
  if (!use_best) SaveBest();  // the final point becomes "best": multipliers read it
  for (int k = 0; k < c.h; ++k) {
    const Block& bk = ws_->blk[k];
    plan.u.col(k) = bk.u_best;
    plan.x.col(k) = bk.x_best;
    for (int j = 0; j < kMaxObstacles; ++j) plan.slack(j, k) = j < c.m ? bk.s_best(j) : 0.0;
  }
  plan.valid = true;
}

SolveInfo NativeCore::Solve(const MpcProblem& problem, const MpcParameters& params,
                            MpcPlan& plan) {
  const auto start_time = std::chrono::steady_clock::now();
  const NativeSettings& s = settings_;
  SolveInfo info;
  report_ = NativeReport{};
  if (!problem.ParametersFinite(params)) {
    info.status = SolveStatus::kInvalidInput;
    info.solve_time_s =
        std::chrono::duration<double>(std::chrono::steady_clock::now() - start_time).count();
    return info;
  }
  Setup(problem, params);
  delta_last_ = 0.0;  // nothing carries over between solves except the keyed duals
  const Context& c = ctx_;
  Workspace& w = *ws_;
  if (!PlanUsable(problem, plan, c.m)) problem.InitialGuess(params, plan);
  ScaleObjective(plan);

  // ---- Starting point
  const bool warm = InitializeDuals(plan);
  report_.warm_duals = warm;
  double mu = warm ? s.mu_init_warm : s.mu_init;
  InitializePrimal(plan, warm ? s.bound_push_warm : s.bound_push);
  for (int k = 0; k < c.h; ++k) {
    Block& bk = w.blk[k];
    for (int i = 0; i < c.nineq; ++i) {
      const double centred = mu / bk.t(i);
      bk.z(i) = warm ? std::max(bk.z(i), 1e-2 * centred) : centred;
    }
    if (!warm) {
      bk.pi.setZero();
      CentreSlackPairs(bk, mu);
    }
  }
  bool need_costates = !warm && s.adjoint_init;

  const double mu_min = s.tolerance / 10.0;
  double best_error = std::numeric_limits<double>::infinity();
  SolveStatus status = SolveStatus::kMaxIterations;
  PointValues cur, trial;
  int iter = 0;
  int forced_steps = 0;
  double theta_max = 0.0, theta_min = 0.0;
  for (;; ++iter) {
    Evaluate(cur);
    if (need_costates) {
      InitializeCostates();
      need_costates = false;
    }
    if (iter == 0) {
      theta_max = s.filter_theta_max_factor * std::max(1.0, cur.infeasibility);
      theta_min = s.filter_theta_min_factor * std::max(1.0, cur.infeasibility);
      filter_.Reset();
    }
    const double e0 = KktError();
    if (!std::isfinite(e0) || !std::isfinite(cur.objective)) {
      status = SolveStatus::kNumericalFailure;
      break;
    }
    if (e0 < best_error) {
      best_error = e0;
      SaveBest();
    }
    if (e0 <= s.tolerance) {
      status = SolveStatus::kConverged;
      break;
    }
    if (iter >= s.max_iterations) {
      status = SolveStatus::kMaxIterations;
      break;
    }
    // Monotone barrier update (possibly several decreases at once); each new barrier
    // problem starts with an empty filter.
    while (mu > mu_min && BarrierError(mu) <= s.barrier_tolerance_factor * mu) {
      mu = std::max(mu_min, std::min(s.mu_linear_decrease * mu,
                                     std::pow(mu, s.mu_superlinear_power)));
      filter_.Reset();
    }
    const double tau = std::max(s.tau_min, 1.0 - mu);

    // ---- Newton step: condense, factor (regularising if needed), solve.
    BuildHessian();
    ResetRightHandSide();
    double delta = 0.0;
    LineSearchResult ls = LineSearchResult::kRejected;
    for (int attempt = 0; attempt < 3 && ls == LineSearchResult::kRejected; ++attempt) {
      if (attempt == 0) {
        if (!FactorWithRegularization(delta)) break;
        BuildGradient(mu);
      } else {
        // The line search failed: retry with a larger δ (a shorter, more gradient-like
        // step); on the last attempt a filter-rejected step is taken anyway.
        delta = std::max(10.0 * delta, 100.0 * s.reg_first);
        while (delta <= s.reg_max && !Factor(delta)) delta *= s.reg_growth;
        if (delta > s.reg_max) break;
        report_.max_regularization = std::max(report_.max_regularization, delta);
        ResetRightHandSide();
        BuildGradient(mu);
      }
      SolveVector();
      const bool force = attempt == 2 && forced_steps < s.max_forced_steps;
      ls = LineSearch(mu, tau, theta_max, theta_min, cur, trial, force);
      if (ls == LineSearchResult::kForced) ++forced_steps;
    }
    if (ls == LineSearchResult::kRejected) {
      status = best_error <= s.acceptable_tolerance ? SolveStatus::kAcceptable
                                                    : SolveStatus::kNumericalFailure;
      break;
    }
  }
  report_.mu = mu;

  const bool use_best = status != SolveStatus::kConverged;
  if (use_best && !std::isfinite(best_error)) {
    // Nothing finite was ever evaluated: fall back to the (finite) starting plan.
    info.status = SolveStatus::kNumericalFailure;
  } else {
    Output(use_best, plan);
    info.status = status;
    have_solution_ = true;
    last_h_ = c.h;
    last_m_ = c.m;
    last_scale_ = c.scale;
    if (IsUsable(status) && s.warm_start_duals) StoreDuals(plan);
  }
  info.iterations = iter;
  info.objective = problem.Objective(params, plan);
  info.constraint_violation = problem.ConstraintViolation(params, plan);
  info.solve_time_s =
      std::chrono::duration<double>(std::chrono::steady_clock::now() - start_time).count();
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
    const Block& bk = ws_->blk[k];
    const Vec4 pi_best = inv * bk.pi_best;
    const IneqVec z_best = inv * bk.z_best;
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
