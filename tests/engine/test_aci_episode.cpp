// ACI inside closed-loop episodes: the radii an agent applied equal the plain reference
// replayed over the record, depend only on what was observed before, are the same whatever
// the thread count, and the misses equal a brute-force count.
#include <cmath>
#include <memory>
#include <vector>

#include <gtest/gtest.h>

#include "engine/batch.h"
#include "engine/episode.h"
#include "tests/aci_reference.h"
#include "tests/engine/test_support.h"

namespace endocp {
namespace {

EpisodeSettings AciEpisodes(int n) {
  EpisodeSettings s;
  s.scenario.num_agents = n;
  s.q.assign(static_cast<size_t>(n) * s.mpc.horizon, 0.0);
  s.others_use_q = n > 2;
  s.seed = 5;
  s.aci.enabled = true;
  s.aci.epsilon = 0.1;
  s.aci.learning_rate = 0.1;
  s.aci.window = 12;
  s.aci.radius_cap = 2.0;
  return s;
}

// Constant velocity, with every prediction made from call `from` on shifted by `shift` [m].
class ShiftedPredictor final : public TrajectoryPredictor {
 public:
  ShiftedPredictor(int from, double shift) : from_(from), shift_(shift) {}
  void Reset(int n, int h) override {
    cv_.Reset(n, h);
    observed_ = 0;
  }
  void Observe(const JointState& joint) override {
    cv_.Observe(joint);
    ++observed_;
  }
  bool Predict(int agent, PredictedTrack& out) override {
    const bool ok = cv_.Predict(agent, out);
    if (observed_ - 1 >= from_) out.array() += shift_;
    return ok;
  }
  std::string Name() const override { return "shifted-cv"; }

