// Native core: the Newton step. Condenses the KKT system over t, z and the slacks s,
// factors it by a Riccati recursion with Ipopt's inertia correction W + δI, and solves
// it for the step of the iterate or for a second-order correction.

#include <algorithm>
#include <cmath>

#include "solvers/native_core.h"

namespace endocp {
namespace native_detail {
inline namespace ENDOCP_NATIVE_CORE_NS {

namespace {

// Eliminates the slacks s_j of block k from the (p, s) Hessian with W + δI: the slack
// pivot is σ_s + δ + σ̃_c, σ̃_c = σ_c + δ (δ also on Ipopt's slack of the collision row),
// and the position block gains ω g gᵀ, ω = σ̃_c (σ_s + δ) / (σ_s + δ + σ̃_c).
void CondenseSlacks(const Context& c, double delta, Block& bk, Mat4& hxx) {
  for (int j = 0; j < c.m; ++j) {
    const double ss = bk.sigma(SlackRow(j)) + delta;
    const double sc = bk.sigma(CollisionRow(j)) + delta;
    const double hss = ss + sc;
    const double omega = ss * sc / hss;
    const double gx = bk.cgx[j], gy = bk.cgy[j];
    hxx(0, 0) += omega * gx * gx;
    hxx(0, 1) += omega * gx * gy;
    hxx(1, 0) += omega * gx * gy;
    hxx(1, 1) += omega * gy * gy;
    bk.hss(j) = hss;
    bk.sc_reg(j) = sc;
  }
}

}  // namespace

// Hessian of the Lagrangian condensed over t, z and the slacks s (independent of μ).
void NativeCore::BuildHessian() {
  const Context& c = ctx_;
  Workspace& w = *ws_;
  for (int k = 0; k < c.h; ++k) {
    Block& bk = w.blk[k];
    for (int i = 0; i < c.nineq; ++i) bk.sigma(i) = bk.z(i) / bk.t(i);
    bk.huu.setZero();
    bk.huu(0, 0) = c.r2(0) + bk.sigma(kSteerLo) + bk.sigma(kSteerHi);
    bk.huu(1, 1) = c.r2(1) + bk.sigma(kAccelLo) + bk.sigma(kAccelHi);
    const Vec4& wq = k == c.h - 1 ? c.qt2 : c.q2;
    bk.hxx = wq.asDiagonal();
    bk.hxx(3, 3) += bk.sigma(kSpeedLo) + bk.sigma(kSpeedHi);
    bk.hux.setZero();
    for (int j = 0; j < c.m; ++j) {
      const double curv = 2.0 * bk.z(CollisionRow(j));  // −z_c ∇²c = −2 z_c I
      bk.hxx(0, 0) -= curv;
      bk.hxx(1, 1) -= curv;
    }
  }
  // Curvature of πᵀf of each dynamics step (u_k block, and x_k block for k ≥ 1).
  for (int k = 0; k < c.h; ++k) {
    Block& bk = w.blk[k];
    // BicycleSecondOrder(model, x_k, u_k, π_{k+1}) from the values Evaluate kept.
    const double dt = c.model.dt, l = c.model.wheelbase;
    BicycleCurvature cu;
    cu.theta_theta = -dt * bk.v_prev * (bk.pi(0) * bk.cos_th + bk.pi(1) * bk.sin_th);
    cu.theta_v = dt * (-bk.pi(0) * bk.sin_th + bk.pi(1) * bk.cos_th);
    cu.v_phi = bk.pi(2) * dt * bk.sec2_phi / l;
    cu.phi_phi = bk.pi(2) * 2.0 * dt * bk.v_prev * bk.sec2_phi * bk.tan_phi / l;
    bk.huu(0, 0) += cu.phi_phi;
    if (k > 0) {
      Block& prev = w.blk[k - 1];
      prev.hxx(2, 2) += cu.theta_theta;
      prev.hxx(2, 3) += cu.theta_v;
      prev.hxx(3, 2) += cu.theta_v;
      bk.hux(0, 3) += cu.v_phi;
    }
  }
}

// Condensed gradient ĝ = ∇J − ∇dᵀζ, ζ = μ/t − Σ rd, using bk.rd (set by the caller).
void NativeCore::BuildGradient(double mu) {
  const Context& c = ctx_;
  Workspace& w = *ws_;
  for (int k = 0; k < c.h; ++k) {
    Block& bk = w.blk[k];
    for (int i = 0; i < c.nineq; ++i) {
      bk.zeta(i) = mu / bk.t(i) - bk.sigma(i) * bk.rd(i);
    }
    for (int j = 0; j < c.m; ++j) {
      bk.zeta(CollisionRow(j)) = mu / bk.t(CollisionRow(j)) - bk.sc_reg(j) * bk.rd(CollisionRow(j));
    }
    bk.gu = c.r2.cwiseProduct(bk.u);
    bk.gu(0) -= bk.zeta(kSteerLo) - bk.zeta(kSteerHi);
    bk.gu(1) -= bk.zeta(kAccelLo) - bk.zeta(kAccelHi);
    const Vec4& wq = k == c.h - 1 ? c.qt2 : c.q2;
    bk.gx = wq.cwiseProduct(bk.x - c.goal);
    bk.gx(3) += c.wv - (bk.zeta(kSpeedLo) - bk.zeta(kSpeedHi));
    for (int j = 0; j < c.m; ++j) {
      const double gs = c.rho - bk.zeta(SlackRow(j)) - bk.zeta(CollisionRow(j));
      const double coef = -bk.zeta(CollisionRow(j)) - bk.sc_reg(j) * gs / bk.hss(j);
      bk.gx(0) += coef * bk.cgx[j];
      bk.gx(1) += coef * bk.cgy[j];
      bk.gs(j) = gs;
    }
  }
}

// Riccati factorisation of the condensed KKT matrix with W + δI. False when a pivot
// Quu is not positive definite (the reduced Hessian is not), or not finite.
bool NativeCore::Factor(double delta) {
  const Context& c = ctx_;
  Workspace& w = *ws_;
  ++report_.factorizations;
  const double piv = settings_.pivot_tolerance;
  Block& last = w.blk[c.h - 1];
  last.P = last.hxx;
  last.P.diagonal().array() += delta;
  CondenseSlacks(c, delta, last, last.P);
  for (int i = c.h - 1; i >= 0; --i) {
    Block& bk = w.blk[i];
    const Mat42 pb = bk.P * bk.b;
    Mat2 quu = bk.huu + bk.b.transpose() * pb;
    quu(0, 0) += delta;
    quu(1, 1) += delta;
    const double q00 = quu(0, 0), q11 = quu(1, 1), q01 = 0.5 * (quu(0, 1) + quu(1, 0));
    const double det = q00 * q11 - q01 * q01;
    if (!(q00 > piv) || !(det > piv * q00) || !std::isfinite(det)) return false;
    bk.quu_inv << q11 / det, -q01 / det, -q01 / det, q00 / det;
    if (i == 0) break;
    const Mat4 pa = bk.P * bk.a;
    bk.qux = bk.hux + pb.transpose() * bk.a;  // BᵀPA = (PB)ᵀA (P symmetric)
    bk.kfb = -bk.quu_inv * bk.qux;
    Block& prev = w.blk[i - 1];
    Mat4 pnew = prev.hxx + bk.a.transpose() * pa + bk.qux.transpose() * bk.kfb;
    pnew.diagonal().array() += delta;
    CondenseSlacks(c, delta, prev, pnew);
    prev.P = 0.5 * (pnew + pnew.transpose());
  }
  return true;
}

// Vector part of the Riccati recursion and the forward rollout of the Newton step.
void NativeCore::SolveVector() {
  const Context& c = ctx_;
  Workspace& w = *ws_;
  w.blk[c.h - 1].p = w.blk[c.h - 1].gx;
  for (int i = c.h - 1; i >= 0; --i) {
    Block& bk = w.blk[i];
    const Vec4 pb = bk.p + bk.P * bk.bvec;
    const Vec2 qu = bk.gu + bk.b.transpose() * pb;
    bk.kff = -bk.quu_inv * qu;
    if (i == 0) break;
    w.blk[i - 1].p = w.blk[i - 1].gx + bk.a.transpose() * pb + bk.qux.transpose() * bk.kff;
  }
  Vec4 dxprev = Vec4::Zero();
  for (int i = 0; i < c.h; ++i) {
    Block& bk = w.blk[i];
    bk.du = bk.kff;
    if (i > 0) bk.du.noalias() += bk.kfb * dxprev;
    bk.dx = bk.a * dxprev + bk.b * bk.du + bk.bvec;
    bk.pi_new = bk.P * bk.dx + bk.p;
    dxprev = bk.dx;
  }
}

// Slack, t and z steps from (Δu, Δx), and the directional derivative of the barrier
// objective along the step, ∇(σ_f J)ᵀ Δw − μ Σ Δt/t (NaN when the step is not finite).
double NativeCore::Recover(double mu) {
  const Context& c = ctx_;
  Workspace& w = *ws_;
  double dbar = 0.0;
  for (int k = 0; k < c.h; ++k) {
    Block& bk = w.blk[k];
    const Vec4& wq = k == c.h - 1 ? c.qt2 : c.q2;
    const Vec2& du = bk.du;
    const Vec4& dx = bk.dx;
    bk.dt(kSteerLo) = bk.rd(kSteerLo) + du(0);
    bk.dt(kSteerHi) = bk.rd(kSteerHi) - du(0);
    bk.dt(kAccelLo) = bk.rd(kAccelLo) + du(1);
    bk.dt(kAccelHi) = bk.rd(kAccelHi) - du(1);
    bk.dt(kSpeedLo) = bk.rd(kSpeedLo) + dx(3);
    bk.dt(kSpeedHi) = bk.rd(kSpeedHi) - dx(3);
    double grad_s = 0.0;
    for (int j = 0; j < c.m; ++j) {
      const double gdp = bk.cgx[j] * dx(0) + bk.cgy[j] * dx(1);
      bk.ds(j) = -(bk.gs(j) + bk.sc_reg(j) * gdp) / bk.hss(j);
      bk.dt(SlackRow(j)) = bk.rd(SlackRow(j)) + bk.ds(j);
      bk.dt(CollisionRow(j)) = bk.rd(CollisionRow(j)) + gdp + bk.ds(j);
      grad_s += c.rho * bk.ds(j);
    }
    double barrier_dir = 0.0;
    for (int i = 0; i < c.nineq; ++i) {
      bk.dz(i) = mu / bk.t(i) - bk.z(i) - bk.sigma(i) * bk.dt(i);  // z Δt + t Δz = μ − t z
      barrier_dir += bk.dt(i) / bk.t(i);
    }
    Vec4 gradx = wq.cwiseProduct(bk.x - c.goal);
    gradx(3) += c.wv;
    dbar += c.r2.cwiseProduct(bk.u).dot(du) + gradx.dot(dx) + grad_s - mu * barrier_dir;
  }
  return dbar;
}

// Ipopt's inertia correction, with "inertia correct" ⇔ every Riccati pivot Quu ≻ 0.
bool NativeCore::FactorWithRegularization(double& delta) {
  const NativeSettings& s = settings_;
  delta = 0.0;
  if (Factor(0.0)) return true;
  delta = delta_last_ == 0.0 ? s.reg_first : std::max(s.reg_min, s.reg_decrease * delta_last_);
  while (delta <= s.reg_max) {
    if (Factor(delta)) {
      delta_last_ = delta;
      report_.max_regularization = std::max(report_.max_regularization, delta);
      return true;
    }
    delta *= delta_last_ == 0.0 ? s.reg_first_growth : s.reg_growth;
  }
  return false;
}

void NativeCore::ResetRightHandSide() {
  const Context& c = ctx_;
  for (int k = 0; k < c.h; ++k) {
    Block& bk = ws_->blk[k];
    bk.rd.head(c.nineq) = bk.d.head(c.nineq) - bk.t.head(c.nineq);
    bk.bvec = bk.defect;
  }
}

}  // namespace ENDOCP_NATIVE_CORE_NS
}  // namespace native_detail
}  // namespace endocp
