// Native core: the problem evaluated at the iterate (with derivatives) or at a trial point
// of the line search (values only).

#include <cmath>

#include "solvers/native_core.h"

namespace endocp {
namespace native_detail {
inline namespace ENDOCP_NATIVE_CORE_NS {

// Inequality values of block k at (u, x, s); also ∇_p c_j when cgx is given.
void Inequalities(const Context& c, const Block& bk, const Vec2& u, const Vec4& x,
                  const ObsVec& s, IneqVec& d, double* cgx, double* cgy) {
  d(kSteerLo) = u(0) + c.steer_max;
  d(kSteerHi) = c.steer_max - u(0);
  d(kAccelLo) = u(1) - c.accel_min;
  d(kAccelHi) = c.accel_max - u(1);
  d(kSpeedLo) = x(3) - c.speed_min;
  d(kSpeedHi) = c.speed_max - x(3);
  for (int j = 0; j < c.m; ++j) {
    const double ex = x(0) - bk.ox[j], ey = x(1) - bk.oy[j];
    d(SlackRow(j)) = s(j);
    d(CollisionRow(j)) = ex * ex + ey * ey - bk.rr[j] + s(j);
    if (cgx != nullptr) {
      cgx[j] = 2.0 * ex;
      cgy[j] = 2.0 * ey;
    }
  }
}

// Stage cost of block k (the terms MpcProblem::Objective sums for step k+1).
double StageCost(const Context& c, int k, const Vec2& u, const Vec4& x, const ObsVec& s) {
  const Vec4 e = x - c.goal;
  const Vec4& w = k == c.h - 1 ? c.qt2 : c.q2;
  double j = 0.5 * e.dot(w.cwiseProduct(e)) + c.wv * x(3) + 0.5 * u.dot(c.r2.cwiseProduct(u));
  for (int o = 0; o < c.m; ++o) j += c.rho * s(o);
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

void NativeCore::Evaluate(PointValues& v) {
  const Context& c = ctx_;
  Workspace& w = *ws_;
  v = PointValues{};
  for (int k = 0; k < c.h; ++k) {
    Block& bk = w.blk[k];
    const Vec4& xprev = k == 0 ? c.x0 : w.blk[k - 1].x;
    Vec4 next;
    StepJacobians(c.model, xprev, bk.u, next, bk.a, bk.b, bk);
    bk.defect = next - bk.x;
    Inequalities(c, bk, bk.u, bk.x, bk.s, bk.d, bk.cgx, bk.cgy);
    bk.rd.head(c.nineq) = bk.d.head(c.nineq) - bk.t.head(c.nineq);
    v.objective += StageCost(c, k, bk.u, bk.x, bk.s);
    v.barrier += LogSum(bk.t, c.nineq);
    v.infeasibility += bk.defect.cwiseAbs().sum() + bk.rd.head(c.nineq).cwiseAbs().sum();
  }
}

// Evaluates the trial point w + αΔ (the step in du, dx, ds, dt). False if not finite.
bool NativeCore::Trial(double alpha, PointValues& v) {
  const Context& c = ctx_;
  Workspace& w = *ws_;
  v = PointValues{};
  for (int k = 0; k < c.h; ++k) {
    Block& bk = w.blk[k];
    bk.u_tr = bk.u + alpha * bk.du;
    bk.x_tr = bk.x + alpha * bk.dx;
    bk.s_tr.head(c.m) = bk.s.head(c.m) + alpha * bk.ds.head(c.m);
    bk.t_tr.head(c.nineq) = bk.t.head(c.nineq) + alpha * bk.dt.head(c.nineq);
    const Vec4& xprev = k == 0 ? c.x0 : w.blk[k - 1].x_tr;
    Vec4 next;
    Step(c.model, xprev, bk.u_tr, next);
    bk.defect_tr = next - bk.x_tr;
    IneqVec d;
    Inequalities(c, bk, bk.u_tr, bk.x_tr, bk.s_tr, d, nullptr, nullptr);
    bk.rd_tr.head(c.nineq) = d.head(c.nineq) - bk.t_tr.head(c.nineq);
    v.objective += StageCost(c, k, bk.u_tr, bk.x_tr, bk.s_tr);
    v.barrier += LogSum(bk.t_tr, c.nineq);
    v.infeasibility += bk.defect_tr.cwiseAbs().sum() + bk.rd_tr.head(c.nineq).cwiseAbs().sum();
  }
  return std::isfinite(v.objective) && std::isfinite(v.barrier) && std::isfinite(v.infeasibility);
}

}  // namespace ENDOCP_NATIVE_CORE_NS
}  // namespace native_detail
}  // namespace endocp
