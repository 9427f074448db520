#include "engine/episode.h"

#include "calibration/scores.h"
#include "common/enum_names.h"

#include <algorithm>
#include <cmath>
#include <limits>
#include <stdexcept>
#include <string>

namespace endocp {

static_assert(kMaxPredictionHorizon == kMaxHorizon, "predictor and MPC horizons must agree");
static_assert(kMaxPredictedAgents >= kMaxAgents, "predictor must hold every agent");
static_assert(kMaxObstacles >= kMaxAgents - 1, "MPC must hold every other agent");

namespace {
constexpr EnumName<OnCollision> kOnCollisionNames[] = {{OnCollision::kStop, "stop"},
                                                       {OnCollision::kContinue, "continue"}};

constexpr double kNaN = std::numeric_limits<double>::quiet_NaN();
// A truth this close to the region counts as inside it (as the protocol's misdetection).
constexpr double kMissTolerance = 1e-9;  // [m]

// Distance from p to the segment [a, b].
double SegmentDistance(const Eigen::Vector2d& p, const Eigen::Vector2d& a,
                       const Eigen::Vector2d& b) {
  const Eigen::Vector2d ab = b - a;
  const double len2 = ab.squaredNorm();
  const double s = len2 > 0 ? std::clamp((p - a).dot(ab) / len2, 0.0, 1.0) : 0.0;
  return (p - (a + s * ab)).norm();
}
}  // namespace

const char* ToString(OnCollision c) { return NameOf(c, kOnCollisionNames); }

int EpisodeSettings::max_steps() const {
  return static_cast<int>(std::floor(max_time / mpc.model.dt + 1e-9));
}

void EpisodeSettings::Validate() const {
  scenario.Validate();
  mpc.Validate();
  RequireIn(max_time, kMaxTimeBounds, "EpisodeSettings.max_time");
  RequireField(max_steps() >= 1, max_time, "EpisodeSettings.max_time",
               "must be at least one time step");
  RequireField(max_steps() <= kMaxEpisodeSteps, max_time, "EpisodeSettings.max_time",
               "max_time / dt exceeds " + std::to_string(kMaxEpisodeSteps) + " steps");
  RequireIn(goal_radius, kGoalRadiusBounds, "EpisodeSettings.goal_radius");
  RequireIn(collision_distance, kCollisionDistanceBounds, "EpisodeSettings.collision_distance");
  const size_t want = static_cast<size_t>(num_agents()) * horizon();
  if (!q.empty() && q.size() != want)
    throw std::invalid_argument("q must hold N*H = " + std::to_string(want) + " radii (or none: "
                                "0 everywhere), got " + std::to_string(q.size()));
  for (double r : q)
    if (!(std::isfinite(r) && r >= 0))
      throw std::invalid_argument("every radius q must be finite and >= 0");
  faults.Validate();
  if (aci.enabled) aci.Validate();
}

void EpisodeWorker::AllocateRecord(const EpisodeSettings& s, EpisodeRecord& record) {
  record.Allocate(s.num_agents(), s.horizon(), s.max_steps() + 1);
}

namespace {

// `s` with q sized (N, H) once, so that the per-step copy of the radii reads N × H values.
EpisodeSettings WithRadii(EpisodeSettings s) {
  s.q = s.Radii();
  return s;
}

}  // namespace

EpisodeWorker::EpisodeWorker(const EpisodeSettings& settings, const SolverSettings& solver,
                             const PredictorSettings& predictor)
    : EpisodeWorker(settings, MakeSolver(solver), MakePredictor(predictor)) {}

EpisodeWorker::EpisodeWorker(const EpisodeSettings& settings, std::unique_ptr<MpcSolver> solver,
                             std::unique_ptr<TrajectoryPredictor> predictor)
    : settings_(WithRadii(settings)),
      problem_(settings.mpc),
      solver_(std::move(solver)),
      predictor_(std::move(predictor)),
      aci_(settings.aci, settings.num_agents() * settings.horizon()) {
  settings_.Validate();
  if (!solver_ || !predictor_) throw std::invalid_argument("EpisodeWorker: null component");
  joint_.resize(settings_.num_agents(), 4);
}

void EpisodeWorker::Run(int64_t episode_index, EpisodeRecord& rec) {
  const EpisodeSettings& s = settings_;
  const int n = s.num_agents(), h = s.horizon(), max_steps = s.max_steps();
  rec.Clear();
  rec.episode_index = episode_index;
  episode_index_ = episode_index;

  Rng rng(EpisodeSeed(s.seed, s.set_id, static_cast<uint64_t>(episode_index)));
  const Scenario sc = GenerateScenario(s.scenario, rng);
  for (int i = 0; i < n; ++i) {
    const Eigen::Vector2d d = sc.goal.col(i) - sc.start.col(i);
    const double heading = std::atan2(d.y(), d.x());
    state_[i] << sc.start(0, i), sc.start(1, i), heading, 0.0;
    goal_state_[i] << sc.goal(0, i), sc.goal(1, i), heading, 0.0;
    rec.start[2 * i] = sc.start(0, i);
    rec.start[2 * i + 1] = sc.start(1, i);
    rec.goal[2 * i] = sc.goal(0, i);
    rec.goal[2 * i + 1] = sc.goal(1, i);
    plan_[i].valid = false;
  }
  predictor_->Reset(n, h);
  aci_.Reset();

  auto store_state = [&](int t) {
    double* row = rec.StateRow(t);
    for (int i = 0; i < n; ++i)
      for (int c = 0; c < 4; ++c) row[4 * i + c] = state_[i](c);
  };
  store_state(0);
  rec.status = EpisodeStatus::kTimeout;
  int t = 0;
  while (t < max_steps) {
    Decide(t, rec);
    for (int i = 0; i < n; ++i) {
      const double* u = rec.ControlRow(t) + 2 * i;
      state_[i] = BicycleStep(s.mpc.model, state_[i], Control(u[0], u[1]));
    }
    ++t;
    store_state(t);

    bool finite = true;
    for (int i = 0; i < n; ++i) finite = finite && state_[i].allFinite();
    if (!finite) {
      rec.status = EpisodeStatus::kNonFiniteState;
      break;
    }
    bool collision = false;
    for (int i = 0; i < n; ++i) {
      for (int j = i + 1; j < n; ++j) {
        const double d = (state_[i].head<2>() - state_[j].head<2>()).norm();
        rec.min_distance = std::min(rec.min_distance, d);
        if (d < s.collision_distance) {
          rec.collided[i] = rec.collided[j] = 1;
          collision = true;
        }
      }
    }
    bool all_in = true;
    for (int i = 0; i < n; ++i) {
      const bool in = (state_[i].head<2>() - goal_state_[i].head<2>()).norm() <= s.goal_radius;
      if (in && !rec.reached_goal[i]) {
        rec.reached_goal[i] = 1;
        rec.nav_time[i] = t * s.mpc.model.dt;
      }
      all_in = all_in && in;
    }
    if (collision && s.on_collision == OnCollision::kStop) {
      rec.status = EpisodeStatus::kCollision;
      break;
    }
    if (all_in) {
      rec.status = EpisodeStatus::kAllAtGoal;
      break;
    }
  }
  // The final row has no decision.
  rec.num_rows = t + 1;
  std::fill_n(rec.ControlRow(t), 2 * n, kNaN);
  std::fill_n(rec.PredictionRow(t), static_cast<size_t>(n) * h * 2, kNaN);
  std::fill_n(rec.RadiusRow(t), static_cast<size_t>(n) * h, kNaN);
  for (int i = 0; i < n; ++i) {
    rec.solve_status[static_cast<size_t>(t) * n + i] = static_cast<int8_t>(SolveStatus::kNotSolved);
    rec.solve_iterations[static_cast<size_t>(t) * n + i] = 0;
    rec.slack[static_cast<size_t>(t) * n + i] = 0.0;
  }
  FinishMetrics(rec);
}

// Predict every agent once (shared by all planners), then solve each agent's MPC.
void EpisodeWorker::Decide(int t, EpisodeRecord& rec) {
  const EpisodeSettings& s = settings_;
  const int n = s.num_agents(), h = s.horizon();
  for (int i = 0; i < n; ++i) joint_.row(i) = state_[i].transpose();
  predictor_->Observe(joint_);
  double* pred_row = rec.PredictionRow(t);
  for (int j = 0; j < n; ++j) {
    bool finite = predictor_->Predict(j, prediction_[j]);
    if (Fault(t, j, FaultKind::kPredictorNaN)) prediction_[j].leftCols(h).setConstant(kNaN);
    finite = finite && prediction_[j].leftCols(h).allFinite();
    if (!finite) {
      // A non-finite prediction is replaced by "stays where it is".
      rec.predictor_failures[j] += 1;
      for (int k = 0; k < h; ++k) prediction_[j].col(k) = state_[j].head<2>();
    }
    for (int k = 0; k < h; ++k) {
      pred_row[(j * h + k) * 2] = prediction_[j](0, k);
      pred_row[(j * h + k) * 2 + 1] = prediction_[j](1, k);
    }
  }

  Radii(t, rec);
  const double* radius = rec.RadiusRow(t);
  double* u_row = rec.ControlRow(t);
  for (int i = 0; i < n; ++i) {
    params_.x0 = state_[i];
    params_.goal = goal_state_[i];
    params_.num_obstacles = 0;
    if (!s.ignore_others) {
      for (int j = 0; j < n; ++j) {
        if (j == i) continue;
        const int o = params_.num_obstacles++;
        params_.obstacle[o].leftCols(h) = prediction_[j].leftCols(h);
        if (s.UsesCp(i)) {
          for (int k = 0; k < h; ++k) params_.tightening[o](k) = radius[j * h + k];
        } else {
          params_.tightening[o].setZero();
        }
      }
    }
    MpcPlan& plan = plan_[i];
    problem_.ShiftPlan(params_, plan);
    fallback_ = plan;
    SolveInfo info;
    if (Fault(t, i, FaultKind::kSolveFail)) {
      info.status = SolveStatus::kNumericalFailure;  // injected: no solve, plan untouched
    } else {
      info = solver_->Solve(problem_, params_, plan);
      if (Fault(t, i, FaultKind::kSolveNaN)) {
        // Injected: a "successful" solve whose plan is NaN past its first step, which a
        // check of the first control alone would let through.
        plan.u.col(h - 1).setConstant(kNaN);
        plan.x.col(h - 1).setConstant(kNaN);
      }
    }
    const size_t cell = static_cast<size_t>(t) * n + i;
    rec.solves[i] += 1;
    rec.solve_time_s += info.solve_time_s;
    rec.solve_iterations[cell] =
        static_cast<int16_t>(std::min(info.iterations, static_cast<int>(INT16_MAX)));
    SolveStatus status = info.status;
    // A plan with any non-finite entry is a failure, whatever the solver reported.
    if (IsUsable(status) && !problem_.PlanFinite(plan, params_.num_obstacles))
      status = SolveStatus::kNumericalFailure;
    rec.solve_status[cell] = static_cast<int8_t>(status);
    if (!IsUsable(status)) {
      // Documented fallback: apply the warm start (the previous plan shifted by one step,
      // clamped to the bounds; zero input at the first step) and keep it as the plan.
      rec.solver_failures[i] += 1;
      plan = fallback_;
    }
    rec.slack[cell] = problem_.MaxMarginShortfall(params_, plan);
    u_row[2 * i] = plan.u(0, 0);
    u_row[2 * i + 1] = plan.u(1, 0);
  }
}

void EpisodeWorker::Radii(int t, EpisodeRecord& rec) {
  const EpisodeSettings& s = settings_;
  const int n = s.num_agents(), h = s.horizon();
  double* radius = rec.RadiusRow(t);
  if (!s.aci.enabled) {
    std::copy(s.q.begin(), s.q.end(), radius);
    return;
  }
  for (int j = 0; j < n; ++j) {
    for (int k = 0; k < h; ++k) {
      const int c = j * h + k, made = t - (k + 1);  // Ŷ_{t|t−k−1} targets this row
      if (made >= 0) {
        const double* p = rec.PredictionRow(made) + c * 2;
        const double e = std::hypot(state_[j](0) - p[0], state_[j](1) - p[1]);
        aci_.Observe(c, e, rec.RadiusRow(made)[c]);
      }
      radius[c] = aci_.Radius(c);
    }
  }
}

void EpisodeWorker::FinishMetrics(EpisodeRecord& rec) const {
  const int n = settings_.num_agents();
  for (int i = 0; i < n; ++i) {
    const Eigen::Vector2d a(rec.start[2 * i], rec.start[2 * i + 1]);
    const Eigen::Vector2d b(rec.goal[2 * i], rec.goal[2 * i + 1]);
    double sum = 0.0;
    for (int t = 0; t < rec.num_rows; ++t) {
      const double* x = rec.StateRow(t) + 4 * i;
      sum += SegmentDistance(Eigen::Vector2d(x[0], x[1]), a, b);
    }
    rec.deviation[i] = sum / rec.num_rows;
  }
  // "No collision at any time": with on_collision = continue the status does not say it.
  rec.success = rec.reached_goal[0] && !AnyCollided(rec.collided.data(), n) &&
                rec.status != EpisodeStatus::kNonFiniteState;
  const int h = settings_.horizon();
  EpisodeMaxScores(rec.num_rows, n, h, rec.state.data(), rec.prediction.data(),
                   rec.scores.data());
  // Misses against the radius used when each prediction was made, and the mean radius.
  const int decisions = rec.num_rows - 1;
  for (int j = 0; j < n; ++j) {
    for (int k = 0; k < h; ++k) {
      const int c = j * h + k;
      double sum = 0.0;
      for (int t = 0; t < decisions; ++t) {
        sum += rec.RadiusRow(t)[c];
        if (t + k + 1 >= rec.num_rows) continue;
        const double* y = rec.StateRow(t + k + 1) + 4 * j;
        const double* p = rec.PredictionRow(t) + c * 2;
        rec.observed_errors[c] += 1;
        if (std::hypot(y[0] - p[0], y[1] - p[1]) > rec.RadiusRow(t)[c] + kMissTolerance) {
          rec.missed[c] = 1;
          rec.missed_errors[c] += 1;
        }
      }
      rec.mean_radius[c] = decisions > 0 ? sum / decisions : 0.0;
    }
  }
}

}  // namespace endocp
