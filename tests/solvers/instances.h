// Instance builders and plan measurements shared by the solver tests.
#pragma once

#include <algorithm>
#include <cmath>
#include <limits>

#include "solvers/mpc_problem.h"

namespace endocp {

// A static obstacle: the same predicted position at every step.
inline void SetStaticObstacle(MpcParameters& p, int j, double x, double y,
                              double tightening = 0.0) {
  for (int k = 0; k < kMaxHorizon; ++k) {
    p.obstacle[j].col(k) << x, y;
    p.tightening[j](k) = tightening;
  }
}

// Smallest planned distance to obstacle j over the horizon [m].
inline double MinDistance(const MpcProblem& problem, const MpcParameters& p, const MpcPlan& plan,
                          int j) {
  double d = std::numeric_limits<double>::infinity();
  for (int k = 0; k < problem.horizon(); ++k) {
    d = std::min(d, std::hypot(plan.x(0, k) - p.obstacle[j](0, k),
                               plan.x(1, k) - p.obstacle[j](1, k)));
  }
  return d;
}

// Largest slack of the active obstacles [m²].
inline double MaxSlack(const MpcProblem& problem, const MpcParameters& p, const MpcPlan& plan) {
  if (p.num_obstacles == 0) return 0.0;
  return plan.slack.topLeftCorner(p.num_obstacles, problem.horizon()).maxCoeff();
}

// Every used column of the plan is finite, unused slack rows included.
inline bool PlanFinite(const MpcProblem& problem, const MpcPlan& plan) {
  return problem.PlanFinite(plan, kMaxObstacles);
}

}  // namespace endocp
