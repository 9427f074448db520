// The parallel runner: schedule-independent results, in-order delivery, cancellation.
#include <atomic>
#include <cstring>
#include <vector>

#include <gtest/gtest.h>

#include "engine/batch.h"

#include "tests/engine/test_support.h"

namespace endocp {
namespace {

using test::CollectingWriter;

EpisodeSettings Settings(int n) {
  EpisodeSettings s;
  s.scenario.num_agents = n;
  s.scenario.circle_diameter = n == 2 ? 10.0 : 15.0;
  s.q.assign(n * s.mpc.horizon, 0.2);
  s.others_use_q = n > 2;
  s.seed = 17;
  s.max_time = 12.0;  // keeps the test short; timeouts are a legitimate outcome
  return s;
}

// The first `count` values of two buffers, bit for bit (NaN included).
template <class T>
bool SameBits(const std::vector<T>& a, const std::vector<T>& b, size_t count) {
  return a.size() >= count && b.size() >= count &&
         std::memcmp(a.data(), b.data(), count * sizeof(T)) == 0;
}

// Every field the writer stores, bit for bit. solve_time_s is wall time and not stored.
void ExpectSameRecords(const EpisodeRecord& a, const EpisodeRecord& b) {
  ASSERT_EQ(a.num_rows, b.num_rows);
  ASSERT_EQ(a.num_agents, b.num_agents);
  ASSERT_EQ(a.horizon, b.horizon);
  const size_t n = a.num_agents, rows = a.num_rows, h = a.horizon;
  EXPECT_EQ(a.episode_index, b.episode_index);
  EXPECT_TRUE(SameBits(a.state, b.state, rows * n * 4)) << "state";
  EXPECT_TRUE(SameBits(a.control, b.control, rows * n * 2)) << "control";
  EXPECT_TRUE(SameBits(a.prediction, b.prediction, rows * n * h * 2)) << "prediction";
  EXPECT_TRUE(SameBits(a.solve_status, b.solve_status, rows * n)) << "solve_status";
  EXPECT_TRUE(SameBits(a.solve_iterations, b.solve_iterations, rows * n)) << "solve_iterations";
  EXPECT_TRUE(SameBits(a.slack, b.slack, rows * n)) << "slack";
  EXPECT_TRUE(SameBits(a.start, b.start, n * 2)) << "start";
  EXPECT_TRUE(SameBits(a.goal, b.goal, n * 2)) << "goal";
  EXPECT_EQ(a.status, b.status);
  EXPECT_EQ(a.success, b.success);
  EXPECT_TRUE(SameBits(std::vector<double>{a.min_distance}, {b.min_distance}, 1)) << "min_distance";
  EXPECT_TRUE(SameBits(a.collided, b.collided, n)) << "collided";
  EXPECT_TRUE(SameBits(a.reached_goal, b.reached_goal, n)) << "reached_goal";
  EXPECT_TRUE(SameBits(a.nav_time, b.nav_time, n)) << "nav_time";
  EXPECT_TRUE(SameBits(a.deviation, b.deviation, n)) << "deviation";
  EXPECT_TRUE(SameBits(a.solver_failures, b.solver_failures, n)) << "solver_failures";
  EXPECT_TRUE(SameBits(a.predictor_failures, b.predictor_failures, n)) << "predictor_failures";
  EXPECT_TRUE(SameBits(a.solves, b.solves, n)) << "solves";
  EXPECT_TRUE(SameBits(a.scores, b.scores, n * h)) << "scores";
}

TEST(Batch, OneAndTwoThreadsGiveIdenticalRecordsInIndexOrder) {
  for (int n : {2, 3}) {
    const EpisodeSettings s = Settings(n);
    BatchSettings b;
    b.end_episode = n == 2 ? 40 : 20;
    CollectingWriter w1, w2;
    b.threads = 1;
    const BatchResult r1 = RunBatch({s, SolverSettings{}, PredictorSettings{}, b}, &w1);
    b.threads = 2;
    b.live_episodes = 3;
    b.write_queue = 1;
    const BatchResult r2 = RunBatch({s, SolverSettings{}, PredictorSettings{}, b}, &w2);
    ASSERT_EQ(w1.records.size(), static_cast<size_t>(b.end_episode));
    ASSERT_EQ(w2.records.size(), w1.records.size());
    for (size_t e = 0; e < w1.records.size(); ++e) ExpectSameRecords(w1.records[e], w2.records[e]);
    EXPECT_EQ(r1.metrics.collisions, r2.metrics.collisions);
    EXPECT_EQ(r1.metrics.ego_deviation_sum, r2.metrics.ego_deviation_sum);
    EXPECT_EQ(r2.threads, 2);
  }
}

TEST(Batch, IpoptBackendIsDeterministicAcrossThreadsToo) {
  // Ipopt is serialised behind a lock; the engine must still neither crash nor depend on
  // the schedule with it.
  const EpisodeSettings s = Settings(2);
  SolverSettings ipopt;
  ipopt.kind = SolverKind::kIpopt;
  BatchSettings b;
  b.end_episode = 3;
  CollectingWriter w1, w2;
  b.threads = 1;
  RunBatch({s, ipopt, PredictorSettings{}, b}, &w1);
  b.threads = 2;
  RunBatch({s, ipopt, PredictorSettings{}, b}, &w2);
  ASSERT_EQ(w1.records.size(), 3u);
  ASSERT_EQ(w2.records.size(), 3u);
  for (size_t e = 0; e < 3; ++e) ExpectSameRecords(w1.records[e], w2.records[e]);
}

TEST(Batch, MetricsAggregateTheRecords) {
  const EpisodeSettings s = Settings(2);
  BatchSettings b;
  b.end_episode = 4;
  b.threads = 2;
  CollectingWriter w;
  const BatchResult r = RunBatch({s, SolverSettings{}, PredictorSettings{}, b}, &w);
  int64_t collisions = 0, successes = 0, solves = 0;
  double dev = 0;
  for (const EpisodeRecord& rec : w.records) {
    collisions += rec.status == EpisodeStatus::kCollision;
    successes += rec.success;
    solves += rec.solves[0] + rec.solves[1];
    dev += rec.deviation[0];
    EXPECT_EQ(rec.solves[0], rec.num_rows - 1);  // one solve per decision
  }
  EXPECT_EQ(r.metrics.episodes, 4);
  EXPECT_EQ(r.metrics.collisions, collisions);
  EXPECT_EQ(r.metrics.successes, successes);
  EXPECT_EQ(r.metrics.solves, solves);
  EXPECT_DOUBLE_EQ(r.metrics.MeanEgoDeviation(), dev / 4);
}

TEST(Batch, CancelStopsIssuingEpisodes) {
  const EpisodeSettings s = Settings(2);
  BatchSettings b;
  b.end_episode = 1000;
  b.threads = 2;
  std::atomic<bool> cancel{false};
  CollectingWriter w;
  const BatchResult r = RunBatch({s, SolverSettings{}, PredictorSettings{}, b}, &w,
      [&](int64_t done, int64_t, const AggregateMetrics&) {
        if (done >= 2) cancel = true;
      },
      &cancel);
  EXPECT_TRUE(r.cancelled);
  EXPECT_GE(r.episodes_done, 2);
  EXPECT_LT(r.episodes_done, 20);
  EXPECT_EQ(static_cast<int64_t>(w.records.size()), r.episodes_done);
}

TEST(Batch, WriterErrorsSurfaceAfterTheRunStops) {
  class FailingWriter : public CollectingWriter {
    void Append(const EpisodeRecord& r) override {
      if (r.episode_index == 1) throw std::runtime_error("disk full");
      CollectingWriter::Append(r);
    }
  } w;
  BatchSettings b;
  b.end_episode = 50;
  b.threads = 2;
  EXPECT_THROW(RunBatch({Settings(2), SolverSettings{}, PredictorSettings{}, b}, &w),
               std::runtime_error);
  EXPECT_EQ(w.records.size(), 1u);
}

}  // namespace
}  // namespace endocp
