// The MPC problem of eq. (open_loop), defined once and independent of any solver.
//
//   min  Σ_{k=1..H} [(x_k−g)ᵀQ(x_k−g) + w_v v_k] + Σ_{k=0..H−1} u_kᵀRu_k
//        + (x_H−g)ᵀQ_T(x_H−g) + ρ Σ_{j,k} s_{j,k}
//   s.t. x_{k+1} = f(x_k, u_k),  x_0 = x(t)
//        ‖p_k − Ŷ_{j,k}‖² − (d_safe + q_{j,k})² + s_{j,k} ≥ 0,  s_{j,k} ≥ 0
//        u_k ∈ U,  v_k ∈ [v_min, v_max]
//
// The collision constraints are softened with an exact L1 penalty on the slacks s, so
// every instance is feasible (an obstacle predicted inside the margin costs ρ per unit
// of squared-distance shortfall instead of making the problem infeasible).
//
// Besides per-stage functions, the problem exposes a flat NLP view (vector z, sparse
// Jacobian/Hessian triplets) for general-purpose NLP backends. Flat layout, stage-major:
//   z = [u_0, x_1, s_{·,1},  u_1, x_2, s_{·,2},  …,  u_{H−1}, x_H, s_{·,H}]
// with block size 6 + M for M obstacles; constraints per stage are
//   [x_{k+1} − f(x_k, u_k) (4),  c_{·,k+1} (M)].
#pragma once

#include <cmath>

#include <Eigen/Core>

#include "common/bounds.h"
#include "solvers/bicycle.h"

namespace endocp {

inline constexpr int kMaxHorizon = 30;    // compile-time maximum of H
inline constexpr int kMaxObstacles = 7;   // compile-time maximum of other agents M

struct MpcSettings {
  int horizon = 10;                                    // H, steps
  BicycleParams model;                                 // Δ [s], l [m]
  Eigen::Vector4d q_diag{1.0, 1.0, 0.001, 0.1};         // Q, stage state weight
  Eigen::Vector2d r_diag{0.001, 0.01};                 // R, stage input weight
  Eigen::Vector4d qt_diag{5.0, 5.0, 0.01, 5.5};        // Q_T, terminal weight on x_H
  double speed_weight = 0.01;                          // w_v, linear cost on v [1/(m/s)]
  double steer_max = 0.6;                              // |φ| ≤ steer_max [rad] (≈34°)
  double accel_min = -3.0;                             // a ≥ accel_min [m/s²]
  double accel_max = 2.0;                              // a ≤ accel_max [m/s²]
  double speed_min = 0.0;                              // v ≥ speed_min [m/s] (no reversing)
  double speed_max = 2.5;                              // v ≤ speed_max [m/s]
  double safe_distance = 1.0;                          // d_safe, centre distance [m]
  double slack_penalty = 1000.0;                       // ρ, cost per m² of slack

  // Ranges of the fields above that the command line sets (Validate checks them).
  static constexpr Bounds kHorizonBounds = Bounds::Closed(1, kMaxHorizon);
  static constexpr Bounds kSteerMaxBounds = Bounds::Open(0, M_PI / 2);  // tan φ is finite
  static constexpr Bounds kAccelMinBounds = Bounds::Below(0);
  static constexpr Bounds kAccelMaxBounds = Bounds::Above(0);
  static constexpr Bounds kSpeedMaxBounds = Bounds::Above(0);
  static constexpr Bounds kSafeDistanceBounds = Bounds::AtLeast(0);
  static constexpr Bounds kSlackPenaltyBounds = Bounds::Above(0);