 private:
  ConstantVelocityPredictor cv_;
  int from_, observed_ = 0;
  double shift_;
};

double Error(const EpisodeRecord& r, int row, int made, int j, int k) {
  const double* y = r.StateRow(row) + 4 * j;
  const double* p = r.PredictionRow(made) + (j * r.horizon + k) * 2;
  return std::hypot(y[0] - p[0], y[1] - p[1]);
}

TEST(AciEpisode, RadiiEqualTheReferenceReplayedOverTheRecord) {
  for (int n : {2, 3}) {
    const EpisodeSettings s = AciEpisodes(n);
    EpisodeWorker w(s, SolverSettings{}, PredictorSettings{});
    EpisodeRecord rec;
    EpisodeWorker::AllocateRecord(s, rec);
    const int h = s.horizon();
    for (int64_t e = 0; e < 2; ++e) {
      w.Run(e, rec);
      ASSERT_GT(rec.num_rows, h + 5);
      bool positive = false;
      for (int j = 0; j < n; ++j) {
        for (int k = 0; k < h; ++k) {
          test::AciReferenceCell ref(s.aci.epsilon, s.aci.learning_rate, s.aci.window,
                                     s.aci.radius_cap);
          for (int t = 0; t + 1 < rec.num_rows; ++t) {
            const int made = t - (k + 1);
            if (made >= 0) ref.Observe(Error(rec, t, made, j, k), rec.RadiusRow(made)[j * h + k]);
            ASSERT_EQ(rec.RadiusRow(t)[j * h + k], ref.Radius())
                << n << " agents, episode " << e << ", j " << j << ", k " << k + 1 << ", t " << t;
            positive = positive || ref.Radius() > 0;
          }
        }
      }
      EXPECT_TRUE(positive);
    }
  }
}

TEST(AciEpisode, RadiiAtTimeTDependOnlyOnWhatWasObservedBefore) {
  const EpisodeSettings s = AciEpisodes(2);
  const int from = 15, h = s.horizon();
  EpisodeRecord a, b;
  EpisodeWorker::AllocateRecord(s, a);
  EpisodeWorker::AllocateRecord(s, b);
  EpisodeWorker wa(s, MakeSolver(SolverSettings{}), std::make_unique<ShiftedPredictor>(1000, 0.0));
  EpisodeWorker wb(s, MakeSolver(SolverSettings{}), std::make_unique<ShiftedPredictor>(from, 0.7));
  wa.Run(0, a);
  wb.Run(0, b);
  ASSERT_GT(std::min(a.num_rows, b.num_rows), from + 3);
  for (int t = 0; t <= from; ++t)
    for (int c = 0; c < 2 * h; ++c)
      ASSERT_EQ(a.RadiusRow(t)[c], b.RadiusRow(t)[c]) << "t " << t << " cell " << c;
  bool later_differ = false;
  for (int c = 0; c < 2 * h; ++c) later_differ = later_differ || a.RadiusRow(from + 1)[c] != b.RadiusRow(from + 1)[c];
  EXPECT_TRUE(later_differ) << "the shifted predictions reach the radii one step later";
}

TEST(AciEpisode, MissesAndMeanRadiiEqualABruteForceCount) {
  for (bool aci : {true, false}) {
    EpisodeSettings s = AciEpisodes(2);
    s.aci.enabled = aci;
    if (!aci) s.q.assign(2 * s.horizon(), 0.05);
    EpisodeWorker w(s, SolverSettings{}, PredictorSettings{});
    EpisodeRecord rec;
    EpisodeWorker::AllocateRecord(s, rec);
    w.Run(1, rec);
    const int h = s.horizon(), decisions = rec.num_rows - 1;
    int misses = 0;
    for (int j = 0; j < 2; ++j) {
      for (int k = 0; k < h; ++k) {
        bool miss = false;
        double sum = 0;
        int observed = 0, above = 0;
        for (int t = 0; t < decisions; ++t) {
          sum += rec.RadiusRow(t)[j * h + k];
          if (t + k + 1 < rec.num_rows) {
            const bool above_t = Error(rec, t + k + 1, t, j, k) > rec.RadiusRow(t)[j * h + k] + 1e-9;
            miss = miss || above_t;
            observed += 1;
            above += above_t;
          }
        }
        EXPECT_EQ(rec.missed[j * h + k], miss ? 1 : 0);
        EXPECT_EQ(rec.observed_errors[j * h + k], observed);
        EXPECT_EQ(rec.missed_errors[j * h + k], above);
        EXPECT_NEAR(rec.mean_radius[j * h + k], sum / decisions, 1e-12);
        if (!aci) {
          EXPECT_EQ(rec.missed[j * h + k], rec.scores[j * h + k] > 0.05 + 1e-9 ? 1 : 0)
              << "with a fixed q a miss is U > q";
        }
        misses += miss;
      }
    }
    EXPECT_GT(misses, 0);
  }
}

TEST(AciEpisode, SameBytesWhateverTheThreadCount) {
  const EpisodeSettings s = AciEpisodes(3);
  std::vector<EpisodeRecord> runs[2];
  for (int threads : {1, 2}) {
    BatchSettings b;
    b.end_episode = 6;
    b.threads = threads;
    test::CollectingWriter out;
    RunBatch({s, SolverSettings{}, PredictorSettings{}, b}, &out);
    runs[threads - 1] = std::move(out.records);
  }
  ASSERT_EQ(runs[0].size(), 6u);
  // The rows in use (a reused record keeps an earlier episode's rows past num_rows).
  // The final row's radii are NaN (no decision), which == would call unequal.
  auto used = [](const std::vector<double>& v, const EpisodeRecord& r, size_t per_row) {
    return std::vector<double>(v.begin(), v.begin() + static_cast<size_t>(r.num_rows - 1) * per_row);
  };
  const size_t nh = 3 * static_cast<size_t>(s.horizon());
  for (size_t e = 0; e < 6; ++e) {
    const EpisodeRecord &a = runs[0][e], &b = runs[1][e];
    ASSERT_EQ(a.num_rows, b.num_rows);
    EXPECT_EQ(used(a.radius, a, nh), used(b.radius, b, nh)) << "episode " << e;
    EXPECT_EQ(used(a.state, a, 12), used(b.state, b, 12)) << "episode " << e;
    EXPECT_EQ(a.mean_radius, b.mean_radius);
    EXPECT_EQ(a.missed, b.missed);
  }
}

}  // namespace
}  // namespace endocp
