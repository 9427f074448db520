// Header-only core of the native interior-point MPC solver (interface in
// solvers/native_solver.h, algorithm in docs/native_solver.md).
//
// Everything here is inline so that a translation unit compiled with
// EIGEN_RUNTIME_NO_MALLOC (tests/solvers/test_native_solver.cpp) compiles the whole solve
// itself, and Eigen's malloc guard then sees every heap allocation Eigen could make in it.
// The inline namespace depends on that macro, so the guarded copy and the copy compiled
// into endocp_solvers are distinct symbols (no ODR clash between the two).
//
// Problem, per block k = 0..H−1 (the flat layout of mpc_problem.h): variables
// w_k = (u_k, x_{k+1}, s_{·,k+1}), dynamics x_{k+1} = f(x_k, u_k), and 6 + 2M inequalities
// d_k(w) ≥ 0 written as d_k(w) − t_k = 0, t_k > 0 with duals z_k > 0:
//   row 0,1: φ + φ_max, φ_max − φ     row 2,3: a − a_min, a_max − a
//   row 4,5: v − v_min, v_max − v     row 6+2j: s_j      row 7+2j: c_j(p) + s_j
#pragma once

#include <algorithm>
#include <chrono>
#include <cmath>
#include <limits>
#include <memory>

#include <Eigen/Core>

#include "solvers/bicycle.h"
#include "solvers/mpc_problem.h"
#include "solvers/mpc_solver.h"
#include "solvers/native_solver.h"

#ifdef EIGEN_RUNTIME_NO_MALLOC
#define ENDOCP_NATIVE_CORE_NS core_nomalloc
#else
#define ENDOCP_NATIVE_CORE_NS core
#endif

