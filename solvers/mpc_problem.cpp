#include "solvers/mpc_problem.h"

#include <algorithm>
#include <cmath>
#include <stdexcept>
#include <string>

namespace endocp {
namespace {

constexpr double kInf = 2e19;  // beyond Ipopt's ±1e19 "no bound" threshold

void Require(bool ok, const char* field, const std::string& what) {
  if (!ok) throw std::invalid_argument(std::string("MpcSettings.") + field + ": " + what);
}

bool FiniteNonNegative(const Eigen::VectorXd& v) {
  return v.allFinite() && (v.array() >= 0.0).all();
}

// Offsets of stage k's entries in the Jacobian and Hessian value arrays.
int JacobianOffset(int k, int m) { return k * (12 + 3 * m) + 16 * std::max(k - 1, 0); }
int HessianOffset(int k) { return 7 * k + std::max(k - 1, 0); }

}  // namespace

void MpcSettings::Validate() const {
  RequireIn(horizon, kHorizonBounds, "MpcSettings.horizon");
  Require(std::isfinite(model.dt) && model.dt > 0, "model.dt", "must be > 0");
  Require(std::isfinite(model.wheelbase) && model.wheelbase > 0, "model.wheelbase", "must be > 0");
  Require(FiniteNonNegative(q_diag), "q_diag", "entries must be finite and >= 0");
  Require(FiniteNonNegative(r_diag) && (r_diag.array() > 0).all(), "r_diag",
          "entries must be finite and > 0");
  Require(FiniteNonNegative(qt_diag), "qt_diag", "entries must be finite and >= 0");
  Require(std::isfinite(speed_weight), "speed_weight", "must be finite");
  RequireIn(steer_max, kSteerMaxBounds, "MpcSettings.steer_max");
  RequireIn(accel_min, kAccelMinBounds, "MpcSettings.accel_min");
  RequireIn(accel_max, kAccelMaxBounds, "MpcSettings.accel_max");
  Require(std::isfinite(speed_min) && speed_min <= 0, "speed_min", "must be <= 0");
  RequireIn(speed_max, kSpeedMaxBounds, "MpcSettings.speed_max");
  RequireIn(safe_distance, kSafeDistanceBounds, "MpcSettings.safe_distance");
  RequireIn(slack_penalty, kSlackPenaltyBounds, "MpcSettings.slack_penalty");
}

MpcProblem::MpcProblem(const MpcSettings& settings) : settings_(settings) {
  settings_.Validate();
}

double MpcProblem::CollisionValue(const MpcParameters& p, int j, int k, double px,
                                  double py) const {
  const double dx = px - p.obstacle[j](0, k - 1);
  const double dy = py - p.obstacle[j](1, k - 1);
  const double r = Margin(p, j, k);
  return dx * dx + dy * dy - r * r;
}

double MpcProblem::Objective(const MpcParameters& p, const MpcPlan& plan) const {
  const int h = horizon();
  double j = 0.0;
  for (int k = 0; k < h; ++k) {
    const State e = plan.x.col(k) - p.goal;
    j += e.dot(settings_.q_diag.cwiseProduct(e)) + settings_.speed_weight * plan.x(3, k);
    j += plan.u.col(k).dot(settings_.r_diag.cwiseProduct(plan.u.col(k)));
    for (int o = 0; o < p.num_obstacles; ++o) j += settings_.slack_penalty * plan.slack(o, k);
  }
  const State e = plan.x.col(h - 1) - p.goal;
  j += e.dot(settings_.qt_diag.cwiseProduct(e));
  return j;
}

double MpcProblem::ConstraintViolation(const MpcParameters& p, const MpcPlan& plan) const {
  const MpcSettings& s = settings_;
  double viol = 0.0;
  State prev = p.x0;
  for (int k = 0; k < horizon(); ++k) {
    const Control u = plan.u.col(k);
    const State xk = plan.x.col(k);
    viol = std::max(viol, (xk - BicycleStep(s.model, prev, u)).cwiseAbs().maxCoeff());
    viol = std::max({viol, std::abs(u(0)) - s.steer_max, s.accel_min - u(1), u(1) - s.accel_max,
                     s.speed_min - xk(3), xk(3) - s.speed_max});
    for (int o = 0; o < p.num_obstacles; ++o) {
      const double sl = plan.slack(o, k);
      viol = std::max({viol, -sl, -(CollisionValue(p, o, k + 1, xk(0), xk(1)) + sl)});
    }
    prev = xk;
  }
  return viol;
}

double MpcProblem::MaxMarginShortfall(const MpcParameters& p, const MpcPlan& plan) const {
  double worst = 0.0;
  for (int k = 0; k < horizon(); ++k) {
    for (int o = 0; o < p.num_obstacles; ++o) {
      const double dx = plan.x(0, k) - p.obstacle[o](0, k);
      const double dy = plan.x(1, k) - p.obstacle[o](1, k);
      const double d = std::sqrt(dx * dx + dy * dy);  // no overflow at these distances
      worst = std::max(worst, Margin(p, o, k + 1) - d);
    }
  }
  return worst;
}

bool MpcProblem::ParametersFinite(const MpcParameters& p) const {
  if (p.num_obstacles < 0 || p.num_obstacles > kMaxObstacles) return false;
  if (!p.x0.allFinite() || !p.goal.allFinite()) return false;
  const int h = horizon();
  for (int j = 0; j < p.num_obstacles; ++j) {
    if (!p.obstacle[j].leftCols(h).allFinite()) return false;
    if (!p.tightening[j].leftCols(h).allFinite()) return false;
  }
  return true;
}

bool MpcProblem::PlanFinite(const MpcPlan& plan, int m) const {
  const int h = horizon();
  return plan.u.leftCols(h).allFinite() && plan.x.leftCols(h).allFinite() &&
         plan.slack.topLeftCorner(m, h).allFinite();
}

void MpcProblem::FeasibleSlacks(const MpcParameters& p, MpcPlan& plan) const {
  for (int k = 0; k < horizon(); ++k) {
    for (int o = 0; o < kMaxObstacles; ++o) {
      plan.slack(o, k) =
          o < p.num_obstacles
              ? std::max(0.0, -CollisionValue(p, o, k + 1, plan.x(0, k), plan.x(1, k)))
              : 0.0;
    }
  }
}

namespace {
// Rolls the controls out from x0, clamping each input to its bounds and the acceleration
// so that the speed stays inside [speed_min, speed_max]; the result is dynamics-feasible.
void RollOut(const MpcSettings& s, const State& x0, int h, MpcPlan& plan) {
  State x = x0;
  for (int k = 0; k < h; ++k) {
    Control u = plan.u.col(k);
    if (!u.allFinite()) u.setZero();
    u(0) = std::clamp(u(0), -s.steer_max, s.steer_max);
    const double a_lo = std::max(s.accel_min, (s.speed_min - x(3)) / s.model.dt);
    const double a_hi = std::min(s.accel_max, (s.speed_max - x(3)) / s.model.dt);
    u(1) = a_lo <= a_hi ? std::clamp(u(1), a_lo, a_hi) : a_lo;
    plan.u.col(k) = u;
    x = BicycleStep(s.model, x, u);
    plan.x.col(k) = x;
  }
}
}  // namespace

void MpcProblem::InitialGuess(const MpcParameters& p, MpcPlan& plan) const {
  plan.u.setZero();
  RollOut(settings_, p.x0, horizon(), plan);
  FeasibleSlacks(p, plan);
  plan.valid = true;
}

void MpcProblem::ShiftPlan(const MpcParameters& p, MpcPlan& plan) const {
  if (!plan.valid) {
    InitialGuess(p, plan);
    return;
  }
  const int h = horizon();
  for (int k = 0; k + 1 < h; ++k) plan.u.col(k) = plan.u.col(k + 1);
  RollOut(settings_, p.x0, h, plan);
  FeasibleSlacks(p, plan);
}

// ---------------------------------------------------------------- flat NLP view

int MpcProblem::NumJacobianNonzeros(int m) const {
  const int h = horizon();
  return h * (12 + 3 * m) + 16 * (h - 1);
}

int MpcProblem::NumHessianNonzeros() const { return 7 * horizon() + (horizon() - 1); }

void MpcProblem::PackPlan(const MpcPlan& plan, int m, double* z) const {
  const int b = BlockSize(m);
  for (int k = 0; k < horizon(); ++k) {
    double* zk = z + k * b;
    zk[0] = plan.u(0, k);
    zk[1] = plan.u(1, k);
    for (int i = 0; i < kNx; ++i) zk[2 + i] = plan.x(i, k);
    for (int o = 0; o < m; ++o) zk[6 + o] = plan.slack(o, k);
  }
}

void MpcProblem::UnpackPlan(const double* z, int m, MpcPlan& plan) const {
  const int b = BlockSize(m);
  for (int k = 0; k < horizon(); ++k) {
    const double* zk = z + k * b;
    plan.u(0, k) = zk[0];
    plan.u(1, k) = zk[1];
    for (int i = 0; i < kNx; ++i) plan.x(i, k) = zk[2 + i];
    for (int o = 0; o < kMaxObstacles; ++o) plan.slack(o, k) = o < m ? zk[6 + o] : 0.0;
  }
  plan.valid = true;
}

void MpcProblem::VariableBounds(int m, double* lower, double* upper) const {
  const MpcSettings& s = settings_;
  const int b = BlockSize(m);
  for (int k = 0; k < horizon(); ++k) {
    double* lo = lower + k * b;
    double* hi = upper + k * b;
    lo[0] = -s.steer_max;
    hi[0] = s.steer_max;
    lo[1] = s.accel_min;
    hi[1] = s.accel_max;
    for (int i = 0; i < 3; ++i) {
      lo[2 + i] = -kInf;
      hi[2 + i] = kInf;
    }
    lo[5] = s.speed_min;
    hi[5] = s.speed_max;
    for (int o = 0; o < m; ++o) {
      lo[6 + o] = 0.0;
      hi[6 + o] = kInf;
    }
  }
}

void MpcProblem::ConstraintBounds(int m, double* lower, double* upper) const {
  const int c = kNx + m;
  for (int k = 0; k < horizon(); ++k) {
    for (int i = 0; i < kNx; ++i) lower[k * c + i] = upper[k * c + i] = 0.0;
    for (int o = 0; o < m; ++o) {
      lower[k * c + kNx + o] = 0.0;
      upper[k * c + kNx + o] = kInf;
    }
  }
}

double MpcProblem::FlatObjective(const MpcParameters& p, const double* z) const {
  MpcPlan plan;
  UnpackPlan(z, p.num_obstacles, plan);
  return Objective(p, plan);
}

void MpcProblem::FlatGradient(const MpcParameters& p, const double* z, double* grad) const {
  const MpcSettings& s = settings_;
  const int m = p.num_obstacles, b = BlockSize(m), h = horizon();
  for (int k = 0; k < h; ++k) {
    const double* zk = z + k * b;
    double* gk = grad + k * b;
    gk[0] = 2.0 * s.r_diag(0) * zk[0];
    gk[1] = 2.0 * s.r_diag(1) * zk[1];
    for (int i = 0; i < kNx; ++i) {
      const double e = zk[2 + i] - p.goal(i);
      double w = s.q_diag(i);
      if (k == h - 1) w += s.qt_diag(i);
      gk[2 + i] = 2.0 * w * e;
    }
    gk[5] += s.speed_weight;
    for (int o = 0; o < m; ++o) gk[6 + o] = s.slack_penalty;
  }
}

void MpcProblem::FlatConstraints(const MpcParameters& p, const double* z, double* g) const {
  const int m = p.num_obstacles, b = BlockSize(m), c = kNx + m;
  State prev = p.x0;
  for (int k = 0; k < horizon(); ++k) {
    const double* zk = z + k * b;
    const Control u(zk[0], zk[1]);
    const State x(zk[2], zk[3], zk[4], zk[5]);
    const State r = x - BicycleStep(settings_.model, prev, u);
    for (int i = 0; i < kNx; ++i) g[k * c + i] = r(i);
    for (int o = 0; o < m; ++o) {
      g[k * c + kNx + o] = CollisionValue(p, o, k + 1, x(0), x(1)) + zk[6 + o];
    }
    prev = x;
  }
}

void MpcProblem::JacobianStructure(int m, int* rows, int* cols) const {
  const int b = BlockSize(m), c = kNx + m;
  int n = 0;
  auto put = [&](int r, int col) {
    rows[n] = r;
    cols[n] = col;
    ++n;
  };
  for (int k = 0; k < horizon(); ++k) {
    const int row0 = k * c, col0 = k * b;
    for (int i = 0; i < kNx; ++i) put(row0 + i, col0 + 2 + i);  // ∂/∂x_{k+1} = I
    for (int i = 0; i < kNx; ++i)
      for (int l = 0; l < kNu; ++l) put(row0 + i, col0 + l);    // −B_k
    if (k > 0) {
      const int prev0 = (k - 1) * b + 2;
      for (int i = 0; i < kNx; ++i)
        for (int l = 0; l < kNx; ++l) put(row0 + i, prev0 + l);  // −A_k
    }
    for (int o = 0; o < m; ++o) {
      put(row0 + kNx + o, col0 + 2);      // ∂c/∂x
      put(row0 + kNx + o, col0 + 3);      // ∂c/∂y
      put(row0 + kNx + o, col0 + 6 + o);  // ∂c/∂s
    }
  }
}

void MpcProblem::JacobianValues(const MpcParameters& p, const double* z, double* values) const {
  const int m = p.num_obstacles, b = BlockSize(m);
  StateJacobian a;
  ControlJacobian bj;
  State prev = p.x0;
  for (int k = 0; k < horizon(); ++k) {
    const double* zk = z + k * b;
    const Control u(zk[0], zk[1]);
    BicycleJacobians(settings_.model, prev, u, a, bj);
    double* v = values + JacobianOffset(k, m);
    for (int i = 0; i < kNx; ++i) *v++ = 1.0;
    for (int i = 0; i < kNx; ++i)
      for (int l = 0; l < kNu; ++l) *v++ = -bj(i, l);
    if (k > 0) {
      for (int i = 0; i < kNx; ++i)
        for (int l = 0; l < kNx; ++l) *v++ = -a(i, l);
    }
    for (int o = 0; o < m; ++o) {
      *v++ = 2.0 * (zk[2] - p.obstacle[o](0, k));
      *v++ = 2.0 * (zk[3] - p.obstacle[o](1, k));
      *v++ = 1.0;
    }
    prev = State(zk[2], zk[3], zk[4], zk[5]);
  }
}

void MpcProblem::HessianStructure(int m, int* rows, int* cols) const {
  const int b = BlockSize(m);
  int n = 0;
  auto put = [&](int r, int col) {
    rows[n] = r;
    cols[n] = col;
    ++n;
  };
  for (int k = 0; k < horizon(); ++k) {
    const int c0 = k * b;
    put(c0 + 0, c0 + 0);                                   // φφ
    put(c0 + 1, c0 + 1);                                   // aa
    for (int i = 0; i < kNx; ++i) put(c0 + 2 + i, c0 + 2 + i);  // x diag
    put(c0 + 5, c0 + 4);                                   // (v, θ) of x_{k+1}
    if (k > 0) put(c0 + 0, (k - 1) * b + 5);               // (φ_k, v_k)
  }
}

void MpcProblem::HessianValues(const MpcParameters& p, const double* z, double sigma,
                               const double* lambda, double* values) const {
  const MpcSettings& s = settings_;
  const int m = p.num_obstacles, b = BlockSize(m), c = kNx + m, h = horizon();
  for (int k = 0; k < h; ++k) {
    double* v = values + HessianOffset(k);
    v[0] = sigma * 2.0 * s.r_diag(0);
    v[1] = sigma * 2.0 * s.r_diag(1);
    for (int i = 0; i < kNx; ++i) {
      double w = s.q_diag(i);
      if (k == h - 1) w += s.qt_diag(i);
      v[2 + i] = sigma * 2.0 * w;
    }
    v[6] = 0.0;
    if (k > 0) v[7] = 0.0;
    for (int o = 0; o < m; ++o) {
      const double mu = lambda[k * c + kNx + o];
      v[2] += 2.0 * mu;
      v[3] += 2.0 * mu;
    }
  }
  // Dynamics rows g_k = x_{k+1} − f(x_k, u_k) contribute −λ_kᵀ∇²f.
  State prev = p.x0;
  for (int k = 0; k < h; ++k) {
    const double* zk = z + k * b;
    const Control u(zk[0], zk[1]);
    const Eigen::Map<const Eigen::Vector4d> lam(lambda + k * c);
    const BicycleCurvature cu = BicycleSecondOrder(s.model, prev, u, lam);
    values[HessianOffset(k) + 0] -= cu.phi_phi;
    if (k > 0) {
      double* vp = values + HessianOffset(k - 1);
      vp[4] -= cu.theta_theta;                 // θθ of x_k
      vp[6] -= cu.theta_v;                     // (v, θ) of x_k
      values[HessianOffset(k) + 7] -= cu.v_phi;  // (φ_k, v_k)
    }
    prev = State(zk[2], zk[3], zk[4], zk[5]);
  }
}

}  // namespace endocp
