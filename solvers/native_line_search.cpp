// Native core: the filter line search of Wächter & Biegler (2006) with one second-order
// correction, the fraction-to-boundary rule, the fallbacks when no step is acceptable,
// and the acceptance of a trial point.

#include <algorithm>
#include <cmath>
#include <limits>
#include <optional>

#if defined(__AVX2__)
#include <immintrin.h>
#endif

#include "solvers/native_core.h"

namespace endocp {
namespace native_detail {
inline namespace ENDOCP_NATIVE_CORE_NS {
namespace {

// min(α, τ v_i / −Δ_i over the rows i < n with Δ_i < 0), for one block's rows: four rows
// per AVX2 instruction, else one at a time with the same divisions (min is exact, so
// both give the same α).
double MinRatio(const IneqVec& v, const IneqVec& step, int n, double tau, double alpha) {
#if defined(__AVX2__)
  const __m256d vtau = _mm256_set1_pd(tau), zero = _mm256_setzero_pd();
  __m256d best = _mm256_set1_pd(alpha);
  for (int i = 0; i < n; i += 4) {  // kMaxIneq is a multiple of 4: the loads stay inside
    const __m256d d = _mm256_loadu_pd(step.data() + i);
    const __m256d lanes = _mm256_cmp_pd(_mm256_set_pd(i + 3, i + 2, i + 1, i),
                                        _mm256_set1_pd(n), _CMP_LT_OQ);
    const __m256d take = _mm256_and_pd(_mm256_cmp_pd(d, zero, _CMP_LT_OQ), lanes);
    const __m256d ratio =
        _mm256_div_pd(_mm256_mul_pd(vtau, _mm256_loadu_pd(v.data() + i)), _mm256_sub_pd(zero, d));
    best = _mm256_blendv_pd(best, _mm256_min_pd(ratio, best), take);
  }
  alignas(32) double lane[4];
  _mm256_store_pd(lane, best);
  return std::min(std::min(lane[0], lane[1]), std::min(lane[2], lane[3]));
#else
  for (int i = 0; i < n; ++i) {
    if (step(i) < 0.0) alpha = std::min(alpha, tau * v(i) / (0.0 - step(i)));
  }
  return alpha;
#endif
}

// Largest step lengths in (0, 1] that keep t + αΔt ≥ (1 − τ) t and z + αΔz ≥ (1 − τ) z:
// α = min(1, min over Δ < 0 of τ v / −Δ).
StepLengths StepToBoundary(const Context& c, double tau, const Workspace& w) {
  static_assert(kMaxIneq % 4 == 0, "MinRatio loads whole vectors of 4 rows");
  StepLengths max_step;
  max_step.primal = 1.0;
  max_step.dual = 1.0;
  for (int k = 0; k < c.h; ++k) {
    const Iterate& pt = w.blk[k].cur;
    const Iterate& st = w.blk[k].step;
    max_step.primal = MinRatio(pt.t, st.t, c.nineq, tau, max_step.primal);
    max_step.dual = MinRatio(pt.z, st.z, c.nineq, tau, max_step.dual);
  }
  return max_step;
}

}  // namespace

bool Filter::Dominates(double theta, double phi) const {
  for (int i = 0; i < size_; ++i) {
    if (theta >= theta_[i] && phi >= phi_[i]) return true;
  }
  return false;
}

void Filter::Add(double theta, double phi) {
  int n = 0;  // drop the entries the new one dominates
  for (int i = 0; i < size_; ++i) {
    if (!(theta_[i] >= theta && phi_[i] >= phi)) {
      theta_[n] = theta_[i];
      phi_[n] = phi_[i];
      ++n;
    }
  }
  size_ = n;
  if (size_ == kCapacity) {  // full: forget the oldest entry
    for (int i = 1; i < size_; ++i) {
      theta_[i - 1] = theta_[i];
      phi_[i - 1] = phi_[i];
    }
    --size_;
  }
  theta_[size_] = theta;
  phi_[size_] = phi;
  ++size_;
}

// Line search along `direction`; when it fails, up to two retries with a larger δ, the
// last of which may take a step the filter rejects (at most max_forced_steps per solve).
// Leaves the accepted point in Block::trial.
std::optional<StepLengths> NativeCore::ComputeAcceptableTrialPoint(Direction direction,
                                                                   const PointValues& values,
                                                                   Progress& progress) {
  const NativeSettings& s = settings_;
  const double tau = std::max(s.tau_min, 1.0 - progress.mu);
  for (int attempt = 0;; ++attempt) {
    const bool force = attempt == 2 && progress.forced_steps < s.max_forced_steps;
    const std::optional<StepLengths> step =
        LineSearch(progress.mu, tau, direction.slope, values, progress, force);
    if (step) {
      if (step->forced) ++progress.forced_steps;
      return step;
    }
    if (attempt == 2) return std::nullopt;
    const std::optional<Direction> retry = ComputeFallbackDirection(direction.delta, progress.mu);
    if (!retry) return std::nullopt;
    direction = *retry;
  }
}

// Filter line search on (θ, φ) = (‖h‖₁ + ‖d − t‖₁, J − μ Σ log t) from the point with
// values `cur`, along the step in the workspace with directional derivative `slope`. With
// `force` a step the filter rejects is taken anyway at the fraction-to-boundary length
// (after a reset of the filter), the last resort before a line-search failure.
std::optional<StepLengths> NativeCore::LineSearch(double mu, double tau, double slope,
                                                  const PointValues& cur,
                                                  const Progress& progress, bool force) {
  const NativeSettings& s = settings_;
  double dbar = slope;
  if (!std::isfinite(dbar)) return std::nullopt;
  const StepLengths max_step = StepToBoundary(ctx_, tau, *ws_);
  const double theta0 = cur.infeasibility;
  const double phi0 = cur.objective - mu * cur.barrier;
  const double round = 10.0 * std::numeric_limits<double>::epsilon() * std::abs(phi0);
  // Smallest step before giving up (Ipopt's α_min with γ_α = 0.05).
  const double theta0_pow = s.filter_delta * std::pow(theta0, s.filter_s_theta);  // δ θ₀^s_θ
  double slope_pow = dbar < 0.0 ? std::pow(-dbar, s.filter_s_phi) : 0.0;        // (−∇φᵀΔ)^s_φ
  double alpha_min = s.filter_gamma_theta;
  if (dbar < 0.0) {
    alpha_min = std::min({s.filter_gamma_theta, s.filter_gamma_phi * theta0 / -dbar,
                          theta0_pow / slope_pow});
  }
  alpha_min = std::max(s.min_step, 0.05 * alpha_min);
  auto acceptable = [&](const PointValues& v, double alpha, bool& f_type) {
    const double theta = v.infeasibility, phi = v.objective - mu * v.barrier;
    f_type = false;
    if (!(theta <= progress.theta_max) || !std::isfinite(phi)) return false;
    if (filter_.Dominates(theta, phi)) return false;
    const bool switching = dbar < 0.0 && alpha * slope_pow > theta0_pow;
    if (theta0 <= progress.theta_min && switching) {
      f_type = true;
      return phi - phi0 <= s.filter_eta_phi * alpha * dbar + round;
    }
    return theta <= (1.0 - s.filter_gamma_theta) * theta0 ||
           phi - phi0 <= -s.filter_gamma_phi * theta0 + round;
  };
  auto accept = [&](const StepLengths& step, bool f_type) {
    if (!f_type) {
      filter_.Add((1.0 - s.filter_gamma_theta) * theta0, phi0 - s.filter_gamma_phi * theta0);
    }
    return step;
  };
  double alpha = max_step.primal;
  for (int bt = 0; alpha >= alpha_min; ++bt) {
    bool f_type = false;
    const std::optional<PointValues> trial = EvaluateTrialPoint(alpha);
    if (trial && acceptable(*trial, alpha, f_type)) {
      return accept(StepLengths{alpha, max_step.dual, false, *trial}, f_type);
    }
    // Second-order correction of the full step when the infeasibility grew.
    if (bt == 0 && s.second_order_correction && trial && trial->infeasibility >= theta0) {
      if (std::isfinite(SecondOrderCorrection(mu, alpha))) {
        const StepLengths soc_step = StepToBoundary(ctx_, tau, *ws_);
        bool f_soc = false;
        const std::optional<PointValues> soc = EvaluateTrialPoint(soc_step.primal);
        if (soc && acceptable(*soc, alpha, f_soc)) {
          ++report_.soc_accepted;
          return accept(StepLengths{soc_step.primal, soc_step.dual, false, *soc}, f_soc);
        }
      }
      dbar = NewtonStep(mu);  // back to the original step for the backtracking that follows
      slope_pow = dbar < 0.0 ? std::pow(-dbar, s.filter_s_phi) : 0.0;
    }
    ++report_.backtracks;
    alpha *= s.backtrack;
  }
  if (force) {
    if (const std::optional<PointValues> forced = EvaluateTrialPoint(max_step.primal)) {
      filter_.Reset();
      return StepLengths{max_step.primal, max_step.dual, true, *forced};
    }
  }
  return std::nullopt;
}

// Moves the iterate to the trial point (the last one EvaluateTrialPoint set); duals by
// α_d (z) and α_p (π), then the κ_Σ safeguard keeps z_i within [μ/(κ_Σ t_i), κ_Σ μ/t_i].
// Returns the values at the new iterate.
PointValues NativeCore::AcceptTrialPoint(const StepLengths& step, double mu) {
  const Context& c = ctx_;
  const double ks = settings_.dual_safeguard;
  for (int k = 0; k < c.h; ++k) {
    Block& bk = ws_->blk[k];
    Iterate& tr = bk.trial;
    for (int i = 0; i < c.nineq; ++i) {
      bk.inv_t(i) = 1.0 / tr.t(i);  // of the new iterate
      const double z = bk.cur.z(i) + step.dual * bk.step.z(i);
      const double centred = mu * bk.inv_t(i);
      tr.z(i) = std::clamp(z, centred / ks, ks * centred);
    }
    tr.pi = bk.cur.pi + step.primal * (bk.step.pi - bk.cur.pi);
    bk.cur = tr;
  }
  LinearizeIterate();
  return step.values;
}

}  // namespace ENDOCP_NATIVE_CORE_NS
}  // namespace native_detail
}  // namespace endocp
