// Core of the native interior-point MPC solver: its data and the NativeCore class
// (interface in solvers/native_solver.h, algorithm in docs/native_solver.md). The bodies
// live in one file per role:
//   native_eval.cpp         the problem at the iterate or at a trial point (f, A, B, d, J, θ)
//   native_kkt.cpp          scaled KKT error E_0 and barrier error E_μ
//   native_riccati.cpp      condensed Newton system, inertia correction, Riccati recursion
//   native_line_search.cpp  filter line search, second-order correction, fraction to boundary
//   native_start.cpp        objective scaling and the starting point
//   native_dual_cache.cpp   the per-plan dual cache of the warm start
//   native_solve.cpp        Solve as a list of phases, the returned plan and multipliers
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

#include <algorithm>
#include <limits>
#include <memory>
#include <optional>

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

// One point of block k in primal-dual space. Entries past M (s) and past 6 + 2M (t, z)
// are not read.
struct Iterate {
  Vec2 u;
  Vec4 x;
  ObsVec s;    // s_{j,k+1} [m²]
  IneqVec t;   // slacks of d(w) − t = 0, > 0
  IneqVec z;   // their duals, > 0
  Vec4 pi;     // costate π_{k+1} = −λ_{k+1} of x_{k+1} = f(x_k, u_k)
};

// Residuals of block k at a point.
struct Residuals {
  Vec4 defect;  // f(x_k, u_k) − x_{k+1} = −h_k
  IneqVec rd;   // d_k(w) − t_k
};

// Trigonometric values of one dynamics step f(x_k, u_k), shared by f, A, B and ∇²(πᵀf).
struct StageTrig {
  double cos_th = 0, sin_th = 0;     // cos θ_k, sin θ_k
  double tan_phi = 0, sec2_phi = 0;  // tan φ_k, 1/cos² φ_k
};

// Everything the solver keeps about block k (u_k, x_{k+1}, s_{·,k+1}).
struct Block {
  // ---- Points
  Iterate cur;    // the iterate
  Iterate trial;  // the line search's last trial point (its z, π set on acceptance)
  Iterate best;   // smallest E_0 so far, returned unless the solve converged
  Iterate step;   // Newton step (Δu, Δx, Δs, Δt, Δz); its pi is π⁺, not an increment
  // ---- Obstacle data of step k+1
  double ox[kMaxObstacles], oy[kMaxObstacles];  // Ŷ_{j,k+1} [m]
  double rr[kMaxObstacles];                     // r_{j,k+1}² [m²]
  // ---- Evaluation
  Residuals res;        // at cur
  Residuals res_trial;  // at trial; a second-order correction writes its right-hand side here
  Mat4 a;           // ∂f/∂x at (x_k, u_k)
  Mat42 b;          // ∂f/∂u at (x_k, u_k)
  double cgx[kMaxObstacles], cgy[kMaxObstacles];  // ∇_p c_j = 2 (p − Ŷ)
  StageTrig trig;        // at (x_k, u_k) of cur
  StageTrig trig_trial;  // at (x_k, u_k) of trial, kept so accepting it needs no trig
  double v_prev = 0;     // v_k of cur (x_k(3))
  // ---- Newton system
  IneqVec inv_t;    // 1 / t of cur (one division per row and iteration)
  IneqVec sigma;    // Σ = z / t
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

// Parts of the scaled KKT error E_0 at the iterate.
struct KktError {
  double stationarity = 0.0;     // ‖∇L‖∞ / s_d
  double feasibility = 0.0;      // max(‖h‖∞, ‖d − t‖∞)
  double complementarity = 0.0;  // ‖t∘z‖∞ / s_c
  double compl_scale = 1.0;      // s_c
  double tz_min = 0.0, tz_max = 0.0;  // min and max of t∘z (for E_μ at any μ)
  double Overall() const {  // E_0, the largest of the three
    return std::max(std::max(stationarity, feasibility), complementarity);
  }
};

// What one solve carries from iteration to iteration besides the iterate.
struct Progress {
  double mu = 0.0;          // barrier parameter μ
  double best_error = std::numeric_limits<double>::infinity();  // E_0 of Block::best
  double delta_last = 0.0;  // δ of the last regularised factorisation (0: none yet)
  double theta_max = 0.0;   // filter envelope: trial points with θ > θ_max are rejected
  double theta_min = 0.0;   // switching condition applies below θ_min
  int forced_steps = 0;     // filter-rejected steps taken
  int dual_slot = -1;       // dual-cache slot the warm start matched (−1: cold)
  bool rescued = false;     // the warm solve's μ has been raised to mu_rescue
};

// What InitializeIterate returns: the loop's state at the start and the values there.
struct Start {
  Progress progress;
  PointValues values;
};

// A Newton step left in Block::step: the δ of its factorisation and the directional
// derivative of the barrier objective along it (NaN when the step is not finite).
struct Direction {
  double delta = 0.0;
  double slope = 0.0;
};

// Step lengths of a trial point: α_p on (u, x, s, t) and π, α_d on z.
struct StepLengths {
  double primal = 1.0;
  double dual = 1.0;
  bool forced = false;  // taken although the filter rejected it
  PointValues values;   // at the trial point (Block::trial), once one is accepted
};

// d_k(w) of block k at `pt`.
void Inequalities(const Context& c, const Block& bk, const Iterate& pt, IneqVec& d);

// Pareto filter of (θ, φ) pairs for the line search, fixed capacity.
class Filter {
 public:
  void Reset() { size_ = 0; }
  // True when some entry (θ_j, φ_j) has θ ≥ θ_j and φ ≥ φ_j (the trial is unacceptable).
  bool Dominates(double theta, double phi) const;
  void Add(double theta, double phi);

