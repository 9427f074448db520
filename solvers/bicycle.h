// Kinematic bicycle model of the paper's appendix (eq. in "Experimental Details"):
//   x+ = x + Δ v cos θ,  y+ = y + Δ v sin θ,  θ+ = θ + Δ v tan(φ) / l,  v+ = v + Δ a.
// State (x, y, θ, v); input (φ, a). Used both by the simulator and the MPC problem, so
// the plant and the model are the same discrete map.
#pragma once

#include <cmath>

#include <Eigen/Core>

namespace endocp {

inline constexpr int kNx = 4;  // (x, y, θ, v)
inline constexpr int kNu = 2;  // (φ, a)

using State = Eigen::Matrix<double, kNx, 1>;
using Control = Eigen::Matrix<double, kNu, 1>;
using StateJacobian = Eigen::Matrix<double, kNx, kNx>;    // ∂f/∂x
using ControlJacobian = Eigen::Matrix<double, kNx, kNu>;  // ∂f/∂u

struct BicycleParams {
  double dt = 0.1;         // Δ, sampling time [s]
  double wheelbase = 1.0;  // l, vehicle length [m]
};

// One step of the discrete dynamics.
inline State BicycleStep(const BicycleParams& p, const State& x, const Control& u) {
  const double theta = x(2), v = x(3);
  State next;
  next(0) = x(0) + p.dt * v * std::cos(theta);
  next(1) = x(1) + p.dt * v * std::sin(theta);
  next(2) = theta + p.dt * v * std::tan(u(0)) / p.wheelbase;
  next(3) = v + p.dt * u(1);
  return next;
}

// Jacobians A = ∂f/∂x and B = ∂f/∂u at (x, u).
inline void BicycleJacobians(const BicycleParams& p, const State& x, const Control& u,
                             StateJacobian& a, ControlJacobian& b) {
  const double theta = x(2), v = x(3);
  const double c = std::cos(theta), s = std::sin(theta);
  const double sec = 1.0 / std::cos(u(0));
  a.setIdentity();
  a(0, 2) = -p.dt * v * s;
  a(0, 3) = p.dt * c;
  a(1, 2) = p.dt * v * c;
  a(1, 3) = p.dt * s;
  a(2, 3) = p.dt * std::tan(u(0)) / p.wheelbase;
  b.setZero();
  b(2, 0) = p.dt * v * sec * sec / p.wheelbase;
  b(3, 1) = p.dt;
}

// Second derivatives of λᵀf contracted with a multiplier λ (4). Only four entries are
// structurally non-zero: (θ,θ), (θ,v) of the state and (v,φ), (φ,φ) across state/input.
struct BicycleCurvature {
  double theta_theta = 0.0;  // ∂²(λᵀf)/∂θ²
  double theta_v = 0.0;      // ∂²(λᵀf)/∂θ∂v
  double v_phi = 0.0;        // ∂²(λᵀf)/∂v∂φ
  double phi_phi = 0.0;      // ∂²(λᵀf)/∂φ²
};

inline BicycleCurvature BicycleSecondOrder(const BicycleParams& p, const State& x,
                                           const Control& u,
                                           const Eigen::Matrix<double, kNx, 1>& lambda) {
  const double theta = x(2), v = x(3);
  const double c = std::cos(theta), s = std::sin(theta);
  const double sec = 1.0 / std::cos(u(0));
  const double tn = std::tan(u(0));
  BicycleCurvature h;
  h.theta_theta = -p.dt * v * (lambda(0) * c + lambda(1) * s);
  h.theta_v = p.dt * (-lambda(0) * s + lambda(1) * c);
  h.v_phi = lambda(2) * p.dt * sec * sec / p.wheelbase;
  h.phi_phi = lambda(2) * 2.0 * p.dt * v * sec * sec * tn / p.wheelbase;
  return h;
}

}  // namespace endocp
