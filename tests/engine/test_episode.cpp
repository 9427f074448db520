// Closed-loop episodes against physical facts and exact references.
#include <algorithm>
#include <cmath>
#include <vector>

#include <gtest/gtest.h>

#include "engine/episode.h"
#include "engine/metrics.h"

namespace endocp {
namespace {

EpisodeSettings TwoAgents() {
  EpisodeSettings s;
  s.scenario.num_agents = 2;
  s.q.assign(2 * s.mpc.horizon, 0.0);
  s.seed = 3;
  return s;
}

TEST(Episode, LoneAgentsReachTheirGoalsAlongTheStraightLine) {
  EpisodeSettings s = TwoAgents();
  s.ignore_others = true;       // each agent plans as if alone
  s.collision_distance = 0.0;   // and passing through each other is not a collision
  EpisodeWorker w(s, SolverSettings{}, PredictorSettings{});
  EpisodeRecord rec;
  EpisodeWorker::AllocateRecord(s, rec);
  for (int64_t e = 0; e < 2; ++e) {
    w.Run(e, rec);
    EXPECT_EQ(rec.status, EpisodeStatus::kAllAtGoal);
    EXPECT_TRUE(rec.success);
    for (int i = 0; i < 2; ++i) {
      const double dist = std::hypot(rec.goal[2 * i] - rec.start[2 * i],
                                     rec.goal[2 * i + 1] - rec.start[2 * i + 1]);
      // Physically impossible to be faster than covering the distance at v_max.
      EXPECT_GE(rec.nav_time[i], (dist - s.goal_radius) / s.mpc.speed_max);
      EXPECT_LT(rec.nav_time[i], 2.0 * dist / s.mpc.speed_max + 3.0);
      EXPECT_LT(rec.deviation[i], 0.02) << "a lone agent heading at its goal drives straight";
      EXPECT_EQ(rec.solver_failures[i], 0);
    }
  }
}

TEST(Episode, RecordIsConsistentWithThePlantAndThePredictor) {
  EpisodeSettings s = TwoAgents();
  EpisodeWorker w(s, SolverSettings{}, PredictorSettings{});
  EpisodeRecord rec;
  EpisodeWorker::AllocateRecord(s, rec);
  w.Run(1, rec);
  const int n = 2, h = s.horizon();
  ASSERT_GE(rec.num_rows, 2);
  for (int i = 0; i < n; ++i) {
    // Row 0 is the start at rest, heading at the goal.
    const double* x0 = rec.StateRow(0) + 4 * i;
    EXPECT_EQ(x0[0], rec.start[2 * i]);
    EXPECT_EQ(x0[3], 0.0);
    EXPECT_NEAR(x0[2], std::atan2(rec.goal[2 * i + 1] - x0[1], rec.goal[2 * i] - x0[0]), 1e-12);
  }
  for (int t = 0; t + 1 < rec.num_rows; ++t) {
    for (int i = 0; i < n; ++i) {
      const double* x = rec.StateRow(t) + 4 * i;
      const double* u = rec.ControlRow(t) + 2 * i;
      const State next = BicycleStep(s.mpc.model, State(x[0], x[1], x[2], x[3]), Control(u[0], u[1]));
      const double* y = rec.StateRow(t + 1) + 4 * i;
      for (int c = 0; c < 4; ++c) EXPECT_EQ(y[c], next(c)) << "t=" << t;
      EXPECT_LE(std::abs(u[0]), s.mpc.steer_max + 1e-9);
      EXPECT_GE(u[1], s.mpc.accel_min - 1e-9);
      EXPECT_LE(u[1], s.mpc.accel_max + 1e-9);
      // CV prediction made at t: p_t + k (p_t − p_{t−1}).
      const double* prev = rec.StateRow(t > 0 ? t - 1 : 0) + 4 * i;
      const double* pred = rec.PredictionRow(t) + i * h * 2;
      for (int k = 1; k <= h; ++k) {
        EXPECT_NEAR(pred[(k - 1) * 2], x[0] + k * (x[0] - prev[0]), 1e-9);
        EXPECT_NEAR(pred[(k - 1) * 2 + 1], x[1] + k * (x[1] - prev[1]), 1e-9);
      }
    }
  }
  const int last = rec.num_rows - 1;
  for (int i = 0; i < n; ++i) {
    EXPECT_TRUE(std::isnan(rec.ControlRow(last)[2 * i]));
    EXPECT_TRUE(std::isnan(rec.PredictionRow(last)[i * h * 2]));
    EXPECT_EQ(rec.solve_status[last * n + i], static_cast<int8_t>(SolveStatus::kNotSolved));
  }
  const bool collided = rec.min_distance < s.collision_distance;
  EXPECT_EQ(rec.status == EpisodeStatus::kCollision, collided);
  EXPECT_EQ(rec.collided[0] != 0, collided);
}

// An ego MPC whose predictions of a non-reactive agent are exact never comes closer than
// d_safe at any step (its constraints are feasible, so the L1 penalty leaves zero slack).
TEST(Episode, PerfectPredictionOfANonReactiveAgentNeverCollides) {
  MpcSettings ms;
  const MpcProblem problem(ms);
  for (SolverKind kind : {SolverKind::kNative, SolverKind::kIpopt}) {
  SolverSettings solver_settings;
  solver_settings.kind = kind;
  auto solver = MakeSolver(solver_settings);
  const int h = ms.horizon;
  // Exactly head-on (offset 0) is a symmetric saddle no local solver leaves; real scenarios
  // always carry some asymmetry.
  for (double offset : {0.1, 0.3, -0.6}) {
    State ego(-5.0, 0.0, 0.0, 0.0);
    const State goal(5.0, 0.0, 0.0, 0.0);
    // The other agent drives head-on at 1 m/s along y = offset and never reacts.
    auto other_at = [&](int t) { return Eigen::Vector2d(5.0 - 0.1 * t, offset); };
    MpcParameters p;
    p.goal = goal;
    p.num_obstacles = 1;
    p.tightening[0].setZero();
    MpcPlan plan;
    double min_d = 1e9;
    bool reached = false;
    for (int t = 0; t < 300 && !reached; ++t) {
      p.x0 = ego;
      for (int k = 1; k <= h; ++k) p.obstacle[0].col(k - 1) = other_at(t + k);
      problem.ShiftPlan(p, plan);
      const SolveInfo info = solver->Solve(problem, p, plan);
      ASSERT_TRUE(IsUsable(info.status)) << "t=" << t;
      ego = BicycleStep(ms.model, ego, plan.u.col(0));
      min_d = std::min(min_d, (ego.head<2>() - other_at(t + 1)).norm());
      reached = (ego.head<2>() - goal.head<2>()).norm() < 0.3;
    }
    EXPECT_GE(min_d, ms.safe_distance - 1e-4) << ToString(kind) << " offset " << offset;
    EXPECT_TRUE(reached) << ToString(kind) << " offset " << offset;
  }
  }
}

// Smallest centre distance between any two agents at row t of `rec`.
double RowDistance(const EpisodeRecord& rec, int t) {
  double d = INFINITY;
  const double* x = rec.StateRow(t);
  for (int i = 0; i < rec.num_agents; ++i)
    for (int j = i + 1; j < rec.num_agents; ++j)
      d = std::min(d, std::hypot(x[4 * i] - x[4 * j], x[4 * i + 1] - x[4 * j + 1]));
  return d;
}

// U_{j,k} = max over every row t of the episode with t + k stored and a finite prediction
// at t, by a plain loop over the stored rows.
std::vector<double> NaiveScores(const EpisodeRecord& rec) {
  const int n = rec.num_agents, h = rec.horizon;
  std::vector<double> u(static_cast<size_t>(n) * h, 0.0);
  for (int t = 0; t < rec.num_rows; ++t) {
    for (int j = 0; j < n; ++j) {
      for (int k = 1; k <= h && t + k < rec.num_rows; ++k) {
        const double* pred = rec.PredictionRow(t) + (j * h + k - 1) * 2;
        if (!std::isfinite(pred[0])) continue;
        const double* y = rec.StateRow(t + k) + 4 * j;
        u[j * h + k - 1] = std::max(u[j * h + k - 1], std::hypot(y[0] - pred[0], y[1] - pred[1]));
      }
    }
  }
  return u;
}

// Agents that ignore each other drive straight across the circle and meet near its centre.
// With on_collision = stop the episode ends there; with continue it runs on through the
// contact to its normal end, keeps every row and scores them, and `collided` says so.
TEST(Episode, ContinuedEpisodesHoldTheRowsAfterTheirCollision) {
  EpisodeSettings stop = TwoAgents();
  stop.ignore_others = true;
  EpisodeSettings cont = stop;
  cont.on_collision = OnCollision::kContinue;
  EpisodeWorker ws(stop, SolverSettings{}, PredictorSettings{});
  EpisodeWorker wc(cont, SolverSettings{}, PredictorSettings{});
  EpisodeRecord a, b;
  EpisodeWorker::AllocateRecord(stop, a);
  EpisodeWorker::AllocateRecord(cont, b);
  int collided_episodes = 0;
  for (int64_t e = 0; e < 12; ++e) {
    ws.Run(e, a);
    wc.Run(e, b);
    // The contact, found in the continued episode's rows: the first row closer than the
    // collision distance.
    int contact = -1;
    for (int t = 0; t < b.num_rows && contact < 0; ++t)
      if (RowDistance(b, t) < stop.collision_distance) contact = t;
    AggregateMetrics m;
    m.Add(b);
    if (contact < 0) {
      EXPECT_NE(a.status, EpisodeStatus::kCollision) << "episode " << e;
      EXPECT_EQ(a.num_rows, b.num_rows) << "episode " << e;
      EXPECT_EQ(m.collisions, 0);
      continue;
    }
    ++collided_episodes;
    SCOPED_TRACE("episode " + std::to_string(e) + ", contact at row " + std::to_string(contact));
    EXPECT_EQ(a.status, EpisodeStatus::kCollision);
    EXPECT_EQ(a.num_rows, contact + 1) << "stop ends at the contact";
    EXPECT_GT(b.num_rows, contact + 1) << "continue runs past it";
    EXPECT_TRUE(b.status == EpisodeStatus::kAllAtGoal || b.status == EpisodeStatus::kTimeout)
        << ToString(b.status);
    EXPECT_TRUE(b.collided[0] && b.collided[1]);
    EXPECT_FALSE(b.success) << "no collision at any time is part of success";
    EXPECT_TRUE(b.reached_goal[0]) << "agents that ignore each other pass through and arrive";
    EXPECT_EQ(m.collisions, 1);
    EXPECT_EQ(m.successes, 0);
    // Up to the contact both runs are the same episode.
    for (int t = 0; t <= contact; ++t)
      for (int c = 0; c < 8; ++c) ASSERT_EQ(a.StateRow(t)[c], b.StateRow(t)[c]) << "t=" << t;
    for (int t = contact + 1; t < b.num_rows; ++t)
      for (int c = 0; c < 8; ++c) ASSERT_TRUE(std::isfinite(b.StateRow(t)[c])) << "t=" << t;
    // The scores are over every stored row, those after the contact too.
    const std::vector<double> want = NaiveScores(b);
    for (size_t i = 0; i < want.size(); ++i) EXPECT_DOUBLE_EQ(b.scores[i], want[i]) << i;
    EXPECT_EQ(std::vector<double>(a.scores.begin(), a.scores.begin() + want.size()), NaiveScores(a));
  }
  EXPECT_GE(collided_episodes, 3) << "the scenario must collide for this test to mean anything";
}

// The collision distance only decides what counts as a collision, never how agents plan.
// So an episode collides at distance d exactly when the closest approach of its
// uninterrupted trajectory (collision distance 0, run on) is below d: the collision count
// on a fixed set grows with d, by precisely the episodes whose approach lies in between.
TEST(Episode, CollisionDistanceCountsTheApproachesBelowIt) {
  constexpr int kEpisodes = 30;
  EpisodeSettings ref = TwoAgents();  // interacting agents, q = 0, constant velocity
  ref.collision_distance = 0.0;
  ref.on_collision = OnCollision::kContinue;
  EpisodeRecord rec;
  EpisodeWorker::AllocateRecord(ref, rec);
  std::vector<double> approach(kEpisodes);
  {
    EpisodeWorker w(ref, SolverSettings{}, PredictorSettings{});
    for (int e = 0; e < kEpisodes; ++e) {
      w.Run(e, rec);
      double d = INFINITY;
      for (int t = 0; t < rec.num_rows; ++t) d = std::min(d, RowDistance(rec, t));
      approach[e] = d;
      EXPECT_FALSE(rec.collided[0]) << "nothing is closer than 0";
    }
  }
  std::vector<int> counts;
  for (double d : {0.8, 0.9, 1.0, 1.1, 1.2}) {
    EpisodeSettings s = TwoAgents();
    s.collision_distance = d;
    EpisodeWorker w(s, SolverSettings{}, PredictorSettings{});
    int count = 0;
    for (int e = 0; e < kEpisodes; ++e) {
      w.Run(e, rec);
      const bool collided = rec.status == EpisodeStatus::kCollision;
      EXPECT_EQ(collided, approach[e] < d) << "d=" << d << " episode " << e << " approach "
                                           << approach[e];
      count += collided;
    }
    if (!counts.empty()) {
      EXPECT_GE(count, counts.back()) << "d=" << d;
    }
    counts.push_back(count);
  }
  RecordProperty("collisions_at_0.8_0.9_1.0_1.1_1.2", ::testing::PrintToString(counts));
  EXPECT_LT(counts.front(), counts.back()) << "the set must contain approaches between 0.8 and "
                                              "1.2 m for this test to mean anything";
}

TEST(Episode, BadSettingsAreRejectedWithTheirName) {
  EpisodeSettings s = TwoAgents();
  s.q.pop_back();
  EXPECT_THROW(s.Validate(), std::invalid_argument);
  s = TwoAgents();
  s.q[3] = -1;
  EXPECT_THROW(s.Validate(), std::invalid_argument);
  s = TwoAgents();
  s.goal_radius = 0;
  EXPECT_THROW(s.Validate(), std::invalid_argument);
  s = TwoAgents();
  s.mpc.horizon = kMaxHorizon + 1;
  try {
    s.Validate();
    FAIL();
  } catch (const std::invalid_argument& e) {
    EXPECT_NE(std::string(e.what()).find("horizon"), std::string::npos);
  }
}

}  // namespace
}  // namespace endocp