 private:
  static constexpr int kCapacity = 64;
  double theta_[kCapacity];
  double phi_[kCapacity];
  int size_ = 0;
};

class NativeCore {
 public:
  explicit NativeCore(const NativeSettings& settings);  // validates

  const NativeSettings& settings() const { return settings_; }
  const NativeReport& report() const { return report_; }

  SolveInfo Solve(const MpcProblem& problem, const MpcParameters& params, MpcPlan& plan);

  void Multipliers(const MpcProblem& problem, int num_obstacles, FlatMultipliers& out) const;

 private:
  // Solve runs Setup, ScaleObjective and InitializeIterate, then per iteration
  // ComputeKktError, CheckConvergence, UpdateBarrierParameter, ComputeSearchDirection,
  // ComputeAcceptableTrialPoint and AcceptTrialPoint, and ends with Finish.

  // ---- native_solve.cpp
  void Setup(const MpcProblem& problem, const MpcParameters& params);
  std::optional<SolveStatus> CheckConvergence(const KktError& error,
                                              const PointValues& values, int iter,
                                              Progress& progress);
  void UpdateBarrierParameter(const KktError& error, int iter, Progress& progress);
  SolveInfo Finish(const MpcProblem& problem, const MpcParameters& params, SolveStatus status,
                   int iterations, const Progress& progress, MpcPlan& plan);
  // ---- native_start.cpp
  void ScaleObjective(const MpcPlan& plan);
  Start InitializeIterate(const MpcPlan& plan);
  // ---- native_dual_cache.cpp
  int WarmStartDuals(const MpcPlan& plan);
  void StoreDuals(const MpcPlan& plan, int slot);
  // ---- native_eval.cpp
  PointValues EvaluateIterate();
  std::optional<PointValues> EvaluateTrialPoint(double alpha);  // nullopt: not finite
  void LinearizeIterate();  // A, B, ∇c at cur from Block::trig (after accepting a trial)
  // ---- native_kkt.cpp
  KktError ComputeKktError() const;
  static double BarrierError(double mu, const KktError& error);
  // ---- native_riccati.cpp
  std::optional<Direction> ComputeSearchDirection(Progress& progress);
  std::optional<Direction> ComputeFallbackDirection(double delta, double mu);
  double NewtonStep(double mu);
  double SecondOrderCorrection(double mu, double alpha);
  bool Factor(double delta);
  std::optional<double> FactorWithRegularization(double& delta_last);
  // ---- native_line_search.cpp
  std::optional<StepLengths> ComputeAcceptableTrialPoint(Direction direction,
                                                         const PointValues& values,
                                                         Progress& progress);
  std::optional<StepLengths> LineSearch(double mu, double tau, double slope,
                                        const PointValues& cur, const Progress& progress,
                                        bool force);
  PointValues AcceptTrialPoint(const StepLengths& step, double mu);

  NativeSettings settings_;
  std::unique_ptr<Workspace> ws_;  // (kMaxHorizon blocks) sized once, reused by every solve
  Context ctx_;
  Filter filter_;
  NativeReport report_;
  bool have_solution_ = false;     // a solve has left multipliers behind
  int last_h_ = 0, last_m_ = 0;
  double last_scale_ = 1.0;
};

}  // namespace ENDOCP_NATIVE_CORE_NS
}  // namespace native_detail
}  // namespace endocp
