// Fault isolation: injected solve failures, NaN plans and NaN predictions are recorded,
// handled by the documented fallbacks, counted exactly, and change no other episode.
#include <atomic>
#include <cmath>
#include <cstdlib>
#include <cstring>
#include <limits>
#include <new>
#include <stdexcept>
#include <vector>

#include <gtest/gtest.h>

#include "engine/batch.h"
#include "engine/fault_injection.h"
#define ENDOCP_TEST_COUNT_ALLOCATIONS
#include "tests/engine/test_support.h"


namespace endocp {
namespace {

constexpr int64_t kEpisodes = 60;

using test::CollectingWriter;
using test::g_allocations;
using test::g_counting;

EpisodeSettings Settings() {
  EpisodeSettings s;
  s.scenario.num_agents = 2;
  s.q.assign(2 * s.mpc.horizon, 0.2);
  s.seed = 17;
  s.set_id = 5;
  s.max_time = 12.0;  // keeps the test short; timeouts are a legitimate outcome
  return s;
}

FaultSettings Faults(double fraction, uint64_t seed) {
  FaultSettings f;
  f.solve_fail_fraction = fraction;
  f.solve_nan_fraction = fraction;
  f.predictor_nan_fraction = fraction;
  f.seed = seed;
  return f;
}

struct BatchRun {
  BatchResult result;
  std::vector<EpisodeRecord> records;
};

BatchRun RunEpisodes(const EpisodeSettings& s, int threads, int64_t episodes = kEpisodes) {
  BatchSettings b;
  b.end_episode = episodes;
  b.threads = threads;
  CollectingWriter w;
  BatchRun run;
  run.result = RunBatch({s, SolverSettings{}, PredictorSettings{}, b}, &w);
  run.records = std::move(w.records);
  return run;
}

size_t Cell(const EpisodeRecord& r, int t, int i) {
  return static_cast<size_t>(t) * r.num_agents + i;
}

// What the pure hash says happens at (episode, t, agent), recomputed independently of the
// worker.
struct Expected {
  bool solve_fails = false;      // injected failure or NaN plan: the fallback is applied
  bool prediction_fails = false;
  bool any() const { return solve_fails || prediction_fails; }
};
Expected ExpectedAt(const EpisodeSettings& s, int64_t e, int t, int i) {
  Expected x;
  x.solve_fails = FaultHits(s.faults, s.set_id, e, t, i, FaultKind::kSolveFail) ||
                  FaultHits(s.faults, s.set_id, e, t, i, FaultKind::kSolveNaN);
  x.prediction_fails = FaultHits(s.faults, s.set_id, e, t, i, FaultKind::kPredictorNaN);
  return x;
}

// First decision step of episode e (below `steps`) at which any fault hits; -1 if none.
int FirstFault(const EpisodeSettings& s, int64_t e, int steps) {
  for (int t = 0; t < steps; ++t)
    for (int i = 0; i < s.num_agents(); ++i)
      if (ExpectedAt(s, e, t, i).any()) return t;
  return -1;
}

// Bitwise (NaN included) equality of `count` doubles.
bool SameBits(const double* a, const double* b, size_t count) {
  return std::memcmp(a, b, count * sizeof(double)) == 0;
}

void ExpectIdenticalEpisodes(const EpisodeRecord& a, const EpisodeRecord& b) {
  ASSERT_EQ(a.num_rows, b.num_rows);
  const size_t n = a.num_agents, rows = a.num_rows, h = a.horizon;
  EXPECT_TRUE(SameBits(a.state.data(), b.state.data(), rows * n * 4));
  EXPECT_TRUE(SameBits(a.control.data(), b.control.data(), rows * n * 2));
  EXPECT_TRUE(SameBits(a.prediction.data(), b.prediction.data(), rows * n * h * 2));
  EXPECT_EQ(0, std::memcmp(a.solve_status.data(), b.solve_status.data(), rows * n));
  EXPECT_TRUE(SameBits(a.slack.data(), b.slack.data(), rows * n));
  EXPECT_EQ(a.status, b.status);
  EXPECT_EQ(a.collided, b.collided);
  EXPECT_EQ(a.solver_failures, b.solver_failures);
  EXPECT_EQ(a.predictor_failures, b.predictor_failures);
  EXPECT_TRUE(SameBits(a.deviation.data(), b.deviation.data(), n));
  EXPECT_TRUE(SameBits(a.scores.data(), b.scores.data(), n * h));
}

// Checks one faulted episode against the hash and the fault-free episode; returns whether
// any fault was injected in it.
bool CheckEpisode(const EpisodeSettings& s, const EpisodeRecord& got, const EpisodeRecord& clean) {
  const int n = got.num_agents, h = got.horizon, steps = got.num_rows - 1;
  const int64_t e = got.episode_index;
  SCOPED_TRACE(::testing::Message() << "episode " << e);

  // (d) Faults are never fatal: every state finite, every decision finite.
  EXPECT_NE(got.status, EpisodeStatus::kNonFiniteState);
  for (size_t k = 0; k < static_cast<size_t>(got.num_rows) * n * 4; ++k)
    EXPECT_TRUE(std::isfinite(got.state[k])) << "state element " << k;
  for (size_t k = 0; k < static_cast<size_t>(steps) * n * 2; ++k)
    EXPECT_TRUE(std::isfinite(got.control[k])) << "control element " << k;
  for (size_t k = 0; k < static_cast<size_t>(steps) * n * h * 2; ++k)
    EXPECT_TRUE(std::isfinite(got.prediction[k])) << "prediction element " << k;

  // (b) Exact counts, per agent and per step, over the steps the episode ran.
  for (int i = 0; i < n; ++i) {
    int32_t solve_failures = 0, prediction_failures = 0;
    for (int t = 0; t < steps; ++t) {
      const Expected x = ExpectedAt(s, e, t, i);
      solve_failures += x.solve_fails;
      prediction_failures += x.prediction_fails;
      const auto status = static_cast<SolveStatus>(got.solve_status[Cell(got, t, i)]);
      if (x.solve_fails) {
        EXPECT_EQ(status, SolveStatus::kNumericalFailure) << "t " << t << " agent " << i;
      } else {
        EXPECT_TRUE(IsUsable(status)) << "t " << t << " agent " << i << ": " << ToString(status);
      }
      if (x.prediction_fails) {
        // The documented replacement: agent i is predicted to stay where it is.
        const double* p = got.PredictionRow(t) + static_cast<size_t>(i) * h * 2;
        const double* xy = got.StateRow(t) + 4 * i;
        for (int k = 0; k < h; ++k) {
          EXPECT_EQ(p[2 * k], xy[0]) << "t " << t << " agent " << i << " k " << k;
          EXPECT_EQ(p[2 * k + 1], xy[1]) << "t " << t << " agent " << i << " k " << k;
        }
      }
    }
    EXPECT_EQ(got.solver_failures[i], solve_failures) << "agent " << i;
    EXPECT_EQ(got.predictor_failures[i], prediction_failures) << "agent " << i;
    EXPECT_EQ(got.solves[i], steps) << "agent " << i;
  }

  // (c) Nothing changes before the first fault, and a fault-free episode not at all.
  const int first = FirstFault(s, e, steps);
  if (first < 0) {
    ExpectIdenticalEpisodes(got, clean);
    return false;
  }
  EXPECT_GE(clean.num_rows, first + 1);
  const size_t nn = static_cast<size_t>(n);
  EXPECT_TRUE(SameBits(got.state.data(), clean.state.data(), (first + 1) * nn * 4));
  EXPECT_TRUE(SameBits(got.control.data(), clean.control.data(), first * nn * 2));
  EXPECT_TRUE(SameBits(got.prediction.data(), clean.prediction.data(), first * nn * h * 2));
  return true;
}

struct Tally {
  int faulted = 0;
  int clean = 0;
  int64_t solver_failures = 0;
  int64_t predictor_failures = 0;
};

Tally CheckRun(const EpisodeSettings& s, const BatchRun& faulted, const BatchRun& clean) {
  Tally tally;
  EXPECT_FALSE(faulted.result.cancelled);
  EXPECT_EQ(faulted.result.episodes_done, kEpisodes);
  EXPECT_EQ(faulted.records.size(), static_cast<size_t>(kEpisodes));
  EXPECT_EQ(clean.records.size(), static_cast<size_t>(kEpisodes));
  if (faulted.records.size() != clean.records.size()) return tally;
  for (size_t e = 0; e < faulted.records.size(); ++e) {
    const EpisodeRecord& r = faulted.records[e];
    (CheckEpisode(s, r, clean.records[e]) ? tally.faulted : tally.clean) += 1;
    for (int i = 0; i < r.num_agents; ++i) {
      tally.solver_failures += r.solver_failures[i];
      tally.predictor_failures += r.predictor_failures[i];
    }
  }
  const AggregateMetrics& m = faulted.result.metrics;
  EXPECT_EQ(m.solver_failures, tally.solver_failures);
  EXPECT_EQ(m.predictor_failures, tally.predictor_failures);
  EXPECT_EQ(m.solve_status_count[static_cast<int>(SolveStatus::kNumericalFailure)],
            tally.solver_failures);
  EXPECT_EQ(m.status_count[static_cast<int>(EpisodeStatus::kNonFiniteState)], 0);
  return tally;
}

TEST(FaultInjection, HashIsAPureFunctionWithTheRequestedRate) {
  const FaultSettings f = Faults(0.05, 9);
  // Pure: the same coordinates give the same value; any other coordinate, another one.
  const double u = FaultUniform(9, 1, 2, 3, 1, FaultKind::kSolveFail);
  EXPECT_EQ(u, FaultUniform(9, 1, 2, 3, 1, FaultKind::kSolveFail));
  EXPECT_NE(u, FaultUniform(10, 1, 2, 3, 1, FaultKind::kSolveFail));
  EXPECT_NE(u, FaultUniform(9, 0, 2, 3, 1, FaultKind::kSolveFail));
  EXPECT_NE(u, FaultUniform(9, 1, 3, 3, 1, FaultKind::kSolveFail));
  EXPECT_NE(u, FaultUniform(9, 1, 2, 4, 1, FaultKind::kSolveFail));
  EXPECT_NE(u, FaultUniform(9, 1, 2, 3, 0, FaultKind::kSolveFail));
  EXPECT_NE(u, FaultUniform(9, 1, 2, 3, 1, FaultKind::kSolveNaN));
  // Hit rates against binomial bounds: 5 standard deviations of Bin(M, p) around M·p, for
  // each kind alone and for two kinds together (independent: p²).
  const int m = 200000;
  int hits[3] = {0, 0, 0}, both = 0;
  for (int k = 0; k < m; ++k) {
    const int64_t e = k / 1000;
    const int t = k % 1000 / 2, i = k % 2;
    bool hit[3];
    for (int kind = 0; kind < 3; ++kind) {
      const double v = FaultUniform(f.seed, 4, e, t, i, static_cast<FaultKind>(kind));
      ASSERT_GE(v, 0.0);
      ASSERT_LT(v, 1.0);
      hit[kind] = FaultHits(f, 4, e, t, i, static_cast<FaultKind>(kind));
      EXPECT_EQ(hit[kind], v < 0.05);
      hits[kind] += hit[kind];
    }
    both += hit[0] && hit[1];
  }
  auto within = [&](int count, double p) {
    const double mean = m * p, sd = std::sqrt(m * p * (1 - p));
    return std::abs(count - mean) < 5 * sd;
  };
  for (int kind = 0; kind < 3; ++kind) EXPECT_TRUE(within(hits[kind], 0.05)) << hits[kind];
  EXPECT_TRUE(within(both, 0.05 * 0.05)) << both;
  // 0 never hits, 1 always does.
  EXPECT_FALSE(FaultHits(Faults(0.0, 9), 4, 0, 0, 0, FaultKind::kSolveFail));
  EXPECT_TRUE(FaultHits(Faults(1.0, 9), 4, 0, 0, 0, FaultKind::kPredictorNaN));
}

TEST(FaultInjection, FractionsOutsideTheUnitIntervalAreRejected) {
  for (double bad : {-0.01, 1.01, std::numeric_limits<double>::quiet_NaN()}) {
    EpisodeSettings s = Settings();
    s.faults.solve_fail_fraction = bad;
    EXPECT_THROW(s.Validate(), std::invalid_argument) << bad;
    s = Settings();
    s.faults.solve_nan_fraction = bad;
    EXPECT_THROW(s.Validate(), std::invalid_argument) << bad;
    s = Settings();
    s.faults.predictor_nan_fraction = bad;
    EXPECT_THROW(s.Validate(), std::invalid_argument) << bad;
  }
  EpisodeSettings s = Settings();
  s.faults = Faults(1.0, 0);
  EXPECT_NO_THROW(s.Validate());
}

TEST(FaultInjection, ZeroFractionsChangeNothing) {
  EpisodeSettings off = Settings();
  off.faults.seed = 12345;  // a seed alone injects nothing
  const BatchRun a = RunEpisodes(Settings(), 2, 20), b = RunEpisodes(off, 2, 20);
  ASSERT_EQ(a.records.size(), b.records.size());
  for (size_t e = 0; e < a.records.size(); ++e) {
    ExpectIdenticalEpisodes(a.records[e], b.records[e]);
    for (int i = 0; i < 2; ++i) {
      EXPECT_EQ(a.records[e].solver_failures[i], 0);
      EXPECT_EQ(a.records[e].predictor_failures[i], 0);
    }
  }
}

// Every fault kind at 5 %: every episode is hit many times; the counts are exact, nothing
// goes non-finite, the rows before each episode's first fault are untouched, and the
// result does not depend on the thread count.
TEST(FaultInjection, FrequentFaultsAreCountedExactlyAndIsolated) {
  const BatchRun clean = RunEpisodes(Settings(), 2);
  for (const EpisodeRecord& r : clean.records) {
    ASSERT_EQ(r.solver_failures[0] + r.solver_failures[1], 0) << "fault-free run must not fail";
    ASSERT_EQ(r.predictor_failures[0] + r.predictor_failures[1], 0);
  }
  EpisodeSettings s = Settings();
  s.faults = Faults(0.05, 7);
  const BatchRun one = RunEpisodes(s, 1), two = RunEpisodes(s, 2);
  const Tally tally = CheckRun(s, two, clean);
  EXPECT_EQ(tally.faulted, kEpisodes);
  EXPECT_GT(tally.solver_failures, 0);
  EXPECT_GT(tally.predictor_failures, 0);
  ASSERT_EQ(one.records.size(), two.records.size());
  for (size_t e = 0; e < one.records.size(); ++e)
    ExpectIdenticalEpisodes(one.records[e], two.records[e]);
}

// Rare faults: some episodes get none and must be bit-identical to the fault-free run.
TEST(FaultInjection, EpisodesWithoutFaultsAreBitIdentical) {
  const BatchRun clean = RunEpisodes(Settings(), 2);
  EpisodeSettings s = Settings();
  s.faults = Faults(0.0015, 11);
  const Tally tally = CheckRun(s, RunEpisodes(s, 2), clean);
  // The seed is fixed, so these hold deterministically; they keep both cases covered.
  EXPECT_GE(tally.clean, 10);
  EXPECT_GE(tally.faulted, 10);
}

// An agent whose every solve fails, or returns NaN, applies the fallback: zero input at the
// first step, then the shifted (zero) warm start, so agents starting at rest stay there.
TEST(FaultInjection, AgentsWhoseEverySolveFailsStayAtRest) {
  for (FaultKind kind : {FaultKind::kSolveFail, FaultKind::kSolveNaN}) {
    SCOPED_TRACE(ToString(kind));
    EpisodeSettings s = Settings();
    s.max_time = 2.0;
    (kind == FaultKind::kSolveFail ? s.faults.solve_fail_fraction : s.faults.solve_nan_fraction) =
        1.0;
    const BatchRun run = RunEpisodes(s, 2, 4);
    ASSERT_EQ(run.records.size(), 4u);
    for (const EpisodeRecord& r : run.records) {
      EXPECT_EQ(r.status, EpisodeStatus::kTimeout);
      ASSERT_EQ(r.num_rows, s.max_steps() + 1);
      for (int i = 0; i < 2; ++i) {
        EXPECT_EQ(r.solver_failures[i], s.max_steps());
        EXPECT_EQ(r.predictor_failures[i], 0);
        for (int t = 0; t < r.num_rows; ++t) {
          const double* x = r.StateRow(t) + 4 * i;
          EXPECT_EQ(x[0], r.start[2 * i]);
          EXPECT_EQ(x[1], r.start[2 * i + 1]);
          EXPECT_EQ(x[3], 0.0);
          if (t + 1 < r.num_rows) {
            EXPECT_EQ(r.control[(static_cast<size_t>(t) * 2 + i) * 2], 0.0);
            EXPECT_EQ(r.control[(static_cast<size_t>(t) * 2 + i) * 2 + 1], 0.0);
            EXPECT_EQ(static_cast<SolveStatus>(r.solve_status[Cell(r, t, i)]),
                      SolveStatus::kNumericalFailure);
          }
        }
      }
    }
  }
}

// Every prediction NaN: each is replaced by "stays where it is" and counted; solves go on.
TEST(FaultInjection, EveryNaNPredictionBecomesStayWhereItIs) {
  EpisodeSettings s = Settings();
  s.faults.predictor_nan_fraction = 1.0;
  const BatchRun run = RunEpisodes(s, 2, 6);
  ASSERT_EQ(run.records.size(), 6u);
  for (const EpisodeRecord& r : run.records) {
    const int steps = r.num_rows - 1, h = r.horizon;
    EXPECT_NE(r.status, EpisodeStatus::kNonFiniteState);
    for (int j = 0; j < 2; ++j) {
      EXPECT_EQ(r.predictor_failures[j], steps);
      EXPECT_EQ(r.solver_failures[j], 0);
      for (int t = 0; t < steps; ++t) {
        const double* p = r.PredictionRow(t) + static_cast<size_t>(j) * h * 2;
        const double* x = r.StateRow(t) + 4 * j;
        for (int k = 0; k < h; ++k) {
          ASSERT_EQ(p[2 * k], x[0]);
          ASSERT_EQ(p[2 * k + 1], x[1]);
        }
      }
    }
  }
  EXPECT_EQ(run.result.metrics.predictor_failures, run.result.metrics.predictions);
}

// Injection and its fallbacks run inside the hot loop, which must stay allocation-free.
TEST(FaultInjection, InjectedFaultsAllocateNothing) {
  EpisodeSettings s = Settings();
  s.faults = Faults(0.2, 3);
  EpisodeWorker w(s, SolverSettings{}, PredictorSettings{});
  EpisodeRecord rec;
  EpisodeWorker::AllocateRecord(s, rec);
  EXPECT_EQ(test::SteadyStateAllocations(w, rec), 0);
  EXPECT_GT(rec.solver_failures[0] + rec.solver_failures[1], 0);
  EXPECT_GT(rec.predictor_failures[0] + rec.predictor_failures[1], 0);
}

}  // namespace
}  // namespace endocp