namespace endocp {
namespace native_detail {
inline namespace ENDOCP_NATIVE_CORE_NS {

inline constexpr int kMaxIneq = 6 + 2 * kMaxObstacles;  // inequality rows per block
inline constexpr int kSteerLo = 0, kSteerHi = 1, kAccelLo = 2, kAccelHi = 3;
inline constexpr int kSpeedLo = 4, kSpeedHi = 5;
inline constexpr int SlackRow(int j) { return 6 + 2 * j; }
inline constexpr int CollisionRow(int j) { return 7 + 2 * j; }
inline constexpr int kDualSlots = kMaxObstacles + 1;  // per-plan dual caches (one per agent)
inline constexpr double kScaleMax = 100.0;            // s_max of the scaled KKT error

using Vec2 = Eigen::Matrix<double, 2, 1>;
using Vec4 = Eigen::Matrix<double, 4, 1>;
using Mat2 = Eigen::Matrix<double, 2, 2>;
using Mat4 = Eigen::Matrix<double, 4, 4>;
using Mat42 = Eigen::Matrix<double, 4, 2>;
using Mat24 = Eigen::Matrix<double, 2, 4>;
using IneqVec = Eigen::Matrix<double, kMaxIneq, 1>;
using ObsVec = Eigen::Matrix<double, kMaxObstacles, 1>;

// Everything the solver keeps about block k (u_k, x_{k+1}, s_{·,k+1}).
struct Block {
  // ---- Iterate
  Vec2 u;
  Vec4 x;
  ObsVec s;    // s_{j,k+1} [m²]
  IneqVec t;   // slacks of d(w) − t = 0, > 0
  IneqVec z;   // their duals, > 0
  Vec4 pi;     // costate π_{k+1} = −λ_{k+1} of x_{k+1} = f(x_k, u_k)
  // ---- Obstacle data of step k+1
  double ox[kMaxObstacles], oy[kMaxObstacles];  // Ŷ_{j,k+1} [m]
  double rr[kMaxObstacles];                     // r_{j,k+1}² [m²]
  // ---- Evaluation at the iterate
  Mat4 a;           // ∂f/∂x at (x_k, u_k)
  Mat42 b;          // ∂f/∂u at (x_k, u_k)
  Vec4 defect;      // f(x_k, u_k) − x_{k+1} = −h_k
  IneqVec d;        // d_k(w)
  double cgx[kMaxObstacles], cgy[kMaxObstacles];  // ∇_p c_j = 2 (p − Ŷ)
  double cos_th = 0, sin_th = 0, tan_phi = 0, sec2_phi = 0, v_prev = 0;  // at (x_k, u_k)
  // ---- Newton system (right-hand side built from rd and bvec)
  IneqVec rd;       // constraint residual d − t used in the right-hand side
  Vec4 bvec;        // dynamics residual −h used in the right-hand side
  IneqVec sigma;    // Σ = z / t
  IneqVec zeta;     // μ/t − Σ rd
  Mat2 huu;         // ∇²_{u_k} of the condensed Lagrangian
  Mat4 hxx;         // ∇²_{x_{k+1}}
  Mat24 hux;        // ∇²_{u_k x_k} (zero for k = 0)
  Vec2 gu;          // condensed gradient on u_k
  Vec4 gx;          // condensed gradient on x_{k+1}
  ObsVec hss, gs;   // slack pivot σ_s + δ + σ̃_c and slack gradient, for Δs recovery
  ObsVec sc_reg;    // σ̃_c = σ_c + δ of the collision rows (slack t_c regularised)
  // ---- Riccati
  Mat2 quu_inv;     // (R̂ + BᵀPB)⁻¹
  Mat24 qux;        // Ŝ + BᵀPA
  Mat24 kfb;        // feedback K = −Quu⁻¹ Qux
  Vec2 kff;         // feedforward k = −Quu⁻¹ qu
  Mat4 P;           // cost-to-go Hessian at x_{k+1}
  Vec4 p;           // cost-to-go gradient at x_{k+1}
  // ---- Step
  Vec2 du;
  Vec4 dx;
  ObsVec ds;
  IneqVec dt, dz;
  Vec4 pi_new;      // π_{k+1} of the Newton step (full, not an increment)
  // ---- Trial point of the line search
  Vec2 u_tr;
  Vec4 x_tr;
  ObsVec s_tr;
  IneqVec t_tr;
  Vec4 defect_tr;
  IneqVec rd_tr;
  // ---- Best iterate so far (returned when the iteration cap hits)
  Vec2 u_best;
  Vec4 x_best;
  ObsVec s_best;
  IneqVec z_best;
  Vec4 pi_best;
};

// Duals of one returned plan, shifted one step as ShiftPlan shifts the primal. Keyed by
// the controls the next warm start will hold (u_1..u_{H−1} of the returned plan), so an
// instance used for several agents in turn finds each agent's own duals.
struct DualSlot {
  bool used = false;
  int horizon = 0, obstacles = 0;
  long stamp = 0;                                   // recency for replacement
  Vec4 goal;                                        // x_g of the solve (same agent)
  Vec4 next_x0;                                     // x_1 of the returned plan
  double scale = 1.0;                               // σ_f the duals were computed with
  Eigen::Matrix<double, kNu, kMaxHorizon> key;      // (nu, H): expected warm u_0..u_{H−2}
  Eigen::Matrix<double, kMaxIneq, kMaxHorizon> z;   // (6+2M, H) shifted z
  Eigen::Matrix<double, kNx, kMaxHorizon> pi;       // (nx, H) shifted π
};

struct Workspace {
  Block blk[kMaxHorizon];
  DualSlot slot[kDualSlots];
  long clock = 0;
};

// Problem data of one solve, copied once so the hot loops read plain members.
struct Context {
  int h = 0, m = 0, nineq = 6;
  BicycleParams model;
  Vec4 x0, goal;
  Vec4 q2, qt2;      // 2Q and 2(Q + Q_T) (diagonals)
  Vec2 r2;           // 2R (diagonal)
  double wv = 0, rho = 0;
  double scale = 1.0;  // σ_f: the solver minimises σ_f J (Ipopt's gradient-based scaling)
  double steer_max = 0, accel_min = 0, accel_max = 0, speed_min = 0, speed_max = 0;
};

// Sums accumulated over the blocks at one point.
struct PointValues {
  double objective = 0.0;   // J
  double barrier = 0.0;     // Σ log t
  double infeasibility = 0.0;  // ‖h‖₁ + ‖d − t‖₁
};

// x⁺ = f(x, u), with the expressions of BicycleStep.
inline void Step(const BicycleParams& p, const Vec4& x, const Vec2& u, Vec4& next) {
  const double theta = x(2), v = x(3);
  next(0) = x(0) + p.dt * v * std::cos(theta);
  next(1) = x(1) + p.dt * v * std::sin(theta);
  next(2) = theta + p.dt * v * std::tan(u(0)) / p.wheelbase;
  next(3) = v + p.dt * u(1);
}

// f, A = ∂f/∂x, B = ∂f/∂u in one pass; keeps the trigonometric values in `bk` for the
// curvature (BicycleSecondOrder without re-evaluating them).
inline void StepJacobians(const BicycleParams& p, const Vec4& x, const Vec2& u, Vec4& next,
                          Mat4& a, Mat42& b, Block& bk) {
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
  a.setIdentity();
  a(0, 2) = -p.dt * v * s;
  a(0, 3) = p.dt * c;
  a(1, 2) = p.dt * v * c;
  a(1, 3) = p.dt * s;
  a(2, 3) = p.dt * tn / p.wheelbase;
  b.setZero();
  b(2, 0) = p.dt * v * sec2 / p.wheelbase;
  b(3, 1) = p.dt;
}

// Pareto filter of (θ, φ) pairs for the line search, fixed capacity.
class Filter {
 public:
  void Reset() { size_ = 0; }
  // True when some entry (θ_j, φ_j) has θ ≥ θ_j and φ ≥ φ_j (the trial is not acceptable).
  bool Dominates(double theta, double phi) const {
    for (int i = 0; i < size_; ++i) {
      if (theta >= theta_[i] && phi >= phi_[i]) return true;
    }
    return false;
  }
  void Add(double theta, double phi) {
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

 private:
  static constexpr int kCapacity = 64;
  double theta_[kCapacity];
  double phi_[kCapacity];
  int size_ = 0;
};

enum class LineSearchResult { kAccepted, kForced, kRejected };

class NativeCore {
 public:
  explicit NativeCore(const NativeSettings& settings)
      : settings_(settings), ws_(std::make_unique<Workspace>()) {
    settings_.Validate();
  }

  const NativeSettings& settings() const { return settings_; }
  const NativeReport& report() const { return report_; }

  SolveInfo Solve(const MpcProblem& problem, const MpcParameters& params, MpcPlan& plan);

  void Multipliers(const MpcProblem& problem, int num_obstacles, FlatMultipliers& out) const;

 private:
  // ---- Phases of one iteration
  void Setup(const MpcProblem& problem, const MpcParameters& params);
  bool InitializeDuals(const MpcPlan& plan);
  void InitializePrimal(const MpcPlan& plan, double push);
  void ScaleObjective(const MpcPlan& plan);
  void CentreSlackPairs(Block& bk, double mu);
  void InitializeCostates();
  void Evaluate(PointValues& values);
  double KktError();
  double BarrierError(double mu) const;
  void BuildHessian();
  void BuildGradient(double mu);
  bool Factor(double delta);
  void SolveVector();
  double Recover(double mu);
  void StepToBoundary(double tau, double& alpha_p, double& alpha_d) const;
  bool Trial(double alpha, PointValues& values);
  void Accept(double alpha_p, double alpha_d, double mu);
  bool FactorWithRegularization(double& delta);
  void ResetRightHandSide();
  LineSearchResult LineSearch(double mu, double tau, double theta_max,
                              double theta_min, const PointValues& cur, PointValues& trial,
                              bool force);
  void SaveBest();
  void Output(bool use_best, MpcPlan& plan);
  void StoreDuals(const MpcPlan& plan);

  NativeSettings settings_;
  std::unique_ptr<Workspace> ws_;  // (kMaxHorizon blocks) sized once, reused by every solve
  Context ctx_;
  Filter filter_;
  NativeReport report_;
  double delta_last_ = 0.0;        // δ of the previous successful factorisation
  double scaled_stat_feas_ = 0.0;  // max(‖∇L‖∞/s_d, feasibility) of the last KktError
  double compl_scale_ = 1.0;       // s_c of the last KktError
  int last_slot_ = -1;             // dual slot matched by this solve's warm start
  bool have_solution_ = false;     // a solve has left multipliers behind
  int last_h_ = 0, last_m_ = 0;
  double last_scale_ = 1.0;
};

// ------------------------------------------------------------------ implementation

inline bool PlanUsable(const MpcProblem& problem, const MpcPlan& plan, int m) {
  return plan.valid && problem.PlanFinite(plan, m);
}

inline void NativeCore::Setup(const MpcProblem& problem, const MpcParameters& params) {
  const MpcSettings& s = problem.settings();
  Context& c = ctx_;
  c.h = std::clamp(problem.horizon(), 1, kMaxHorizon);  // validated by MpcSettings
  c.m = params.num_obstacles;
  c.nineq = 6 + 2 * c.m;
  c.model = s.model;
  c.x0 = params.x0;
  c.goal = params.goal;
  c.q2 = 2.0 * s.q_diag;
  c.qt2 = 2.0 * (s.q_diag + s.qt_diag);
  c.r2 = 2.0 * s.r_diag;
  c.wv = s.speed_weight;
  c.rho = s.slack_penalty;
  c.steer_max = s.steer_max;
  c.accel_min = s.accel_min;
  c.accel_max = s.accel_max;
  c.speed_min = s.speed_min;
  c.speed_max = s.speed_max;
  const int h = c.h, m = c.m;
  for (int k = 0; k < h; ++k) {
    Block& bk = ws_->blk[k];
    for (int j = 0; j < m; ++j) {
      bk.ox[j] = params.obstacle[j](0, k);
      bk.oy[j] = params.obstacle[j](1, k);
      const double r = problem.Margin(params, j, k + 1);
      bk.rr[j] = r * r;
    }
  }
}

// Inequality values of block k at (u, x, s); also ∇_p c_j when cgx is given.
inline void Inequalities(const Context& c, const Block& bk, const Vec2& u, const Vec4& x,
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
inline double StageCost(const Context& c, int k, const Vec2& u, const Vec4& x, const ObsVec& s) {
  const Vec4 e = x - c.goal;
  const Vec4& w = k == c.h - 1 ? c.qt2 : c.q2;
  double j = 0.5 * e.dot(w.cwiseProduct(e)) + c.wv * x(3) + 0.5 * u.dot(c.r2.cwiseProduct(u));
  for (int o = 0; o < c.m; ++o) j += c.rho * s(o);
  return j;
}

inline double LogSum(const IneqVec& t, int n) {
  // Products of four slacks (each ≥ 1e-300^(1/4) in practice) keep the log count low
  // without risking underflow.
  double sum = 0.0;
  int i = 0;
  for (; i + 4 <= n; i += 4) sum += std::log((t(i) * t(i + 1)) * (t(i + 2) * t(i + 3)));
  for (; i < n; ++i) sum += std::log(t(i));
  return sum;
}

// Ipopt's default objective scaling: σ_f = min(1, g_max / ‖∇J(w₀)‖∞) with g_max = 100,
// so the barrier parameter and tolerances mean the same as in the reference backend.
inline void NativeCore::ScaleObjective(const MpcPlan& plan) {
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

inline void NativeCore::InitializePrimal(const MpcPlan& plan, double push) {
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

// Looks up duals stored for this plan; returns true and fills z, π (shifted) on a hit.
inline bool NativeCore::InitializeDuals(const MpcPlan& plan) {
  const Context& c = ctx_;
  last_slot_ = -1;
  if (!settings_.warm_start_duals) return false;
  long best_stamp = -1;
  for (int i = 0; i < kDualSlots; ++i) {
    const DualSlot& sl = ws_->slot[i];
    if (!sl.used || sl.horizon != c.h || sl.obstacles != c.m) continue;
    if (sl.goal != c.goal) continue;
    if ((sl.next_x0 - c.x0).cwiseAbs().maxCoeff() > settings_.warm_state_tolerance) continue;
    double diff = 0.0;
    for (int k = 0; k + 1 < c.h; ++k) {
      diff = std::max(diff, (plan.u.col(k) - sl.key.col(k)).cwiseAbs().maxCoeff());
    }
    if (diff <= settings_.warm_key_tolerance && sl.stamp > best_stamp) {
      best_stamp = sl.stamp;
      last_slot_ = i;
    }
  }
  if (last_slot_ < 0) return false;
  const DualSlot& sl = ws_->slot[last_slot_];
  const double rescale = c.scale / sl.scale;
  for (int k = 0; k < c.h; ++k) {
    Block& bk = ws_->blk[k];
    bk.z.head(c.nineq) = rescale * sl.z.col(k).head(c.nineq);
    bk.pi = rescale * sl.pi.col(k);
  }
  return true;
}

// For each obstacle, picks s on the central path of min ρ s − μ log s − μ log(c + s):
// μ/s + μ/(c + s) = ρ, so the slack's stationarity ρ − z_s − z_c = 0 holds from the start
// with z_s = μ/s, z_c = μ/(c + s) (c ≥ 0 gives s ≈ μ/ρ, c < 0 gives s ≈ −c + μ/ρ).
inline void NativeCore::CentreSlackPairs(Block& bk, double mu) {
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
inline void NativeCore::InitializeCostates() {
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

inline void NativeCore::Evaluate(PointValues& v) {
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

// Scaled KKT error E_0 at the iterate (after Evaluate), Ipopt's definition:
//   E_0 = max(‖∇L‖∞ / s_d, max(‖h‖∞, ‖d − t‖∞), ‖t∘z‖∞ / s_c),
//   s_d = max(s_max, (‖π‖₁ + ‖z‖₁)/(n_eq + n_ineq)) / s_max, s_c = max(s_max, ‖z‖₁/n_ineq) / s_max.
inline double NativeCore::KktError() {
  const Context& c = ctx_;
  Workspace& w = *ws_;
  double stat = 0.0, feas = 0.0, comp0 = 0.0, sum_pi = 0.0, sum_z = 0.0;
  for (int k = 0; k < c.h; ++k) {
    const Block& bk = w.blk[k];
    const Vec4& wq = k == c.h - 1 ? c.qt2 : c.q2;
    const IneqVec& z = bk.z;
    // ∂L/∂u_k = 2R u + Bᵀπ_{k+1} − Σ z ∇_u d
    Vec2 ru = c.r2.cwiseProduct(bk.u) + bk.b.transpose() * bk.pi;
    ru(0) -= z(kSteerLo) - z(kSteerHi);
    ru(1) -= z(kAccelLo) - z(kAccelHi);
    // ∂L/∂x_{k+1} = ∇J − π_{k+1} + A_{k+1}ᵀ π_{k+2} − Σ z ∇_x d
    Vec4 rx = wq.cwiseProduct(bk.x - c.goal) - bk.pi;
    rx(3) += c.wv - (z(kSpeedLo) - z(kSpeedHi));
    if (k + 1 < c.h) rx.noalias() += w.blk[k + 1].a.transpose() * w.blk[k + 1].pi;
    double rs = 0.0;
    for (int j = 0; j < c.m; ++j) {
      const double zc = z(CollisionRow(j));
      rx(0) -= zc * bk.cgx[j];
      rx(1) -= zc * bk.cgy[j];
      rs = std::max(rs, std::abs(c.rho - z(SlackRow(j)) - zc));
    }
    stat = std::max({stat, ru.cwiseAbs().maxCoeff(), rx.cwiseAbs().maxCoeff(), rs});
    feas = std::max({feas, bk.defect.cwiseAbs().maxCoeff(),
                     bk.rd.head(c.nineq).cwiseAbs().maxCoeff()});
    for (int i = 0; i < c.nineq; ++i) comp0 = std::max(comp0, std::abs(bk.t(i) * bk.z(i)));
    sum_pi += bk.pi.cwiseAbs().sum();
    sum_z += bk.z.head(c.nineq).cwiseAbs().sum();
  }
  const double n_ineq = static_cast<double>(c.h * c.nineq);
  const double s_d = std::max(kScaleMax, (sum_pi + sum_z) / (n_ineq + kNx * c.h)) / kScaleMax;
  const double s_c = std::max(kScaleMax, sum_z / n_ineq) / kScaleMax;
  report_.stationarity = stat / s_d;
  report_.feasibility = feas;
  report_.complementarity = comp0 / s_c;
  scaled_stat_feas_ = std::max(stat / s_d, feas);
  compl_scale_ = s_c;
  return std::max(scaled_stat_feas_, comp0 / s_c);
}

// Barrier error E_μ: E_0 with ‖t∘z − μ‖∞ in place of ‖t∘z‖∞ (after KktError).
inline double NativeCore::BarrierError(double mu) const {
  const Context& c = ctx_;
  double comp = 0.0;
  for (int k = 0; k < c.h; ++k) {
    const Block& bk = ws_->blk[k];
    for (int i = 0; i < c.nineq; ++i) comp = std::max(comp, std::abs(bk.t(i) * bk.z(i) - mu));
  }
  return std::max(scaled_stat_feas_, comp / compl_scale_);
}

// Hessian of the Lagrangian condensed over t, z and the slacks s (independent of μ).
inline void NativeCore::BuildHessian() {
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
inline void NativeCore::BuildGradient(double mu) {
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
// Eliminates the slacks s_j of block k from the (p, s) Hessian with W + δI: the slack
// pivot is σ_s + δ + σ̃_c, σ̃_c = σ_c + δ (δ also on Ipopt's slack of the collision row),
// and the position block gains ω g gᵀ, ω = σ̃_c (σ_s + δ) / (σ_s + δ + σ̃_c).
inline void CondenseSlacks(const Context& c, double delta, Block& bk, Mat4& hxx) {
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

inline bool NativeCore::Factor(double delta) {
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
inline void NativeCore::SolveVector() {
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
inline double NativeCore::Recover(double mu) {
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

inline void NativeCore::StepToBoundary(double tau, double& alpha_p, double& alpha_d) const {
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

// Evaluates the trial point w + αΔ (the step in du, dx, ds, dt). False if not finite.
inline bool NativeCore::Trial(double alpha, PointValues& v) {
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

// Moves the iterate to the trial point; duals by α_d (z) and α_p (π), then the κ_Σ
// safeguard keeps z_i within [μ/(κ_Σ t_i), κ_Σ μ/t_i].
inline void NativeCore::Accept(double alpha_p, double alpha_d, double mu) {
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

// Ipopt's inertia correction, with "inertia correct" ⇔ every Riccati pivot Quu ≻ 0.
inline bool NativeCore::FactorWithRegularization(double& delta) {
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

inline void NativeCore::ResetRightHandSide() {
  const Context& c = ctx_;
  for (int k = 0; k < c.h; ++k) {
    Block& bk = ws_->blk[k];
    bk.rd.head(c.nineq) = bk.d.head(c.nineq) - bk.t.head(c.nineq);
    bk.bvec = bk.defect;
  }
}

// Filter line search of Wächter & Biegler (2006) on (θ, φ) = (‖h‖₁ + ‖d − t‖₁,
// J − μ Σ log t), with one second-order correction. With `force` a step the filter
// rejects is taken anyway at the fraction-to-boundary length (after a reset of the
// filter), the last resort before a line-search failure.
inline LineSearchResult NativeCore::LineSearch(double mu, double tau, double theta_max,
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

inline void NativeCore::SaveBest() {
  const Context& c = ctx_;
  for (int k = 0; k < c.h; ++k) {
    Block& bk = ws_->blk[k];
    bk.u_best = bk.u;
    bk.x_best = bk.x;
    bk.s_best.head(c.m) = bk.s.head(c.m);
    bk.z_best.head(c.nineq) = bk.z.head(c.nineq);
    bk.pi_best = bk.pi;
  }
}

inline void NativeCore::Output(bool use_best, MpcPlan& plan) {
  const Context& c = ctx_;
  if (!use_best) SaveBest();  // the final point becomes "best": multipliers read it
  for (int k = 0; k < c.h; ++k) {
    const Block& bk = ws_->blk[k];
    plan.u.col(k) = bk.u_best;
    plan.x.col(k) = bk.x_best;
    for (int j = 0; j < kMaxObstacles; ++j) plan.slack(j, k) = j < c.m ? bk.s_best(j) : 0.0;
  }
  plan.valid = true;
}

inline void NativeCore::StoreDuals(const MpcPlan& plan) {
  const Context& c = ctx_;
  Workspace& w = *ws_;
  int target = last_slot_;
  if (target < 0) {
    long oldest = std::numeric_limits<long>::max();
    for (int i = 0; i < kDualSlots; ++i) {
      if (!w.slot[i].used) {
        target = i;
        break;
      }
      if (w.slot[i].stamp < oldest) {
        oldest = w.slot[i].stamp;
        target = i;
      }
    }
  }
  DualSlot& sl = w.slot[target];
  sl.used = true;
  sl.horizon = c.h;
  sl.obstacles = c.m;
  sl.stamp = ++w.clock;
  sl.goal = c.goal;
  sl.next_x0 = plan.x.col(0);
  sl.scale = c.scale;
  for (int k = 0; k < c.h; ++k) {
    const int src = std::min(k + 1, c.h - 1);
    const Block& bs = w.blk[src];
    Vec2 u = plan.u.col(src);
    u(0) = std::clamp(u(0), -c.steer_max, c.steer_max);
    u(1) = std::clamp(u(1), c.accel_min, c.accel_max);
    sl.key.col(k) = u;
    sl.z.col(k).head(c.nineq) = bs.z_best.head(c.nineq);
    sl.pi.col(k) = bs.pi_best;
  }
}

inline SolveInfo NativeCore::Solve(const MpcProblem& problem, const MpcParameters& params,
                                   MpcPlan& plan) {
  const auto start_time = std::chrono::steady_clock::now();
  const NativeSettings& s = settings_;
  SolveInfo info;
  report_ = NativeReport{};
  if (!problem.ParametersFinite(params)) {
    info.status = SolveStatus::kInvalidInput;
    info.solve_time_s =
        std::chrono::duration<double>(std::chrono::steady_clock::now() - start_time).count();
    return info;
  }
  Setup(problem, params);
  delta_last_ = 0.0;  // nothing carries over between solves except the keyed duals
  const Context& c = ctx_;
  Workspace& w = *ws_;
  if (!PlanUsable(problem, plan, c.m)) problem.InitialGuess(params, plan);
  ScaleObjective(plan);

  // ---- Starting point
  const bool warm = InitializeDuals(plan);
  report_.warm_duals = warm;
  double mu = warm ? s.mu_init_warm : s.mu_init;
  InitializePrimal(plan, warm ? s.bound_push_warm : s.bound_push);
  for (int k = 0; k < c.h; ++k) {
    Block& bk = w.blk[k];
    for (int i = 0; i < c.nineq; ++i) {
      const double centred = mu / bk.t(i);
      bk.z(i) = warm ? std::max(bk.z(i), 1e-2 * centred) : centred;
    }
    if (!warm) {
      bk.pi.setZero();
      CentreSlackPairs(bk, mu);
    }
  }
  bool need_costates = !warm && s.adjoint_init;

  const double mu_min = s.tolerance / 10.0;
  double best_error = std::numeric_limits<double>::infinity();
  SolveStatus status = SolveStatus::kMaxIterations;
  PointValues cur, trial;
  int iter = 0;
  int forced_steps = 0;
  double theta_max = 0.0, theta_min = 0.0;
  for (;; ++iter) {
    Evaluate(cur);
    if (need_costates) {
      InitializeCostates();
      need_costates = false;
    }
    if (iter == 0) {
      theta_max = s.filter_theta_max_factor * std::max(1.0, cur.infeasibility);
      theta_min = s.filter_theta_min_factor * std::max(1.0, cur.infeasibility);
      filter_.Reset();
    }
    const double e0 = KktError();
    if (!std::isfinite(e0) || !std::isfinite(cur.objective)) {
      status = SolveStatus::kNumericalFailure;
      break;
    }
    if (e0 < best_error) {
      best_error = e0;
      SaveBest();
    }
    if (e0 <= s.tolerance) {
      status = SolveStatus::kConverged;
      break;
    }
    if (iter >= s.max_iterations) {
      status = SolveStatus::kMaxIterations;
      break;
    }
    // Monotone barrier update (possibly several decreases at once); each new barrier
    // problem starts with an empty filter.
    while (mu > mu_min && BarrierError(mu) <= s.barrier_tolerance_factor * mu) {
      mu = std::max(mu_min, std::min(s.mu_linear_decrease * mu,
                                     std::pow(mu, s.mu_superlinear_power)));
      filter_.Reset();
    }
    const double tau = std::max(s.tau_min, 1.0 - mu);

    // ---- Newton step: condense, factor (regularising if needed), solve.
    BuildHessian();
    ResetRightHandSide();
    double delta = 0.0;
    LineSearchResult ls = LineSearchResult::kRejected;
    for (int attempt = 0; attempt < 3 && ls == LineSearchResult::kRejected; ++attempt) {
      if (attempt == 0) {
        if (!FactorWithRegularization(delta)) break;
        BuildGradient(mu);
      } else {
        // The line search failed: retry with a larger δ (a shorter, more gradient-like
        // step); on the last attempt a filter-rejected step is taken anyway.
        delta = std::max(10.0 * delta, 100.0 * s.reg_first);
        while (delta <= s.reg_max && !Factor(delta)) delta *= s.reg_growth;
        if (delta > s.reg_max) break;
        report_.max_regularization = std::max(report_.max_regularization, delta);
        ResetRightHandSide();
        BuildGradient(mu);
      }
      SolveVector();
      const bool force = attempt == 2 && forced_steps < s.max_forced_steps;
      ls = LineSearch(mu, tau, theta_max, theta_min, cur, trial, force);
      if (ls == LineSearchResult::kForced) ++forced_steps;
    }
    if (ls == LineSearchResult::kRejected) {
      status = best_error <= s.acceptable_tolerance ? SolveStatus::kAcceptable
                                                    : SolveStatus::kNumericalFailure;
      break;
    }
  }
  report_.mu = mu;

  const bool use_best = status != SolveStatus::kConverged;
  if (use_best && !std::isfinite(best_error)) {
    // Nothing finite was ever evaluated: fall back to the (finite) starting plan.
    info.status = SolveStatus::kNumericalFailure;
  } else {
    Output(use_best, plan);
    info.status = status;
    have_solution_ = true;
    last_h_ = c.h;
    last_m_ = c.m;
    last_scale_ = c.scale;
    if (IsUsable(status) && s.warm_start_duals) StoreDuals(plan);
  }
  info.iterations = iter;
  info.objective = problem.Objective(params, plan);
  info.constraint_violation = problem.ConstraintViolation(params, plan);
  info.solve_time_s =
      std::chrono::duration<double>(std::chrono::steady_clock::now() - start_time).count();
  return info;
}

inline void NativeCore::Multipliers(const MpcProblem& problem, int num_obstacles,
                                    FlatMultipliers& out) const {
  const int m = num_obstacles, h = problem.horizon();
  const int nb = problem.BlockSize(m), nc = kNx + m;
  std::fill(std::begin(out.constraint), std::end(out.constraint), 0.0);
  std::fill(std::begin(out.lower), std::end(out.lower), 0.0);
  std::fill(std::begin(out.upper), std::end(out.upper), 0.0);
  if (!have_solution_ || h != last_h_ || m != last_m_) return;
  const double inv = 1.0 / last_scale_;
  for (int k = 0; k < h; ++k) {
    const Block& bk = ws_->blk[k];
    const Vec4 pi_best = inv * bk.pi_best;
    const IneqVec z_best = inv * bk.z_best;
    for (int i = 0; i < kNx; ++i) out.constraint[k * nc + i] = -pi_best(i);
    for (int j = 0; j < m; ++j) out.constraint[k * nc + kNx + j] = -z_best(CollisionRow(j));
    double* lo = out.lower + k * nb;
    double* up = out.upper + k * nb;
    lo[0] = z_best(kSteerLo);
    up[0] = z_best(kSteerHi);
    lo[1] = z_best(kAccelLo);
    up[1] = z_best(kAccelHi);
    lo[5] = z_best(kSpeedLo);
    up[5] = z_best(kSpeedHi);
    for (int j = 0; j < m; ++j) lo[6 + j] = z_best(SlackRow(j));
  }
}

}  // namespace ENDOCP_NATIVE_CORE_NS
}  // namespace native_detail
}  // namespace endocp
