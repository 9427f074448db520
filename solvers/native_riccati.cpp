// Native core: the Newton step. Condenses the KKT system over t, z and the slacks s,
// factors it by a Riccati recursion with Ipopt's inertia correction W + δI, and solves
// it for the step of the iterate or for a second-order correction.

#include <algorithm>
#include <cmath>
#include <optional>

#include "solvers/bicycle.h"
#include "solvers/native_core.h"

namespace endocp {
namespace native_detail {
inline namespace ENDOCP_NATIVE_CORE_NS {
namespace {

// Where the right-hand side (r_d, b) of the Newton system is: the residuals of the iterate
// (the Newton step), or those a second-order correction wrote over Block::res_trial.
enum class Rhs { kIterate, kSecondOrder };

const Residuals& RightHandSide(const Block& bk, Rhs rhs) {
  return rhs == Rhs::kIterate ? bk.res : bk.res_trial;
}

// Hessian of the Lagrangian condensed over t, z and the slacks s (independent of μ).
void BuildHessian(const Context& c, Workspace& w) {
  for (int k = 0; k < c.h; ++k) {
    Block& bk = w.blk[k];
    const Iterate& pt = bk.cur;
    for (int i = 0; i < c.nineq; ++i) bk.sigma(i) = pt.z(i) * bk.inv_t(i);
    bk.huu.setZero();
    bk.huu(0, 0) = c.r2(0) + bk.sigma(kSteerLo) + bk.sigma(kSteerHi);
    bk.huu(1, 1) = c.r2(1) + bk.sigma(kAccelLo) + bk.sigma(kAccelHi);
    const Vec4& wq = k == c.h - 1 ? c.qt2 : c.q2;
    bk.hxx = wq.asDiagonal();
    bk.hxx(3, 3) += bk.sigma(kSpeedLo) + bk.sigma(kSpeedHi);
    bk.hux.setZero();
    for (int j = 0; j < c.m; ++j) {
      const double curv = 2.0 * pt.z(CollisionRow(j));  // −z_c ∇²c = −2 z_c I
      bk.hxx(0, 0) -= curv;
      bk.hxx(1, 1) -= curv;
    }
  }
  // Curvature of πᵀf of each dynamics step (u_k block, and x_k block for k ≥ 1).
  for (int k = 0; k < c.h; ++k) {
    Block& bk = w.blk[k];
    const Vec4& pi = bk.cur.pi;
    // BicycleSecondOrder(model, x_k, u_k, π_{k+1}) from the values EvaluateIterate kept.
    const double dt = c.model.dt, l = c.model.wheelbase;
    BicycleCurvature cu;
    cu.theta_theta = -dt * bk.v_prev * (pi(0) * bk.trig.cos_th + pi(1) * bk.trig.sin_th);
    cu.theta_v = dt * (-pi(0) * bk.trig.sin_th + pi(1) * bk.trig.cos_th);
    cu.v_phi = pi(2) * dt * bk.trig.sec2_phi / l;
    cu.phi_phi = pi(2) * 2.0 * dt * bk.v_prev * bk.trig.sec2_phi * bk.trig.tan_phi / l;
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

// Condensed gradient ĝ = ∇J − ∇dᵀζ, ζ = μ/t − Σ r_d.
void BuildGradient(const Context& c, double mu, Rhs rhs, Workspace& w) {
  for (int k = 0; k < c.h; ++k) {
    Block& bk = w.blk[k];
    const Iterate& pt = bk.cur;
    const IneqVec& rd = RightHandSide(bk, rhs).rd;
    IneqVec zeta;
    for (int i = 0; i < c.nineq; ++i) zeta(i) = mu * bk.inv_t(i) - bk.sigma(i) * rd(i);
    for (int j = 0; j < c.m; ++j) {
      zeta(CollisionRow(j)) = mu * bk.inv_t(CollisionRow(j)) - bk.sc_reg(j) * rd(CollisionRow(j));
    }
    bk.gu = c.r2.cwiseProduct(pt.u);
    bk.gu(0) -= zeta(kSteerLo) - zeta(kSteerHi);
    bk.gu(1) -= zeta(kAccelLo) - zeta(kAccelHi);
    const Vec4& wq = k == c.h - 1 ? c.qt2 : c.q2;
    bk.gx = wq.cwiseProduct(pt.x - c.goal);
    bk.gx(3) += c.wv - (zeta(kSpeedLo) - zeta(kSpeedHi));
    for (int j = 0; j < c.m; ++j) {
      const double gs = c.rho - zeta(SlackRow(j)) - zeta(CollisionRow(j));
      const double coef = -zeta(CollisionRow(j)) - bk.sc_reg(j) * gs / bk.hss(j);
      bk.gx(0) += coef * bk.cgx[j];
      bk.gx(1) += coef * bk.cgy[j];
      bk.gs(j) = gs;
    }
  }
}

// Vector part of the Riccati recursion and the forward rollout of (Δu, Δx, π⁺), with the
// sparsity of A and B (see MultiplyBySparseA).
void SolveVector(const Context& c, Rhs rhs, Workspace& w) {
  w.blk[c.h - 1].p = w.blk[c.h - 1].gx;
  for (int i = c.h - 1; i >= 0; --i) {
    Block& bk = w.blk[i];
    const Vec4 pb = bk.p + bk.P * RightHandSide(bk, rhs).defect;
    const Vec2 qu(bk.gu(0) + bk.b(2, 0) * pb(2), bk.gu(1) + bk.b(3, 1) * pb(3));  // ĝ_u + Bᵀ pb
    bk.kff = -bk.quu_inv * qu;
    if (i == 0) break;
    Vec4 atpb = pb;  // Aᵀ pb
    atpb(2) += bk.a(0, 2) * pb(0) + bk.a(1, 2) * pb(1);
    atpb(3) += bk.a(0, 3) * pb(0) + bk.a(1, 3) * pb(1) + bk.a(2, 3) * pb(2);
    w.blk[i - 1].p = w.blk[i - 1].gx + atpb + bk.qux.transpose() * bk.kff;
  }
  Vec4 dxprev = Vec4::Zero();
  for (int i = 0; i < c.h; ++i) {
    Block& bk = w.blk[i];
    Iterate& st = bk.step;
    st.u = bk.kff;
    if (i > 0) st.u.noalias() += bk.kfb * dxprev;
    Vec4 dx = dxprev + RightHandSide(bk, rhs).defect;  // A Δx_k + B Δu_k + b_k
    dx(0) += bk.a(0, 2) * dxprev(2) + bk.a(0, 3) * dxprev(3);
    dx(1) += bk.a(1, 2) * dxprev(2) + bk.a(1, 3) * dxprev(3);
    dx(2) += bk.a(2, 3) * dxprev(3) + bk.b(2, 0) * st.u(0);
    dx(3) += bk.b(3, 1) * st.u(1);
    st.x = dx;
    st.pi = bk.P * st.x + bk.p;
    dxprev = st.x;
  }
}

// Slack, t and z steps from (Δu, Δx), and the directional derivative of the barrier
// objective along the step, ∇(σ_f J)ᵀ Δw − μ Σ Δt/t (NaN when the step is not finite).
double Recover(const Context& c, double mu, Rhs rhs, Workspace& w) {
  double dbar = 0.0;
  for (int k = 0; k < c.h; ++k) {
    Block& bk = w.blk[k];
    const Iterate& pt = bk.cur;
    const IneqVec& rd = RightHandSide(bk, rhs).rd;
    Iterate& st = bk.step;
    const Vec4& wq = k == c.h - 1 ? c.qt2 : c.q2;
    const Vec2& du = st.u;
    const Vec4& dx = st.x;
    st.t(kSteerLo) = rd(kSteerLo) + du(0);
    st.t(kSteerHi) = rd(kSteerHi) - du(0);
    st.t(kAccelLo) = rd(kAccelLo) + du(1);
    st.t(kAccelHi) = rd(kAccelHi) - du(1);
    st.t(kSpeedLo) = rd(kSpeedLo) + dx(3);
    st.t(kSpeedHi) = rd(kSpeedHi) - dx(3);
    double grad_s = 0.0;
    for (int j = 0; j < c.m; ++j) {
      const double gdp = bk.cgx[j] * dx(0) + bk.cgy[j] * dx(1);
      st.s(j) = -(bk.gs(j) + bk.sc_reg(j) * gdp) / bk.hss(j);
      st.t(SlackRow(j)) = rd(SlackRow(j)) + st.s(j);
      st.t(CollisionRow(j)) = rd(CollisionRow(j)) + gdp + st.s(j);
      grad_s += c.rho * st.s(j);
    }
    double barrier_dir = 0.0;
    for (int i = 0; i < c.nineq; ++i) {
      st.z(i) = mu * bk.inv_t(i) - pt.z(i) - bk.sigma(i) * st.t(i);  // z Δt + t Δz = μ − t z
      barrier_dir += st.t(i) * bk.inv_t(i);
    }
    Vec4 gradx = wq.cwiseProduct(pt.x - c.goal);
    gradx(3) += c.wv;
    dbar += c.r2.cwiseProduct(pt.u).dot(du) + gradx.dot(dx) + grad_s - mu * barrier_dir;
  }
  return dbar;
}

// The step for the right-hand side `rhs`, with the matrix of the last Factor; returns its
// directional derivative (see Recover).
double SolveNewtonSystem(const Context& c, double mu, Rhs rhs, Workspace& w) {
  BuildGradient(c, mu, rhs, w);
  SolveVector(c, rhs, w);
  return Recover(c, mu, rhs, w);
}

// The dynamics Jacobians have fixed sparsity (Linearize): A = I + E with E non-zero only
// at (0,2), (0,3), (1,2), (1,3), (2,3), and B non-zero only at (2,0), (3,1). The Riccati
// products use it: M A adds multiples of columns 0..2 to columns 2 and 3, Aᵀ M multiples
// of rows 0..2 to rows 2 and 3.
template <typename M>
void MultiplyBySparseA(const Mat4& a, M& m) {  // m ← m A
  m.col(3) += a(0, 3) * m.col(0) + a(1, 3) * m.col(1) + a(2, 3) * m.col(2);
  m.col(2) += a(0, 2) * m.col(0) + a(1, 2) * m.col(1);
}

void MultiplyBySparseATransposed(const Mat4& a, Mat4& m) {  // m ← Aᵀ m
  m.row(3) += a(0, 3) * m.row(0) + a(1, 3) * m.row(1) + a(2, 3) * m.row(2);
  m.row(2) += a(0, 2) * m.row(0) + a(1, 2) * m.row(1);
}

}  // namespace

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
    const double b20 = bk.b(2, 0), b31 = bk.b(3, 1);
    Mat42 pb;  // P B: only columns 2 and 3 of P enter
    pb.col(0) = b20 * bk.P.col(2);
    pb.col(1) = b31 * bk.P.col(3);
    Mat2 quu = bk.huu;  // R̂ + Bᵀ P B + δI
    quu(0, 0) += b20 * pb(2, 0) + delta;
    quu(0, 1) += b20 * pb(2, 1);
    quu(1, 0) += b31 * pb(3, 0);
    quu(1, 1) += b31 * pb(3, 1) + delta;
    const double q00 = quu(0, 0), q11 = quu(1, 1), q01 = 0.5 * (quu(0, 1) + quu(1, 0));
    const double det = q00 * q11 - q01 * q01;
    if (!(q00 > piv) || !(det > piv * q00) || !std::isfinite(det)) return false;
    const double inv_det = 1.0 / det;
    bk.quu_inv << q11 * inv_det, -q01 * inv_det, -q01 * inv_det, q00 * inv_det;
    if (i == 0) break;
    Mat24 pba = pb.transpose();  // BᵀPA = (PB)ᵀA (P symmetric)
    MultiplyBySparseA(bk.a, pba);
    bk.qux = bk.hux + pba;
    bk.kfb = -bk.quu_inv * bk.qux;
    Mat4 apa = bk.P;  // AᵀPA
    MultiplyBySparseA(bk.a, apa);
    MultiplyBySparseATransposed(bk.a, apa);
    Block& prev = w.blk[i - 1];
    Mat4 pnew = prev.hxx + apa;
    pnew.noalias() += bk.qux.transpose() * bk.kfb;
    pnew.diagonal().array() += delta;
    CondenseSlacks(c, delta, prev, pnew);
    prev.P = 0.5 * (pnew + pnew.transpose());
  }
  return true;
}

// Ipopt's inertia correction, with "inertia correct" ⇔ every Riccati pivot Quu ≻ 0.
// Returns the δ that factored (nullopt beyond reg_max); δ_last is the memory between
// iterations of a solve.
std::optional<double> NativeCore::FactorWithRegularization(double& delta_last) {
  const NativeSettings& s = settings_;
  if (Factor(0.0)) return 0.0;
  double delta = delta_last == 0.0 ? s.reg_first : std::max(s.reg_min, s.reg_decrease * delta_last);
  while (delta <= s.reg_max) {
    if (Factor(delta)) {
      delta_last = delta;
      report_.max_regularization = std::max(report_.max_regularization, delta);
      return delta;
    }
    delta *= delta_last == 0.0 ? s.reg_first_growth : s.reg_growth;
  }
  return std::nullopt;
}

// The Newton step of the iterate, factored with the smallest δ that works.
std::optional<Direction> NativeCore::ComputeSearchDirection(Progress& progress) {
  BuildHessian(ctx_, *ws_);
  const std::optional<double> delta = FactorWithRegularization(progress.delta_last);
  if (!delta) return std::nullopt;
  return Direction{*delta, NewtonStep(progress.mu)};
}

// After a failed line search: the step refactored with a larger δ than `delta` (a
// shorter, more gradient-like step); nullopt beyond reg_max.
std::optional<Direction> NativeCore::ComputeFallbackDirection(double delta, double mu) {
  const NativeSettings& s = settings_;
  delta = std::max(10.0 * delta, 100.0 * s.reg_first);
  while (delta <= s.reg_max && !Factor(delta)) delta *= s.reg_growth;
  if (delta > s.reg_max) return std::nullopt;
  report_.max_regularization = std::max(report_.max_regularization, delta);
  return Direction{delta, NewtonStep(mu)};
}

// The step for the residuals of the iterate; returns its directional derivative.
double NativeCore::NewtonStep(double mu) {
  return SolveNewtonSystem(ctx_, mu, Rhs::kIterate, *ws_);
}

// Second-order correction of the trial point at α (the last EvaluateTrialPoint), same
// matrix: right-hand side c_soc = α c(w) + c(w + αΔ), written over Block::res_trial.
double NativeCore::SecondOrderCorrection(double mu, double alpha) {
  const Context& c = ctx_;
  for (int k = 0; k < c.h; ++k) {
    Block& bk = ws_->blk[k];
    Residuals& soc = bk.res_trial;
    soc.rd.head(c.nineq) = alpha * bk.res.rd.head(c.nineq) + soc.rd.head(c.nineq);
    soc.defect = alpha * bk.res.defect + soc.defect;
  }
  return SolveNewtonSystem(c, mu, Rhs::kSecondOrder, *ws_);
}

}  // namespace ENDOCP_NATIVE_CORE_NS
}  // namespace native_detail
}  // namespace endocp
