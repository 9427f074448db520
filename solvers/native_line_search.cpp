// Native core: the filter line search of Wächter & Biegler (2006) with one second-order
// correction, the fraction-to-boundary rule and the acceptance of a trial point.

#include <algorithm>
#include <cmath>
#include <limits>

#include "solvers/native_core.h"

namespace endocp {
namespace native_detail {
inline namespace ENDOCP_NATIVE_CORE_NS {

void NativeCore::StepToBoundary(double tau, double& alpha_p, double& alpha_d) const {
  const Context& c = ctx_;
  const Workspace& w = *ws_;
  alpha_p = 1.0;
  alpha_d = 1.0;
  for (int k = 0; k < c.h; ++k) {
    const Block& bk = w.blk[k];
    for (int i = 0; i < c.nineq; ++i) {
      if (bk.dt(i) < 0.0 && -tau * bk.t(i) / bk.dt(i) < alpha_p) {
        alpha_p = -tau * bk.t(i) / bk.dt(i);
      }
      if (bk.dz(i) < 0.0) alpha_d = std::min(alpha_d, -tau * bk.z(i) / bk.dz(i));
    }
  }
}

// Moves the iterate to the trial point; duals by α_d (z) and α_p (π), then the κ_Σ
// safeguard keeps z_i within [μ/(κ_Σ t_i), κ_Σ μ/t_i].
void NativeCore::Accept(double alpha_p, double alpha_d, double mu) {
  const Context& c = ctx_;
  Workspace& w = *ws_;
  const double ks = settings_.dual_safeguard;
  for (int k = 0; k < c.h; ++k) {
    Block& bk = w.blk[k];
    bk.u = bk.u_tr;
    bk.x = bk.x_tr;
    bk.s.head(c.m) = bk.s_tr.head(c.m);
    bk.t.head(c.nineq) = bk.t_tr.head(c.nineq);
    for (int i = 0; i < c.nineq; ++i) {
      const double z = bk.z(i) + alpha_d * bk.dz(i);
      bk.z(i) = std::clamp(z, mu / (ks * bk.t(i)), ks * mu / bk.t(i));
    }
    bk.pi += alpha_p * (bk.pi_new - bk.pi);
  }
}

// Filter line search of Wächter & Biegler (2006) on (θ, φ) = (‖h‖₁ + ‖d − t‖₁,
// J − μ Σ log t), with one second-order correction. With `force` a step the filter
// rejects is taken anyway at the fraction-to-boundary length (after a reset of the
// filter), the last resort before a line-search failure.
LineSearchResult NativeCore::LineSearch(double mu, double tau, double theta_max,
                                        double theta_min,
                                        const PointValues& cur, PointValues& trial,
                                        bool force) {
  const NativeSettings& s = settings_;
  const Context& c = ctx_;
  Workspace& w = *ws_;
  double dbar = Recover(mu);
  if (!std::isfinite(dbar)) return LineSearchResult::kRejected;
  double alpha_p = 1.0, alpha_d = 1.0;
  StepToBoundary(tau, alpha_p, alpha_d);
  const double theta0 = cur.infeasibility;
  const double phi0 = cur.objective - mu * cur.barrier;
  const double round = 10.0 * std::numeric_limits<double>::epsilon() * std::abs(phi0);
  // Smallest step before giving up (Ipopt's α_min with γ_α = 0.05).
  double alpha_min = s.filter_gamma_theta;
  if (dbar < 0.0) {
    alpha_min = std::min({s.filter_gamma_theta, s.filter_gamma_phi * theta0 / -dbar,
                          s.filter_delta * std::pow(theta0, s.filter_s_theta) /
                              std::pow(-dbar, s.filter_s_phi)});
  }
  alpha_min = std::max(s.min_step, 0.05 * alpha_min);
  auto acceptable = [&](const PointValues& v, double alpha, bool& f_type) {
    const double theta = v.infeasibility, phi = v.objective - mu * v.barrier;
    f_type = false;
    if (!(theta <= theta_max) || !std::isfinite(phi)) return false;
    if (filter_.Dominates(theta, phi)) return false;
    const bool switching = dbar < 0.0 && alpha * std::pow(-dbar, s.filter_s_phi) >
                                              s.filter_delta * std::pow(theta0, s.filter_s_theta);
    if (theta0 <= theta_min && switching) {
      f_type = true;
      return phi - phi0 <= s.filter_eta_phi * alpha * dbar + round;
    }
    return theta <= (1.0 - s.filter_gamma_theta) * theta0 ||
           phi - phi0 <= -s.filter_gamma_phi * theta0 + round;
  };
  auto accept = [&](double ap, double ad, bool f_type) {
    if (!f_type) {
      filter_.Add((1.0 - s.filter_gamma_theta) * theta0, phi0 - s.filter_gamma_phi * theta0);
    }
    Accept(ap, ad, mu);
  };
  double alpha = alpha_p;
  for (int bt = 0; alpha >= alpha_min; ++bt) {
    bool f_type = false;
    const bool ok = Trial(alpha, trial);
    if (ok && acceptable(trial, alpha, f_type)) {
      accept(alpha, alpha_d, f_type);
      return LineSearchResult::kAccepted;
    }
    // Second-order correction of the full step when the infeasibility grew:
    // rhs c_soc = α c(w) + c(w + αΔ), same matrix.
    if (bt == 0 && s.second_order_correction && ok && trial.infeasibility >= theta0) {
      for (int k = 0; k < c.h; ++k) {
        Block& bk = w.blk[k];
        bk.rd.head(c.nineq) =
            alpha * (bk.d.head(c.nineq) - bk.t.head(c.nineq)) + bk.rd_tr.head(c.nineq);
        bk.bvec = alpha * bk.defect + bk.defect_tr;
      }
      BuildGradient(mu);
      SolveVector();
      if (std::isfinite(Recover(mu))) {
        double ap_soc = 1.0, ad_soc = 1.0;
        StepToBoundary(tau, ap_soc, ad_soc);
        PointValues soc;
        bool f_soc = false;
        if (Trial(ap_soc, soc) && acceptable(soc, alpha, f_soc)) {
          accept(ap_soc, ad_soc, f_soc);
          ++report_.soc_accepted;
          return LineSearchResult::kAccepted;
        }
      }
      // Back to the original step for the backtracking that follows.
      ResetRightHandSide();
      BuildGradient(mu);
      SolveVector();
      dbar = Recover(mu);
    }
    ++report_.backtracks;
    alpha *= s.backtrack;
  }
  if (force && Trial(alpha_p, trial)) {
    filter_.Reset();
    Accept(alpha_p, alpha_d, mu);
    return LineSearchResult::kForced;
  }
  return LineSearchResult::kRejected;
}

}  // namespace ENDOCP_NATIVE_CORE_NS
}  // namespace native_detail
}  // namespace endocp
