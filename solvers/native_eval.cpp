// Native core: the problem evaluated at the iterate (with derivatives) or at a trial point
// of the line search (values only).

#include <cmath>
#include <cstdint>
#include <cstring>
#include <optional>

#include "solvers/native_core.h"

// Vector trigonometry where the ISA level has AVX2 and the C library is glibc (libmvec).
#if defined(__x86_64__) && defined(__AVX2__) && defined(__GLIBC__)
#define ENDOCP_NATIVE_VECTOR_TRIG 1
#else
#define ENDOCP_NATIVE_VECTOR_TRIG 0
#endif

#if ENDOCP_NATIVE_VECTOR_TRIG
#include <immintrin.h>
// glibc's libmvec, 4 doubles per call (AVX2; at most 4 ulp from the exact value).
extern "C" __m256d _ZGVdN4v_sin(__m256d);
extern "C" __m256d _ZGVdN4v_cos(__m256d);
extern "C" __m256d _ZGVdN4v_tan(__m256d);
#endif

namespace endocp {
namespace native_detail {
inline namespace ENDOCP_NATIVE_CORE_NS {
namespace {

constexpr int kTrigPad = (kMaxHorizon + 3) / 4 * 4;  // stages rounded up to whole vectors

// cos θ_k, sin θ_k, tan φ_k and 1/cos² φ_k of stages 0..h−1 into tr[k]. With
// ENDOCP_NATIVE_VECTOR_TRIG, four stages per libmvec call; else libm per stage.
void StageTrigonometry(const double* theta, const double* phi, int h, StageTrig* const* tr) {
#if ENDOCP_NATIVE_VECTOR_TRIG
  for (int k0 = 0; k0 < h; k0 += 4) {
    alignas(32) double c[4], s[4], t[4];
    const __m256d th = _mm256_loadu_pd(theta + k0), ph = _mm256_loadu_pd(phi + k0);
    _mm256_store_pd(c, _ZGVdN4v_cos(th));
    _mm256_store_pd(s, _ZGVdN4v_sin(th));
    _mm256_store_pd(t, _ZGVdN4v_tan(ph));
    for (int i = 0; i < 4 && k0 + i < h; ++i) {
      StageTrig& out = *tr[k0 + i];
      out.cos_th = c[i];
      out.sin_th = s[i];
      out.tan_phi = t[i];
      out.sec2_phi = 1.0 + t[i] * t[i];  // 1/cos²φ without a cosine
    }
  }
#else
  for (int k = 0; k < h; ++k) {
    StageTrig& out = *tr[k];
    out.cos_th = std::cos(theta[k]);
    out.sin_th = std::sin(theta[k]);
    out.tan_phi = std::tan(phi[k]);
    out.sec2_phi = 1.0 + out.tan_phi * out.tan_phi;
  }
#endif
}

// The trigonometric values of every stage of a point whose controls are pt(k).u and whose
// states are pt(k).x (x_0 = c.x0), into trig(k).
template <typename PointOf, typename TrigOf>
void PointTrigonometry(const Context& c, PointOf pt, TrigOf trig) {
  alignas(32) double theta[kTrigPad] = {}, phi[kTrigPad] = {};
  StageTrig* out[kTrigPad];
  for (int k = 0; k < c.h; ++k) {
    theta[k] = k == 0 ? c.x0(2) : pt(k - 1).x(2);
    phi[k] = pt(k).u(0);
    out[k] = &trig(k);
  }
  StageTrigonometry(theta, phi, c.h, out);
}

// x⁺ = f(x, u), with the expressions of BicycleStep and the trigonometric values of
// (x, u) in `tr`, which A, B and the curvature reuse (BicycleJacobians,
// BicycleSecondOrder without re-evaluating them).
void Step(const BicycleParams& p, const Vec4& x, const Vec2& u, Vec4& next, const StageTrig& tr) {
  const double theta = x(2), v = x(3);
  next(0) = x(0) + p.dt * v * tr.cos_th;
  next(1) = x(1) + p.dt * v * tr.sin_th;
  next(2) = theta + p.dt * v * tr.tan_phi / p.wheelbase;
  next(3) = v + p.dt * u(1);
}

// A = ∂f/∂x, B = ∂f/∂u at (x_k, u_k) from the step's trigonometric values, and
// ∇_p c_j = 2 (p − Ŷ) at x_{k+1}.
void Linearize(const Context& c, double v, Block& bk) {
  const BicycleParams& p = c.model;
  const StageTrig& tr = bk.trig;
  bk.v_prev = v;
  Mat4& a = bk.a;
  a.setIdentity();
  a(0, 2) = -p.dt * v * tr.sin_th;
  a(0, 3) = p.dt * tr.cos_th;
  a(1, 2) = p.dt * v * tr.cos_th;
  a(1, 3) = p.dt * tr.sin_th;
  a(2, 3) = p.dt * tr.tan_phi / p.wheelbase;
  Mat42& b = bk.b;
  b.setZero();
  b(2, 0) = p.dt * v * tr.sec2_phi / p.wheelbase;
  b(3, 1) = p.dt;
  for (int j = 0; j < c.m; ++j) {
    bk.cgx[j] = 2.0 * (bk.cur.x(0) - bk.ox[j]);
    bk.cgy[j] = 2.0 * (bk.cur.x(1) - bk.oy[j]);
  }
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

// x = m 2^e with m in [1, 2): returns m and adds e to `exponent`, from the bits of a
// positive normal x (frexp for anything else: zero, subnormal, infinite or NaN).
double SplitExponent(double x, int& exponent) {
  std::uint64_t bits;
  std::memcpy(&bits, &x, sizeof bits);
  const int biased = static_cast<int>((bits >> 52) & 0x7ff);
  if (biased == 0 || biased == 0x7ff || (bits >> 63) != 0) {
    int e = 0;
    const double m = std::frexp(x, &e);
    exponent += e;
    return m;
  }
  exponent += biased - 1023;
  bits = (bits & 0x000fffffffffffffULL) | 0x3ff0000000000000ULL;
  double m;
  std::memcpy(&m, &bits, sizeof m);
  return m;
}

// Σ log t_i over every row of every stage of a point with one logarithm: the running
// product is renormalised to [1, 2) after every four factors (each factor is a slack
// ≥ 1e-75 in practice, so no product of four under- or overflows) and the binary
// exponents are summed exactly.
class LogSum {
 public:
  void Add(const IneqVec& t, int n) {
    for (int i = 0; i < n; ++i) {
      prod_ *= t(i);
      if ((++count_ & 3) == 0) prod_ = SplitExponent(prod_, exponent_);
    }
  }
  double Value() const { return std::log(prod_) + exponent_ * 0.69314718055994530942; }

 private:
  double prod_ = 1.0;
  int exponent_ = 0;  // + exponent_ ln 2
  int count_ = 0;
};

// Residuals of block k at `pt` from next = f(x_k, u_k) and d = d_k(w), and the block's
// terms of the point's values (its Σ log t into `log_t`).
void AddBlock(const Context& c, int k, const Iterate& pt, const Vec4& next, const IneqVec& d,
              Residuals& r, PointValues& v, LogSum& log_t) {
  r.defect = next - pt.x;
  double infeasible = r.defect.cwiseAbs().sum();
  for (int i = 0; i < c.nineq; ++i) {
    r.rd(i) = d(i) - pt.t(i);
    infeasible += std::abs(r.rd(i));
  }
  v.objective += StageCost(c, k, pt);
  log_t.Add(pt.t, c.nineq);
  v.infeasibility += infeasible;
}

}  // namespace

void Inequalities(const Context& c, const Block& bk, const Iterate& pt, IneqVec& d) {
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
  }
}

// Residuals, A, B and ∇c at the iterate (Block::res and the evaluation members).
PointValues NativeCore::EvaluateIterate() {
  const Context& c = ctx_;
  Workspace& w = *ws_;
  PointValues v;
  LogSum log_t;
  PointTrigonometry(c, [&](int k) -> const Iterate& { return w.blk[k].cur; },
                    [&](int k) -> StageTrig& { return w.blk[k].trig; });
  for (int k = 0; k < c.h; ++k) {
    Block& bk = w.blk[k];
    const Vec4& xprev = k == 0 ? c.x0 : w.blk[k - 1].cur.x;
    Vec4 next;
    Step(c.model, xprev, bk.cur.u, next, bk.trig);
    Linearize(c, xprev(3), bk);
    IneqVec d;
    Inequalities(c, bk, bk.cur, d);
    AddBlock(c, k, bk.cur, next, d, bk.res, v, log_t);
  }
  v.barrier = log_t.Value();
  return v;
}

// The iterate just became the accepted trial point, whose residuals and trigonometric
// values EvaluateTrialPoint left: only the derivatives remain to be formed.
void NativeCore::LinearizeIterate() {
  const Context& c = ctx_;
  Workspace& w = *ws_;
  for (int k = 0; k < c.h; ++k) {
    Block& bk = w.blk[k];
    bk.res = bk.res_trial;
    bk.trig = bk.trig_trial;
    Linearize(c, k == 0 ? c.x0(3) : w.blk[k - 1].cur.x(3), bk);
  }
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
  }
  PointTrigonometry(c, [&](int k) -> const Iterate& { return w.blk[k].trial; },
                    [&](int k) -> StageTrig& { return w.blk[k].trig_trial; });
  LogSum log_t;
  for (int k = 0; k < c.h; ++k) {
    Block& bk = w.blk[k];
    const Iterate& tr = bk.trial;
    const Vec4& xprev = k == 0 ? c.x0 : w.blk[k - 1].trial.x;
    Vec4 next;
    Step(c.model, xprev, tr.u, next, bk.trig_trial);
    IneqVec d;
    Inequalities(c, bk, tr, d);
    AddBlock(c, k, tr, next, d, bk.res_trial, v, log_t);
  }
  v.barrier = log_t.Value();
  if (!std::isfinite(v.objective) || !std::isfinite(v.barrier) ||
      !std::isfinite(v.infeasibility)) {
    return std::nullopt;
  }
  return v;
}

}  // namespace ENDOCP_NATIVE_CORE_NS
}  // namespace native_detail
}  // namespace endocp
