// Derivative and consistency tests of the solver-independent MPC problem (no backend).
// Every analytic derivative of the flat NLP view is checked against central finite
// differences of the next-lower derivative on random instances, so a wrong entry, a
// missing structural non-zero or a misplaced triplet all show up as a mismatch.

#include <algorithm>
#include <cmath>
#include <random>
#include <set>
#include <utility>
#include <vector>

#include <Eigen/Dense>
#include <gtest/gtest.h>

#include "solvers/bicycle.h"
#include "solvers/mpc_problem.h"

namespace endocp {
namespace {

using Eigen::MatrixXd;
using Eigen::VectorXd;

constexpr double kStep = 1e-6;     // FD step; ≈ ε^(1/3) for central differences
constexpr double kRelTol = 1e-5;   // relative (to max(1, |entry|)) FD tolerance

// One random instance: parameters plus a random point z and multipliers.
struct Instance {
  MpcParameters params;
  VectorXd z;
  VectorXd lambda;
  double sigma = 1.0;
};

// Random parameters with M obstacles. Obstacles are put near the rolled-out positions
// so that some are inside the margin (active soft constraints).
MpcParameters RandomParameters(std::mt19937& rng, const MpcProblem& problem, int m) {
  std::uniform_real_distribution<double> pos(-3.0, 3.0), ang(-M_PI, M_PI), speed(0.0, 2.5),
      near(-1.0, 1.0), tight(0.0, 0.5);
  MpcParameters p;
  p.x0 << pos(rng), pos(rng), ang(rng), speed(rng);
  p.goal << pos(rng), pos(rng), ang(rng), 0.0;
  p.num_obstacles = m;
  for (int j = 0; j < m; ++j) {
    const Eigen::Vector2d centre(p.x0(0) + near(rng), p.x0(1) + near(rng));
    const Eigen::Vector2d vel(near(rng), near(rng));
    for (int k = 0; k < kMaxHorizon; ++k) {
      p.obstacle[j].col(k) = centre + (k + 1) * problem.settings().model.dt * vel;
      p.tightening[j](k) = tight(rng);
    }
  }
  return p;
}

Instance RandomInstance(std::mt19937& rng, const MpcProblem& problem, int m) {
  Instance in;
  in.params = RandomParameters(rng, problem, m);
  const int n = problem.NumVariables(m), b = problem.BlockSize(m);
  std::uniform_real_distribution<double> unit(-1.0, 1.0);
  in.z.resize(n);
  for (int k = 0; k < problem.horizon(); ++k) {
    double* zk = in.z.data() + k * b;
    zk[0] = 0.9 * problem.settings().steer_max * unit(rng);  // keeps tan(φ) tame
    zk[1] = 2.0 * unit(rng);
    zk[2] = in.params.x0(0) + 2.0 * unit(rng);
    zk[3] = in.params.x0(1) + 2.0 * unit(rng);
    zk[4] = M_PI * unit(rng);
    zk[5] = 1.25 + 1.25 * unit(rng);
    for (int o = 0; o < m; ++o) zk[6 + o] = 1.0 + unit(rng);
  }
  in.lambda.resize(problem.NumConstraints(m));
  for (int i = 0; i < in.lambda.size(); ++i) in.lambda(i) = 5.0 * unit(rng);
  in.sigma = 1.0 + unit(rng);
  return in;
}

// Largest |a − b| / max(1, |a|) over all entries.
double MaxRelError(const MatrixXd& a, const MatrixXd& b) {
  return ((a - b).array().abs() / a.array().abs().max(1.0)).maxCoeff();
}

MatrixXd DenseJacobian(const MpcProblem& problem, const MpcParameters& p, const VectorXd& z) {
  const int m = p.num_obstacles, nnz = problem.NumJacobianNonzeros(m);
  std::vector<int> rows(nnz), cols(nnz);
  std::vector<double> values(nnz);
  problem.JacobianStructure(m, rows.data(), cols.data());
  problem.JacobianValues(p, z.data(), values.data());
  MatrixXd jac = MatrixXd::Zero(problem.NumConstraints(m), problem.NumVariables(m));
  for (int i = 0; i < nnz; ++i) jac(rows[i], cols[i]) += values[i];
  return jac;
}

VectorXd Gradient(const MpcProblem& problem, const MpcParameters& p, const VectorXd& z) {
  VectorXd g(z.size());
  problem.FlatGradient(p, z.data(), g.data());
  return g;
}

VectorXd Constraints(const MpcProblem& problem, const MpcParameters& p, const VectorXd& z) {
  VectorXd g(problem.NumConstraints(p.num_obstacles));
  problem.FlatConstraints(p, z.data(), g.data());
  return g;
}

// ∇_z [σ J + λᵀ g] from the analytic first derivatives.
VectorXd LagrangianGradient(const MpcProblem& problem, const Instance& in, const VectorXd& z) {
  return in.sigma * Gradient(problem, in.params, z) +
         DenseJacobian(problem, in.params, z).transpose() * in.lambda;
}

class MpcProblemDerivatives : public ::testing::TestWithParam<int> {};

TEST_P(MpcProblemDerivatives, MatchFiniteDifferences) {
  const int m = GetParam();
  MpcSettings settings;
  settings.horizon = 6;
  const MpcProblem problem(settings);
  std::mt19937 rng(1234 + m);
  for (int trial = 0; trial < 5; ++trial) {
    SCOPED_TRACE(::testing::Message() << "M=" << m << " trial=" << trial);
    const Instance in = RandomInstance(rng, problem, m);
    const MpcParameters& p = in.params;
    const int n = problem.NumVariables(m);

    // Gradient of the objective.
    const VectorXd grad = Gradient(problem, p, in.z);
    VectorXd fd_grad(n);
    for (int i = 0; i < n; ++i) {
      VectorXd zp = in.z, zm = in.z;
      zp(i) += kStep;
      zm(i) -= kStep;
      fd_grad(i) =
          (problem.FlatObjective(p, zp.data()) - problem.FlatObjective(p, zm.data())) /
          (2.0 * kStep);
    }
    EXPECT_LT(MaxRelError(grad, fd_grad), kRelTol);

    // Constraint Jacobian.
    const MatrixXd jac = DenseJacobian(problem, p, in.z);
    MatrixXd fd_jac(problem.NumConstraints(m), n);
    for (int i = 0; i < n; ++i) {
      VectorXd zp = in.z, zm = in.z;
      zp(i) += kStep;
      zm(i) -= kStep;
      fd_jac.col(i) = (Constraints(problem, p, zp) - Constraints(problem, p, zm)) / (2.0 * kStep);
    }
    EXPECT_LT(MaxRelError(jac, fd_jac), kRelTol);

    // Lagrangian Hessian: scatter the lower triangle, mirror it, compare with FD of the
    // analytic Lagrangian gradient.
    const int nnz_h = problem.NumHessianNonzeros();
    std::vector<int> rows(nnz_h), cols(nnz_h);
    std::vector<double> values(nnz_h);
    problem.HessianStructure(m, rows.data(), cols.data());
    problem.HessianValues(p, in.z.data(), in.sigma, in.lambda.data(), values.data());
    MatrixXd hess = MatrixXd::Zero(n, n);
    for (int i = 0; i < nnz_h; ++i) {
      hess(rows[i], cols[i]) += values[i];
      if (rows[i] != cols[i]) hess(cols[i], rows[i]) += values[i];
    }
    MatrixXd fd_hess(n, n);
    for (int i = 0; i < n; ++i) {
      VectorXd zp = in.z, zm = in.z;
      zp(i) += kStep;
      zm(i) -= kStep;
      fd_hess.col(i) =
          (LagrangianGradient(problem, in, zp) - LagrangianGradient(problem, in, zm)) /
          (2.0 * kStep);
    }
    EXPECT_LT(MaxRelError(hess, fd_hess), kRelTol);
  }
}

INSTANTIATE_TEST_SUITE_P(Obstacles, MpcProblemDerivatives, ::testing::Values(0, 1, 2));

// Structures: in range, no duplicate (row, col), Hessian lower-triangular, and exactly
// NumJacobianNonzeros / NumHessianNonzeros entries written.
TEST(MpcProblemStructure, TripletsAreWellFormed) {
  constexpr int kSentinel = -7;
  for (int h : {1, 2, 10}) {
    MpcSettings settings;
    settings.horizon = h;
    const MpcProblem problem(settings);
    for (int m = 0; m <= kMaxObstacles; ++m) {
      SCOPED_TRACE(::testing::Message() << "H=" << h << " M=" << m);
      const int n = problem.NumVariables(m), nc = problem.NumConstraints(m);

      const int nnz_j = problem.NumJacobianNonzeros(m);
      std::vector<int> rows(nnz_j + 8, kSentinel), cols(nnz_j + 8, kSentinel);
      problem.JacobianStructure(m, rows.data(), cols.data());
      std::set<std::pair<int, int>> seen;
      for (int i = 0; i < nnz_j; ++i) {
        ASSERT_GE(rows[i], 0);
        ASSERT_LT(rows[i], nc);
        ASSERT_GE(cols[i], 0);
        ASSERT_LT(cols[i], n);
        EXPECT_TRUE(seen.insert({rows[i], cols[i]}).second)
            << "duplicate Jacobian entry (" << rows[i] << ", " << cols[i] << ")";
      }
      for (int i = nnz_j; i < nnz_j + 8; ++i) {
        EXPECT_EQ(rows[i], kSentinel) << "JacobianStructure wrote past its count";
      }

      const int nnz_h = problem.NumHessianNonzeros();
      std::vector<int> hrows(nnz_h + 8, kSentinel), hcols(nnz_h + 8, kSentinel);
      problem.HessianStructure(m, hrows.data(), hcols.data());
      seen.clear();
      for (int i = 0; i < nnz_h; ++i) {
        ASSERT_GE(hcols[i], 0);
        ASSERT_LT(hrows[i], n);
        EXPECT_GE(hrows[i], hcols[i]) << "Hessian entry above the diagonal";
        EXPECT_TRUE(seen.insert({hrows[i], hcols[i]}).second)
            << "duplicate Hessian entry (" << hrows[i] << ", " << hcols[i] << ")";
      }
      for (int i = nnz_h; i < nnz_h + 8; ++i) {
        EXPECT_EQ(hrows[i], kSentinel) << "HessianStructure wrote past its count";
      }
    }
  }
}

// Values write exactly as many entries as the structures declare.
TEST(MpcProblemStructure, ValueArraysMatchCounts) {
  constexpr double kSentinel = -12345.0;
  MpcSettings settings;
  settings.horizon = 4;
  const MpcProblem problem(settings);
  std::mt19937 rng(7);
  for (int m = 0; m <= 3; ++m) {
    const Instance in = RandomInstance(rng, problem, m);
    const int nnz_j = problem.NumJacobianNonzeros(m), nnz_h = problem.NumHessianNonzeros();
    std::vector<double> jv(nnz_j + 8, kSentinel), hv(nnz_h + 8, kSentinel);
    problem.JacobianValues(in.params, in.z.data(), jv.data());
    problem.HessianValues(in.params, in.z.data(), in.sigma, in.lambda.data(), hv.data());
    for (int i = nnz_j; i < nnz_j + 8; ++i) EXPECT_EQ(jv[i], kSentinel);
    for (int i = nnz_h; i < nnz_h + 8; ++i) EXPECT_EQ(hv[i], kSentinel);
  }
}

TEST(Bicycle, StepMatchesHandComputation) {
  const BicycleParams p;  // Δ = 0.1, l = 1
  const State x(1.0, 2.0, 0.3, 1.5);
  const Control u(0.2, 0.5);
  const State next = BicycleStep(p, x, u);
  EXPECT_NEAR(next(0), 1.0 + 0.1 * 1.5 * std::cos(0.3), 1e-15);
  EXPECT_NEAR(next(1), 2.0 + 0.1 * 1.5 * std::sin(0.3), 1e-15);
  EXPECT_NEAR(next(2), 0.3 + 0.1 * 1.5 * std::tan(0.2) / 1.0, 1e-15);
  EXPECT_NEAR(next(3), 1.5 + 0.1 * 0.5, 1e-15);
  // The same numbers written out, so a wrong trig function would not slip through.
  EXPECT_NEAR(next(0), 1.1433004734, 1e-9);
  EXPECT_NEAR(next(1), 2.0443280310, 1e-9);
  EXPECT_NEAR(next(2), 0.3304065053, 1e-9);
  EXPECT_NEAR(next(3), 1.55, 1e-12);

  BicycleParams q;
  q.dt = 0.2;
  q.wheelbase = 2.5;
  const State n2 = BicycleStep(q, x, u);
  EXPECT_NEAR(n2(2), 0.3 + 0.2 * 1.5 * std::tan(0.2) / 2.5, 1e-15);
  EXPECT_NEAR(n2(3), 1.5 + 0.2 * 0.5, 1e-15);
}

TEST(Bicycle, JacobiansAndCurvatureMatchFiniteDifferences) {
  BicycleParams p;
  p.dt = 0.15;
  p.wheelbase = 1.3;
  std::mt19937 rng(99);
  std::uniform_real_distribution<double> unit(-1.0, 1.0);
  for (int trial = 0; trial < 10; ++trial) {
    const State x(3 * unit(rng), 3 * unit(rng), M_PI * unit(rng), 1.25 + 1.25 * unit(rng));
    const Control u(0.5 * unit(rng), 2 * unit(rng));
    const Eigen::Vector4d lam(unit(rng), unit(rng), unit(rng), unit(rng));
    StateJacobian a;
    ControlJacobian b;
    BicycleJacobians(p, x, u, a, b);
    for (int i = 0; i < kNx; ++i) {
      State xp = x, xm = x;
      xp(i) += kStep;
      xm(i) -= kStep;
      const State fd = (BicycleStep(p, xp, u) - BicycleStep(p, xm, u)) / (2 * kStep);
      EXPECT_LT(MaxRelError(a.col(i), fd), kRelTol) << "A column " << i;
    }
    for (int i = 0; i < kNu; ++i) {
      Control up = u, um = u;
      up(i) += kStep;
      um(i) -= kStep;
      const State fd = (BicycleStep(p, x, up) - BicycleStep(p, x, um)) / (2 * kStep);
      EXPECT_LT(MaxRelError(b.col(i), fd), kRelTol) << "B column " << i;
    }

    // λᵀ∇²f over w = (x, u) by FD of λᵀ[A B]; only the four reported entries may be
    // non-zero.
    auto lam_grad = [&](const State& xs, const Control& us) {
      StateJacobian aa;
      ControlJacobian bb;
      BicycleJacobians(p, xs, us, aa, bb);
      Eigen::Matrix<double, 6, 1> g;
      g << aa.transpose() * lam, bb.transpose() * lam;
      return g;
    };
    Eigen::Matrix<double, 6, 6> fd;
    for (int i = 0; i < 6; ++i) {
      State xp = x, xm = x;
      Control up = u, um = u;
      if (i < 4) {
        xp(i) += kStep;
        xm(i) -= kStep;
      } else {
        up(i - 4) += kStep;
        um(i - 4) -= kStep;
      }
      fd.col(i) = (lam_grad(xp, up) - lam_grad(xm, um)) / (2 * kStep);
    }
    const BicycleCurvature c = BicycleSecondOrder(p, x, u, lam);
    Eigen::Matrix<double, 6, 6> an = Eigen::Matrix<double, 6, 6>::Zero();
    an(2, 2) = c.theta_theta;
    an(2, 3) = an(3, 2) = c.theta_v;
    an(3, 4) = an(4, 3) = c.v_phi;
    an(4, 4) = c.phi_phi;
    EXPECT_LT(MaxRelError(an, fd), kRelTol);
  }
}

// Cold and warm starts must be dynamics-feasible and inside the bounds, whatever the
// previous plan held (including out-of-bound controls).
TEST(MpcProblemStarts, InitialGuessAndShiftPlanAreFeasible) {
  for (int h : {1, 5, 10, kMaxHorizon}) {
    MpcSettings settings;
    settings.horizon = h;
    const MpcProblem problem(settings);
    std::mt19937 rng(500 + h);
    std::uniform_real_distribution<double> unit(-1.0, 1.0);
    for (int trial = 0; trial < 20; ++trial) {
      SCOPED_TRACE(::testing::Message() << "H=" << h << " trial=" << trial);
      MpcParameters p = RandomParameters(rng, problem, trial % 3);
      if (trial == 0) p.x0(3) = settings.speed_max;  // at the speed limits
      if (trial == 1) p.x0(3) = settings.speed_min;
      MpcPlan plan;
      problem.InitialGuess(p, plan);
      EXPECT_TRUE(plan.valid);
      EXPECT_LE(problem.ConstraintViolation(p, plan), 1e-12);

      // Scramble the controls (as a previous solve might leave them, or worse), then
      // shift to a new state.
      for (int k = 0; k < h; ++k) plan.u.col(k) << 2.0 * unit(rng), 6.0 * unit(rng);
      p.x0 = BicycleStep(settings.model, p.x0, plan.u.col(0));
      p.x0(3) = std::clamp(p.x0(3), settings.speed_min, settings.speed_max);
      problem.ShiftPlan(p, plan);
      EXPECT_LE(problem.ConstraintViolation(p, plan), 1e-12);

      // ShiftPlan of an invalid plan is the cold start.
      MpcPlan fresh;
      problem.ShiftPlan(p, fresh);
      EXPECT_TRUE(fresh.valid);
      EXPECT_LE(problem.ConstraintViolation(p, fresh), 1e-12);
    }
  }
}

// Pack/Unpack are inverse and the flat objective equals the plan objective.
TEST(MpcProblemFlat, PackUnpackRoundTrip) {
  MpcSettings settings;
  const MpcProblem problem(settings);
  std::mt19937 rng(3);
  for (int m = 0; m <= 2; ++m) {
    const Instance in = RandomInstance(rng, problem, m);
    MpcPlan plan;
    problem.UnpackPlan(in.z.data(), m, plan);
    VectorXd z2(in.z.size());
    problem.PackPlan(plan, m, z2.data());
    EXPECT_EQ(in.z, z2);
    EXPECT_DOUBLE_EQ(problem.FlatObjective(in.params, in.z.data()),
                     problem.Objective(in.params, plan));
  }
}

// The steering bound is physical: tan φ in the dynamics is finite for |φ| < π/2 only.
// A refused field is reported with its address, which the CLI maps to its option.
TEST(MpcSettings, RangesAreTheFieldsOwn) {
  MpcSettings s;
  EXPECT_NO_THROW(s.Validate());
  s.steer_max = 1.57;
  EXPECT_NO_THROW(s.Validate());
  for (double bad : {0.0, M_PI / 2, 2.0, std::nan("")}) {
    s.steer_max = bad;
    try {
      s.Validate();
      ADD_FAILURE() << "steer_max " << bad << " accepted";
    } catch (const InvalidSetting& e) {
      EXPECT_EQ(e.field(), &s.steer_max) << e.what();
    }
  }
  s = MpcSettings();
  s.accel_min = 0;
  try {
    s.Validate();
    ADD_FAILURE() << "accel_min 0 accepted";
  } catch (const InvalidSetting& e) {
    EXPECT_EQ(e.field(), &s.accel_min) << e.what();
  }
}

}  // namespace
}  // namespace endocp
