// Native core: objective scaling and the starting point of a solve, cold or with duals
// from the cache (docs/native_solver.md, "Starting point and warm start").

#include <algorithm>
#include <cmath>

#include "solvers/native_core.h"

namespace endocp {
namespace native_detail {
inline namespace ENDOCP_NATIVE_CORE_NS {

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

void NativeCore::InitializePrimal(const MpcPlan& plan, double push) {
  const Context& c = ctx_;
  // u strictly inside its box (bounds are linear, so d − t = 0 then holds exactly).
  const double push_phi = std::min(push * std::max(1.0, c.steer_max), 0.25 * c.steer_max);
  const double push_alo = std::min(push * std::max(1.0, -c.accel_min), 0.25 * (c.accel_max - c.accel_min));
  const double push_ahi = std::min(push * std::max(1.0, c.accel_max), 0.25 * (c.accel_max - c.accel_min));
  for (int k = 0; k < c.h; ++k) {
    Block& bk = ws_->blk[k];
    bk.u = plan.u.col(k);
    bk.u(0) = std::clamp(bk.u(0), -c.steer_max + push_phi, c.steer_max - push_phi);
    bk.u(1) = std::clamp(bk.u(1), c.accel_min + push_alo, c.accel_max - push_ahi);
    bk.x = plan.x.col(k);
    for (int j = 0; j < c.m; ++j) bk.s(j) = std::max(plan.slack(j, k), push);
    Inequalities(c, bk, bk.u, bk.x, bk.s, bk.d, nullptr, nullptr);
    for (int i = 0; i < c.nineq; ++i) bk.t(i) = std::max(bk.d(i), push);
    // Linear rows whose variable was pushed keep t = d exactly.
    for (int i = 0; i < 4; ++i) bk.t(i) = bk.d(i);
    for (int j = 0; j < c.m; ++j) bk.t(SlackRow(j)) = bk.d(SlackRow(j));
  }
}

// For each obstacle, picks s on the central path of min ρ s − μ log s − μ log(c + s):
// μ/s + μ/(c + s) = ρ, so the slack's stationarity ρ − z_s − z_c = 0 holds from the start
// with z_s = μ/s, z_c = μ/(c + s) (c ≥ 0 gives s ≈ μ/ρ, c < 0 gives s ≈ −c + μ/ρ).
void NativeCore::CentreSlackPairs(Block& bk, double mu) {
  const Context& c = ctx_;
  for (int j = 0; j < c.m; ++j) {
    const double cv = bk.d(CollisionRow(j)) - bk.s(j);  // c_j(p)
    const double root = std::sqrt(c.rho * c.rho * cv * cv + 4.0 * mu * mu);
    // s = (2μ − ρc + √(ρ²c² + 4μ²)) / (2ρ), without cancellation for c > 0.
    const double sj = cv > 0.0 ? (2.0 * mu + 4.0 * mu * mu / (c.rho * cv + root)) / (2.0 * c.rho)
                               : (2.0 * mu - c.rho * cv + root) / (2.0 * c.rho);
    bk.s(j) = sj;
    bk.d(SlackRow(j)) = sj;
    bk.d(CollisionRow(j)) = cv + sj;
    bk.t(SlackRow(j)) = sj;
    bk.t(CollisionRow(j)) = cv + sj;
    bk.z(SlackRow(j)) = mu / sj;
    bk.z(CollisionRow(j)) = mu / (cv + sj);
  }
}

// Costates that zero the state stationarity at the starting point, by the adjoint
// recursion π_{k+1} = ∇_{x_{k+1}}(J − zᵀd) + A_{k+1}ᵀ π_{k+2}; dropped (π = 0) when any
// exceeds the cap, as Ipopt drops least-squares multipliers beyond constr_mult_init_max.
void NativeCore::InitializeCostates() {
  const Context& c = ctx_;
  Workspace& w = *ws_;
  double largest = 0.0;
  for (int k = c.h - 1; k >= 0; --k) {
    Block& bk = w.blk[k];
    const Vec4& wq = k == c.h - 1 ? c.qt2 : c.q2;
    Vec4 pi = wq.cwiseProduct(bk.x - c.goal);
    pi(3) += c.wv - (bk.z(kSpeedLo) - bk.z(kSpeedHi));
    for (int j = 0; j < c.m; ++j) {
      pi(0) -= bk.z(CollisionRow(j)) * bk.cgx[j];
      pi(1) -= bk.z(CollisionRow(j)) * bk.cgy[j];
    }
    if (k + 1 < c.h) pi.noalias() += w.blk[k + 1].a.transpose() * w.blk[k + 1].pi;
    bk.pi = pi;
    largest = std::max(largest, pi.cwiseAbs().maxCoeff());
  }
  if (!(largest <= settings_.costate_init_max)) {
    for (int k = 0; k < c.h; ++k) w.blk[k].pi.setZero();
  }
}

}  // namespace ENDOCP_NATIVE_CORE_NS
}  // namespace native_detail
}  // namespace endocp
