// Native core: the scaled KKT error E_0 and the barrier error E_μ at the iterate.

#include <algorithm>
#include <cmath>
#include <limits>

#include "solvers/native_core.h"

namespace endocp {
namespace native_detail {
inline namespace ENDOCP_NATIVE_CORE_NS {

// Ipopt's definition, at the iterate as EvaluateIterate left it:
//   E_0 = max(‖∇L‖∞ / s_d, max(‖h‖∞, ‖d − t‖∞), ‖t∘z‖∞ / s_c),
//   s_d = max(s_max, (‖π‖₁ + ‖z‖₁)/(n_eq + n_ineq)) / s_max, s_c = max(s_max, ‖z‖₁/n_ineq) / s_max.
KktError NativeCore::ComputeKktError() const {
  const Context& c = ctx_;
  const Workspace& w = *ws_;
  double stat = 0.0, feas = 0.0, sum_pi = 0.0, sum_z = 0.0;
  double tz_min = std::numeric_limits<double>::infinity(), tz_max = -tz_min;
  for (int k = 0; k < c.h; ++k) {
    const Block& bk = w.blk[k];
    const Iterate& pt = bk.cur;
    const Vec4& wq = k == c.h - 1 ? c.qt2 : c.q2;
    const IneqVec& z = pt.z;
    // ∂L/∂u_k = 2R u + Bᵀπ_{k+1} − Σ z ∇_u d (B non-zero at (2,0), (3,1) only)
    Vec2 ru = c.r2.cwiseProduct(pt.u);
    ru(0) += bk.b(2, 0) * pt.pi(2) - (z(kSteerLo) - z(kSteerHi));
    ru(1) += bk.b(3, 1) * pt.pi(3) - (z(kAccelLo) - z(kAccelHi));
    // ∂L/∂x_{k+1} = ∇J − π_{k+1} + A_{k+1}ᵀ π_{k+2} − Σ z ∇_x d (A = I + E, see Linearize)
    Vec4 rx = wq.cwiseProduct(pt.x - c.goal) - pt.pi;
    rx(3) += c.wv - (z(kSpeedLo) - z(kSpeedHi));
    if (k + 1 < c.h) {
      const Mat4& a = w.blk[k + 1].a;
      const Vec4& pn = w.blk[k + 1].cur.pi;
      rx += pn;
      rx(2) += a(0, 2) * pn(0) + a(1, 2) * pn(1);
      rx(3) += a(0, 3) * pn(0) + a(1, 3) * pn(1) + a(2, 3) * pn(2);
    }
    double rs = 0.0;
    for (int j = 0; j < c.m; ++j) {
      const double zc = z(CollisionRow(j));
      rx(0) -= zc * bk.cgx[j];
      rx(1) -= zc * bk.cgy[j];
      rs = std::max(rs, std::abs(c.rho - z(SlackRow(j)) - zc));
    }
    stat = std::max({stat, ru.cwiseAbs().maxCoeff(), rx.cwiseAbs().maxCoeff(), rs});
    double feas_k = bk.res.defect.cwiseAbs().maxCoeff();
    for (int i = 0; i < c.nineq; ++i) {
      const double tz = pt.t(i) * z(i);  // t, z > 0
      feas_k = std::max(feas_k, std::abs(bk.res.rd(i)));
      tz_min = std::min(tz_min, tz);
      tz_max = std::max(tz_max, tz);
      sum_z += z(i);
    }
    feas = std::max(feas, feas_k);
    sum_pi += pt.pi.cwiseAbs().sum();
  }
  const double n_ineq = static_cast<double>(c.h * c.nineq);
  const double s_d = std::max(kScaleMax, (sum_pi + sum_z) / (n_ineq + kNx * c.h)) / kScaleMax;
  const double s_c = std::max(kScaleMax, sum_z / n_ineq) / kScaleMax;
  KktError e;
  e.stationarity = stat / s_d;
  e.feasibility = feas;
  e.complementarity = std::max(0.0, tz_max) / s_c;
  e.compl_scale = s_c;
  e.tz_min = tz_min;
  e.tz_max = tz_max;
  return e;
}

// E_μ: E_0 with ‖t∘z − μ‖∞ = max(max t∘z − μ, μ − min t∘z) in place of ‖t∘z‖∞ (the
// same number: rounding of a − μ is monotone in a).
double NativeCore::BarrierError(double mu, const KktError& error) {
  const double comp = std::max({0.0, error.tz_max - mu, mu - error.tz_min});
  return std::max(std::max(error.stationarity, error.feasibility), comp / error.compl_scale);
}

}  // namespace ENDOCP_NATIVE_CORE_NS
}  // namespace native_detail
}  // namespace endocp
