// Native core: the problem evaluated at the iterate (with derivatives) or at a trial point
// of the line search (values only).

#include <cmath>
#include <optional>

#include "solvers/native_core.h"

namespace endocp {
namespace native_detail {
inline namespace ENDOCP_NATIVE_CORE_NS {
namespace {

// x⁺ = f(x, u), with the expressions of BicycleStep.
void Step(const BicycleParams& p, const Vec4& x, const Vec2& u, Vec4& next) {
  const double theta = x(2), v = x(3);
  next(0) = x(0) + p.dt * v * std::cos(theta);
  next(1) = x(1) + p.dt * v * std::sin(theta);
  next(2) = theta + p.dt * v * std::tan(u(0)) / p.wheelbase;
  next(3) = v + p.dt * u(1);
}

// f, A = ∂f/∂x, B = ∂f/∂u in one pass; keeps the trigonometric values in `bk` for the
// curvature (BicycleSecondOrder without re-evaluating them).
void StepJacobians(const BicycleParams& p, const Vec4& x, const Vec2& u, Vec4& next,
                   Block& bk) {
  const double theta = x(2), v = x(3);
  const double c = std::cos(theta), s = std::sin(theta), tn = std::tan(u(0));
  const double cphi = std::cos(u(0));
  const double sec2 = 1.0 / (cphi * cphi);
  bk.cos_th = c;
  bk.sin_th = s;
  bk.tan_phi = tn;
  bk.sec2_phi = sec2;
  bk.v_prev = v;
  next(0) = x(0) + p.dt * v * c;
  next(1) = x(1) + p.dt * v * s;
  next(2) = theta + p.dt * v * tn / p.wheelbase;
  next(3) = v + p.dt * u(1);
  Mat4& a = bk.a;
  a.setIdentity();
  a(0, 2) = -p.dt * v * s;
  a(0, 3) = p.dt * c;
  a(1, 2) = p.dt * v * c;
  a(1, 3) = p.dt * s;
  a(2, 3) = p.dt * tn / p.wheelbase;
  Mat42& b = bk.b;
  b.setZero();
  b(2, 0) = p.dt * v * sec2 / p.wheelbase;
  b(3, 1) = p.dt;
}

// Stage cost of block k (the terms MpcProblem::Objective sums for step k+1).
double StageCost(const Context& c, int k, const Iterate& pt) {
  const Vec4 e = pt.x - c.goal;
  const Vec4& w = k == c.h - 1 ? c.qt2 : c.q2;
  double j = 0.5 * e.dot(w.cwiseProduct(e)) + c.wv * pt.x(3) +
             0.5 * pt.u.dot(c.r2.cwiseProduct(pt.u));
  for (int o = 0; o < c.m; ++o) j += c.rho * pt.s(o);
  return j;
}

double LogSum(const IneqVec& t, int n) {
  // Products of four slacks (each ≥ 1e-300^(1/4) in practice) keep the log count low
  // without risking underflow.
  double sum = 0.0;
  int i = 0;
  for (; i + 4 <= n; i += 4) sum += std::log((t(i) * t(i + 1)) * (t(i + 2) * t(i + 3)));
  for (; i < n; ++i) sum += std::log(t(i));
  return sum;
}

// Residuals of block k at `pt` from next = f(x_k, u_k) and d = d_k(w), and the block's
// terms of the point's values.
void AddBlock(const Context& c, int k, const Iterate& pt, const Vec4& next, const IneqVec& d,
              Residuals& r, PointValues& v) {
  r.defect = next - pt.x;
  r.rd.head(c.nineq) = d.head(c.nineq) - pt.t.head(c.nineq);
  v.objective += StageCost(c, k, pt);
  v.barrier += LogSum(pt.t, c.nineq);
  v.infeasibility += r.defect.cwiseAbs().sum() + r.rd.head(c.nineq).cwiseAbs().sum();
}

}  // namespace

void Inequalities(const Context& c, const Block& bk, const Iterate& pt, IneqVec& d,
                  double* cgx, double* cgy) {
  d(kSteerLo) = pt.u(0) + c.steer_max;
  d(kSteerHi) = c.steer_max - pt.u(0);
  d(kAccelLo) = pt.u(1) - c.accel_min;
  d(kAccelHi) = c.accel_max - pt.u(1);
  d(kSpeedLo) = pt.x(3) - c.speed_min;
  d(kSpeedHi) = c.speed_max - pt.x(3);
  for (int j = 0; j < c.m; ++j) {
    const double ex = pt.x(0) - bk.ox[j], ey = pt.x(1) - bk.oy[j];
    d(SlackRow(j)) = pt.s(j);
    d(CollisionRow(j)) = ex * ex + ey * ey - bk.rr[j] + pt.s(j);
    if (cgx != nullptr) {
      cgx[j] = 2.0 * ex;
      cgy[j] = 2.0 * ey;
    }
  }
}

// Residuals, A, B and ∇c at the iterate (Block::res and the evaluation members).
PointValues NativeCore::EvaluateIterate() {
  const Context& c = ctx_;
  Workspace& w = *ws_;
  PointValues v;
  for (int k = 0; k < c.h; ++k) {
    Block& bk = w.blk[k];
    const Vec4& xprev = k == 0 ? c.x0 : w.blk[k - 1].cur.x;
    Vec4 next;
    StepJacobians(c.model, xprev, bk.cur.u, next, bk);
    IneqVec d;
    Inequalities(c, bk, bk.cur, d, bk.cgx, bk.cgy);
    AddBlock(c, k, bk.cur, next, d, bk.res, v);
  }
  return v;
}

// Sets the trial point w + αΔ (u, x, s, t of Block::step) and its residuals.
std::optional<PointValues> NativeCore::EvaluateTrialPoint(double alpha) {
  const Context& c = ctx_;
  Workspace& w = *ws_;
  PointValues v;
  for (int k = 0; k < c.h; ++k) {
    Block& bk = w.blk[k];
    Iterate& tr = bk.trial;
    tr.u = bk.cur.u + alpha * bk.step.u;
    tr.x = bk.cur.x + alpha * bk.step.x;
    tr.s.head(c.m) = bk.cur.s.head(c.m) + alpha * bk.step.s.head(c.m);
    tr.t.head(c.nineq) = bk.cur.t.head(c.nineq) + alpha * bk.step.t.head(c.nineq);
    const Vec4& xprev = k == 0 ? c.x0 : w.blk[k - 1].trial.x;
    Vec4 next;
    Step(c.model, xprev, tr.u, next);
    IneqVec d;
    Inequalities(c, bk, tr, d, nullptr, nullptr);
    AddBlock(c, k, tr, next, d, bk.res_trial, v);
  }
  if (!std::isfinite(v.objective) || !std::isfinite(v.barrier) ||
      !std::isfinite(v.infeasibility)) {
    return std::nullopt;
  }
  return v;
}

}  // namespace ENDOCP_NATIVE_CORE_NS
}  // namespace native_detail
}  // namespace endocp