  // Throws std::invalid_argument (InvalidSetting for a field out of range) naming the
  // first bad field.
  void Validate() const;
};

// Obstacle predictions and radii for one solve.
using PositionTrack = Eigen::Matrix<double, 2, kMaxHorizon>;  // (2, H): Ŷ_{j,1..H}
using RadiusTrack = Eigen::Matrix<double, 1, kMaxHorizon>;    // (1, H): q_{j,1..H}

struct MpcParameters {
  State x0 = State::Zero();    // x(t), current state
  State goal = State::Zero();  // x_g = (x, y, θ_g, 0)
  int num_obstacles = 0;       // M ≤ kMaxObstacles
  PositionTrack obstacle[kMaxObstacles];   // predicted positions of obstacle j
  RadiusTrack tightening[kMaxObstacles];   // q_{j,k} ≥ 0 added to d_safe [m]
};

// A primal plan; also the warm start a backend starts from.
struct MpcPlan {
  Eigen::Matrix<double, kNu, kMaxHorizon> u;               // (nu, H): u_0..u_{H−1}
  Eigen::Matrix<double, kNx, kMaxHorizon> x;               // (nx, H): x_1..x_H
  Eigen::Matrix<double, kMaxObstacles, kMaxHorizon> slack;  // (M, H): s_{j,1..H} [m²]
  bool valid = false;  // false until a solve or an initial guess filled it
};

class MpcProblem {
 public:
  explicit MpcProblem(const MpcSettings& settings);  // validates

  const MpcSettings& settings() const { return settings_; }
  int horizon() const { return settings_.horizon; }

  // ---- Per-stage pieces (for structured solvers) ----
  // Margin r_{j,k} = d_safe + q_{j,k} of obstacle j at step k (1-based k).
  double Margin(const MpcParameters& p, int j, int k) const {
    return settings_.safe_distance + p.tightening[j](k - 1);
  }
  // c_{j,k}(p) = ‖p − Ŷ_{j,k}‖² − r², without slack.
  double CollisionValue(const MpcParameters& p, int j, int k, double px, double py) const;

  // ---- Whole-plan evaluation ----
  double Objective(const MpcParameters& p, const MpcPlan& plan) const;
  // Largest violation over dynamics (∞-norm), input/speed bounds, slack ≥ 0, and the
  // softened collision constraints.
  double ConstraintViolation(const MpcParameters& p, const MpcPlan& plan) const;
  // Largest distance shortfall max(0, r − ‖p_k − Ŷ_{j,k}‖) of the plan [m].
  double MaxMarginShortfall(const MpcParameters& p, const MpcPlan& plan) const;

  // True when every number a solve reads from `p` is finite and M is in range: x0, the
  // goal, and the first H columns of the tracks and tightenings of active obstacles.
  bool ParametersFinite(const MpcParameters& p) const;
  // True when the part of `plan` an H-step, M-obstacle solve uses is finite.
  bool PlanFinite(const MpcPlan& plan, int m) const;

  // Cold start: zero controls, states rolled out from x0, slacks made feasible.
  void InitialGuess(const MpcParameters& p, MpcPlan& plan) const;
  // Warm start for the next step: drop u_0, repeat the last control, re-roll the states
  // from the new x0 and make the slacks feasible for the new predictions.
  void ShiftPlan(const MpcParameters& p, MpcPlan& plan) const;
  // Sets slacks to the smallest feasible value for the plan's positions.
  void FeasibleSlacks(const MpcParameters& p, MpcPlan& plan) const;

  // ---- Flat NLP view ----
  int BlockSize(int m) const { return kNx + kNu + m; }
  int NumVariables(int m) const { return horizon() * BlockSize(m); }
  int NumConstraints(int m) const { return horizon() * (kNx + m); }
  int NumJacobianNonzeros(int m) const;
  int NumHessianNonzeros() const;

  void PackPlan(const MpcPlan& plan, int m, double* z) const;
  void UnpackPlan(const double* z, int m, MpcPlan& plan) const;

  void VariableBounds(int m, double* lower, double* upper) const;
  void ConstraintBounds(int m, double* lower, double* upper) const;

  double FlatObjective(const MpcParameters& p, const double* z) const;
  void FlatGradient(const MpcParameters& p, const double* z, double* grad) const;
  void FlatConstraints(const MpcParameters& p, const double* z, double* g) const;
  // Triplet structure (0-based) and values of ∂g/∂z.
  void JacobianStructure(int m, int* rows, int* cols) const;
  void JacobianValues(const MpcParameters& p, const double* z, double* values) const;
  // Lower-triangular triplets of ∇²[σ J + Σ λ_i g_i].
  void HessianStructure(int m, int* rows, int* cols) const;
  void HessianValues(const MpcParameters& p, const double* z, double sigma,
                     const double* lambda, double* values) const;

 private:
  MpcSettings settings_;
};

}  // namespace endocp
