// Native core: objective scaling and the starting point of a solve, cold or with duals
// from the cache (docs/native_solver.md, "Starting point and warm start").

#include <algorithm>
#include <cmath>

#include "solvers/native_core.h"

namespace endocp {
namespace native_detail {
inline namespace ENDOCP_NATIVE_CORE_NS {
namespace {

// u, x, s, t from the plan: u strictly inside its box (bounds are linear, so d − t = 0
// then holds exactly), s ≥ push, t = max(d, push).
void InitializePrimal(const Context& c, const MpcPlan& plan, double push, Workspace& w) {
  const double push_phi = std::min(push * std::max(1.0, c.steer_max), 0.25 * c.steer_max);
  const double accel_room = 0.25 * (c.accel_max - c.accel_min);
  const double push_alo = std::min(push * std::max(1.0, -c.accel_min), accel_room);
  const double push_ahi = std::min(push * std::max(1.0, c.accel_max), accel_room);
  for (int k = 0; k < c.h; ++k) {
    Block& bk = w.blk[k];
    Iterate& pt = bk.cur;
    pt.u = plan.u.col(k);
    pt.u(0) = std::clamp(pt.u(0), -c.steer_max + push_phi, c.steer_max - push_phi);
    pt.u(1) = std::clamp(pt.u(1), c.accel_min + push_alo, c.accel_max - push_ahi);
    pt.x = plan.x.col(k);
    for (int j = 0; j < c.m; ++j) pt.s(j) = std::max(plan.slack(j, k), push);
    IneqVec d;
    Inequalities(c, bk, pt, d);
    for (int i = 0; i < c.nineq; ++i) pt.t(i) = std::max(d(i), push);
    // Linear rows whose variable was pushed keep t = d exactly.
    for (int i = 0; i < 4; ++i) pt.t(i) = d(i);
    for (int j = 0; j < c.m; ++j) pt.t(SlackRow(j)) = d(SlackRow(j));
  }
}

// For each obstacle, picks s on the central path of min ρ s − μ log s − μ log(c + s):
// μ/s + μ/(c + s) = ρ, so the slack's stationarity ρ − z_s − z_c = 0 holds from the start
// with z_s = μ/s, z_c = μ/(c + s) (c ≥ 0 gives s ≈ μ/ρ, c < 0 gives s ≈ −c + μ/ρ).
void CentreSlackPairs(const Context& c, double mu, Block& bk) {
  Iterate& pt = bk.cur;
  IneqVec d;
  Inequalities(c, bk, pt, d);
  for (int j = 0; j < c.m; ++j) {
    const double cv = d(CollisionRow(j)) - pt.s(j);  // c_j(p)
    const double root = std::sqrt(c.rho * c.rho * cv * cv + 4.0 * mu * mu);
    // s = (2μ − ρc + √(ρ²c² + 4μ²)) / (2ρ), without cancellation for c > 0.
    const double sj = cv > 0.0 ? (2.0 * mu + 4.0 * mu * mu / (c.rho * cv + root)) / (2.0 * c.rho)
                               : (2.0 * mu - c.rho * cv + root) / (2.0 * c.rho);
    pt.s(j) = sj;
    pt.t(SlackRow(j)) = sj;
    pt.t(CollisionRow(j)) = cv + sj;
    pt.z(SlackRow(j)) = mu / sj;
    pt.z(CollisionRow(j)) = mu / (cv + sj);
  }
}

// Costates that zero the state stationarity at the (evaluated) starting point, by the
// adjoint recursion π_{k+1} = ∇_{x_{k+1}}(J − zᵀd) + A_{k+1}ᵀ π_{k+2}; dropped (π = 0)
// when any exceeds `cap`, as Ipopt drops least-squares multipliers beyond
// constr_mult_init_max.
void InitializeCostates(const Context& c, double cap, Workspace& w) {
  double largest = 0.0;
  for (int k = c.h - 1; k >= 0; --k) {
    Block& bk = w.blk[k];
    Iterate& pt = bk.cur;
    const Vec4& wq = k == c.h - 1 ? c.qt2 : c.q2;
    Vec4 pi = wq.cwiseProduct(pt.x - c.goal);
    pi(3) += c.wv - (pt.z(kSpeedLo) - pt.z(kSpeedHi));
    for (int j = 0; j < c.m; ++j) {
      pi(0) -= pt.z(CollisionRow(j)) * bk.cgx[j];
      pi(1) -= pt.z(CollisionRow(j)) * bk.cgy[j];
    }
    if (k + 1 < c.h) pi.noalias() += w.blk[k + 1].a.transpose() * w.blk[k + 1].cur.pi;
    pt.pi = pi;
    largest = std::max(largest, pi.cwiseAbs().maxCoeff());
  }
  if (!(largest <= cap)) {
    for (int k = 0; k < c.h; ++k) w.blk[k].cur.pi.setZero();
  }
}

}  // namespace

// Ipopt's default objective scaling: σ_f = min(1, g_max / ‖∇J(w₀)‖∞) with g_max = 100,
// so the barrier parameter and tolerances mean the same as in the reference backend.
void NativeCore::ScaleObjective(const MpcPlan& plan) {
  Context& c = ctx_;
  double gmax = c.m > 0 ? c.rho : 0.0;
  for (int k = 0; k < c.h; ++k) {
    const Vec4& wq = k == c.h - 1 ? c.qt2 : c.q2;
    Vec4 g = wq.cwiseProduct(plan.x.col(k) - c.goal);
    g(3) += c.wv;
    gmax = std::max({gmax, g.cwiseAbs().maxCoeff(),
                     c.r2.cwiseProduct(plan.u.col(k)).cwiseAbs().maxCoeff()});
  }
  c.scale = gmax > settings_.max_gradient ? settings_.max_gradient / gmax : 1.0;
  c.q2 *= c.scale;
  c.qt2 *= c.scale;
  c.r2 *= c.scale;
  c.wv *= c.scale;
  c.rho *= c.scale;
}

// The starting point from `plan`, evaluated: duals from the cache when it holds this
// plan's (warm), else centred on μ₀ (cold).
Start NativeCore::InitializeIterate(const MpcPlan& plan) {
  const NativeSettings& s = settings_;
  const Context& c = ctx_;
  Workspace& w = *ws_;
  Start start;
  Progress& pr = start.progress;
  pr.dual_slot = WarmStartDuals(plan);
  const bool warm = pr.dual_slot >= 0;
  report_.warm_duals = warm;
  pr.mu = warm ? s.mu_init_warm : s.mu_init;
  InitializePrimal(c, plan, warm ? s.bound_push_warm : s.bound_push, w);
  for (int k = 0; k < c.h; ++k) {
    Block& bk = w.blk[k];
    for (int i = 0; i < c.nineq; ++i) {
      const double centred = pr.mu / bk.cur.t(i);
      bk.cur.z(i) = warm ? std::max(bk.cur.z(i), 1e-2 * centred) : centred;
    }
    if (!warm) {
      bk.cur.pi.setZero();
      CentreSlackPairs(c, pr.mu, bk);
    }
    for (int i = 0; i < c.nineq; ++i) bk.inv_t(i) = 1.0 / bk.cur.t(i);
  }
  start.values = EvaluateIterate();
  if (!warm && s.adjoint_init) InitializeCostates(c, s.costate_init_max, w);
  pr.theta_max = s.filter_theta_max_factor * std::max(1.0, start.values.infeasibility);
  pr.theta_min = s.filter_theta_min_factor * std::max(1.0, start.values.infeasibility);
  filter_.Reset();
  return start;
}

}  // namespace ENDOCP_NATIVE_CORE_NS
}  // namespace native_detail
}  // namespace endocp
