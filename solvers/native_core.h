// Core of the native interior-point MPC solver: its data and the NativeCore class
// (interface in solvers/native_solver.h, algorithm in docs/native_solver.md). The bodies
// live in one file per role:
//   native_eval.cpp         the problem at the iterate or at a trial point (f, A, B, d, J, θ)
//   native_kkt.cpp          scaled KKT error E_0 and barrier error E_μ
//   native_riccati.cpp      condensed Newton system, inertia correction, Riccati recursion
//   native_line_search.cpp  filter line search, second-order correction, fraction to boundary
//   native_start.cpp        objective scaling and the starting point
//   native_dual_cache.cpp   the per-plan dual cache of the warm start
//   native_solve.cpp        the solve loop, the returned plan and multipliers
//
// endocp_solvers compiles these files once; the no-allocation test compiles them again
// with EIGEN_RUNTIME_NO_MALLOC (endocp_native_nomalloc, tests/CMakeLists.txt), so that
// Eigen's malloc guard sees every heap allocation Eigen could make in a solve. The inline
// namespace depends on that macro: the two copies are distinct symbols (no ODR clash),
// and a file that includes this header names the copy compiled the way it is.
//
// Problem, per block k = 0..H−1 (the flat layout of mpc_problem.h): variables
// w_k = (u_k, x_{k+1}, s_{·,k+1}), dynamics x_{k+1} = f(x_k, u_k), and 6 + 2M inequalities
// d_k(w) ≥ 0 written as d_k(w) − t_k = 0, t_k > 0 with duals z_k > 0:
//   row 0,1: φ + φ_max, φ_max − φ     row 2,3: a − a_min, a_max − a
//   row 4,5: v − v_min, v_max − v     row 6+2j: s_j      row 7+2j: c_j(p) + s_j
#pragma once

#include <cmath>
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

// Inequality values of block k at (u, x, s); also ∇_p c_j when cgx is given.
void Inequalities(const Context& c, const Block& bk, const Vec2& u, const Vec4& x,
                  const ObsVec& s, IneqVec& d, double* cgx, double* cgy);
// Stage cost of block k (the terms MpcProblem::Objective sums for step k+1).
double StageCost(const Context& c, int k, const Vec2& u, const Vec4& x, const ObsVec& s);
// Σ log t_i over the first n slacks.
double LogSum(const IneqVec& t, int n);

}  // namespace ENDOCP_NATIVE_CORE_NS
}  // namespace native_detail
}  // namespace endocp
