// The reduction stage against a naive computation with an independently computed rank,
// independent of how the file was chunked; the order statistic it returns on a known
// permutation; and its coverage against the exact probability of its rank.
#include <algorithm>
#include <cmath>
#include <filesystem>
#include <random>
#include <string>
#include <vector>

#include <gtest/gtest.h>

#include "engine/calibration_reduce.h"
#include "engine/h5_output.h"
#include "tests/calibration/binomial_reference.h"

namespace endocp {
namespace {

constexpr int kN = 2, kH = 4;

// Random walks with predictions that miss by a random amount (NaN on the final row).
std::vector<EpisodeRecord> MakeEpisodes(int count, uint64_t seed) {
  std::mt19937_64 gen(seed);
  std::normal_distribution<double> g(0.0, 0.3);
  std::uniform_int_distribution<int> len(1, 15);
  std::vector<EpisodeRecord> out(count);
  for (int e = 0; e < count; ++e) {
    EpisodeRecord& r = out[e];
    const int rows = len(gen);
    r.Allocate(kN, kH, rows);
    r.episode_index = e;
    r.num_rows = rows;
    for (double& x : r.state) x = g(gen);
    for (double& x : r.prediction) x = g(gen);
    for (double& x : r.control) x = g(gen);
    std::fill_n(r.PredictionRow(rows - 1), kN * kH * 2, std::nan(""));
    r.status = EpisodeStatus::kTimeout;
  }
  return out;
}

std::string Write(const std::vector<EpisodeRecord>& eps, const std::string& name, int chunk) {
  const std::string path = (std::filesystem::temp_directory_path() / name).string();
  H5Settings hs;
  hs.chunk_rows = chunk;
  auto out = H5Output::Create(path, hs);
  EpisodeSetInfo info;
  info.num_agents = kN;
  info.horizon = kH;
  info.q.assign(kN * kH, 0.0);
  info.uses_cp.assign(kN, 1);
  auto w = out->BeginSet("/", info);
  for (const EpisodeRecord& r : eps) w->Append(r);
  w->Finish();
  out->Commit();
  return path;
}

// Naive: U_{j,k} by explicit loops, then q by sorting.
std::vector<double> NaiveRadii(const std::vector<EpisodeRecord>& eps, int64_t p, bool joint) {
  std::vector<std::vector<double>> cols(kN * kH);
  for (const EpisodeRecord& r : eps) {
    double u[kN][kH] = {};
    for (int j = 0; j < kN; ++j)
      for (int k = 1; k <= kH; ++k)
        for (int t = 0; t + k < r.num_rows; ++t) {
          const double* pr = r.prediction.data() + ((t * kN + j) * kH + k - 1) * 2;
          const double* y = r.state.data() + ((t + k) * kN + j) * 4;
          if (std::isnan(pr[0])) continue;
          u[j][k - 1] = std::max(u[j][k - 1], std::hypot(y[0] - pr[0], y[1] - pr[1]));
        }
    for (int j = 0; j < kN; ++j)
      for (int k = 0; k < kH; ++k)
        cols[j * kH + k].push_back(joint ? std::max(u[0][k], u[1][k]) : u[j][k]);
  }
  std::vector<double> q;
  for (auto& c : cols) {
    std::sort(c.begin(), c.end());
    q.push_back(c[p - 1]);
  }
  return q;
}

TEST(CalibrationReduce, MatchesANaiveComputationAndIgnoresChunking) {
  const std::vector<EpisodeRecord> eps = MakeEpisodes(300, 5);
  const std::string small = Write(eps, "endocp_cal_small.h5", 3);
  const std::string whole = Write(eps, "endocp_cal_whole.h5", 65536);
  const ConformalSettings cs{0.15, 0.01};
  for (ScoreMode mode : {ScoreMode::kPerAgent, ScoreMode::kJoint}) {
    const CalibrationResult a = CalibrateFromFile(small, "/", cs, mode);
    const CalibrationResult b = CalibrateFromFile(whole, "/", cs, mode);
    EXPECT_EQ(a.scores, b.scores);
    EXPECT_EQ(a.q, b.q);
    ASSERT_EQ(a.rank.k, 300);
    const int64_t p = testing_reference::BruteForceConditionalRank(300, cs.epsilon, cs.delta);
    ASSERT_LE(p, 300);
    EXPECT_EQ(a.rank.p, p);
    const std::vector<double> want = NaiveRadii(eps, p, mode == ScoreMode::kJoint);
    for (int i = 0; i < kN * kH; ++i) EXPECT_DOUBLE_EQ(a.q[i], want[i]) << i;
  }
  std::filesystem::remove(small);
  std::filesystem::remove(whole);
}

TEST(CalibrationReduce, TooSmallSetsGiveInfiniteRadiiAndBadInputThrows) {
  const std::vector<EpisodeRecord> eps = MakeEpisodes(5, 9);
  const std::string path = Write(eps, "endocp_cal_tiny.h5", 8);
  const CalibrationResult r = CalibrateFromFile(path, "/", {0.15, 0.01}, ScoreMode::kPerAgent);
  EXPECT_TRUE(r.rank.too_small());
  for (double q : r.q) EXPECT_TRUE(std::isinf(q));
  EXPECT_THROW(CalibrateFromFile(path, "/missing", {0.15, 0.01}, ScoreMode::kPerAgent),
               std::runtime_error);
  EXPECT_THROW(CalibrateFromFile(path, "/", {0.0, 0.01}, ScoreMode::kPerAgent),
               std::invalid_argument);
  EXPECT_THROW(ParseScoreMode("mean"), std::invalid_argument);
  std::filesystem::remove(path);
}

// Each (agent, step) column holds a different permutation of 1..K, so the radius must be
// exactly the rank p, in every column, whatever the column's order.
TEST(CalibrateScores, ReturnsThePthSmallestOfAKnownPermutation) {
  const int n = 2, h = 5;
  const int64_t k = 250;
  const ConformalSettings cs{0.15, 0.01};
  const int64_t p = testing_reference::BruteForceConditionalRank(k, cs.epsilon, cs.delta);
  ASSERT_LE(p, k);
  std::mt19937_64 gen(17);
  std::vector<double> scores(static_cast<size_t>(k) * n * h);
  for (int c = 0; c < n * h; ++c) {
    std::vector<double> column(k);
    for (int64_t i = 0; i < k; ++i) column[i] = static_cast<double>(i + 1);
    std::shuffle(column.begin(), column.end(), gen);
    for (int64_t i = 0; i < k; ++i) scores[static_cast<size_t>(i) * n * h + c] = column[i];
  }
  const CalibrationResult r = CalibrateScores(scores, n, h, cs, ScoreMode::kPerAgent);
  EXPECT_EQ(r.rank.p, p);
  for (int c = 0; c < n * h; ++c) EXPECT_EQ(r.q[c], static_cast<double>(p)) << "column " << c;
  // Joint: the max over agents of two permutations; the radius is that column's U_(p).
  const CalibrationResult j = CalibrateScores(scores, n, h, cs, ScoreMode::kJoint);
  for (int step = 0; step < h; ++step) {
    std::vector<double> joint(k);
    for (int64_t i = 0; i < k; ++i) {
      const double* u = scores.data() + static_cast<size_t>(i) * n * h;
      joint[i] = std::max(u[step], u[h + step]);
    }
    std::sort(joint.begin(), joint.end());
    for (int a = 0; a < n; ++a) EXPECT_EQ(j.q[a * h + step], joint[p - 1]) << "step " << step;
  }
}

// rank = marginal: q is the p-th smallest score, p = the smallest integer with
// p ≥ (K+1)(1−ε), found by counting (ε = a/20 exactly: p·20 ≥ (K+1)(20−a)), the scores
// sorted by the test; p > K gives +∞, as for too-small PAC sets.
TEST(CalibrateScores, MarginalRankIsThePthSmallestScoreByCountingAndSorting) {
  std::mt19937_64 gen(23);
  std::uniform_real_distribution<double> u(0.0, 3.0);
  const int n = 2, h = 3;
  for (int64_t k = 1; k <= 90; k += 7) {
    std::vector<double> scores(static_cast<size_t>(k) * n * h);
    for (double& x : scores) x = u(gen);
    for (int a = 1; a < 20; a += 3) {
      int64_t p = 1;
      while (p * 20 < (k + 1) * (20 - a)) ++p;
      const ConformalSettings cs{a / 20.0, 0.05, RankRule::kMarginal};
      const CalibrationResult r = CalibrateScores(scores, n, h, cs, ScoreMode::kPerAgent);
      ASSERT_EQ(r.rank.p, p) << "K=" << k << " eps=" << cs.epsilon;
      for (int c = 0; c < n * h; ++c) {
        std::vector<double> column(k);
        for (int64_t i = 0; i < k; ++i) column[i] = scores[static_cast<size_t>(i) * n * h + c];
        std::sort(column.begin(), column.end());
        const double want = p > k ? INFINITY : column[p - 1];
        ASSERT_EQ(r.q[c], want) << "K=" << k << " eps=" << cs.epsilon << " column " << c;
      }
    }
  }
}

// With uniform scores the conditional coverage of a radius q is q itself, so "coverage
// ≥ 1 − ε" happens with the exact probability P[Binomial(K, 1 − ε) ≤ p − 1] for rank p.
// The observed frequency must lie within 4σ of it on both sides, and the test is sized so
// that the neighbouring ranks p − 1 and p + 1 lie more than 8σ away: an off-by-one rank
// in either direction, or a conservative answer such as +∞, fails.
TEST(CalibrateScores, CoverageFrequencyIsTheExactProbabilityOfItsRank) {
  const int64_t k = 250;
  const int h = 10;  // every step is an independent trial
  const int calls = 2500;
  const int trials = calls * h;
  for (const ConformalSettings cs : {ConformalSettings{0.15, 0.1}, ConformalSettings{0.1, 0.05}}) {
    const int64_t p = testing_reference::BruteForceConditionalRank(k, cs.epsilon, cs.delta);
    ASSERT_LT(p, k);
    const double want = testing_reference::ProbabilityCoverageMet(k, p, cs.epsilon);
    const double sigma = std::sqrt(want * (1 - want) / trials);
    for (int64_t other : {p - 1, p + 1}) {
      const double off = testing_reference::ProbabilityCoverageMet(k, other, cs.epsilon);
      ASSERT_GT(std::abs(off - want), 8 * sigma) << "too few trials to tell rank " << other;
    }
    EXPECT_GE(want, 1 - cs.delta) << "the rank itself keeps the 1 − δ promise";
    std::mt19937_64 gen(42);
    std::uniform_real_distribution<double> u(0.0, 1.0);
    std::vector<double> scores(static_cast<size_t>(k) * h);
    int covered = 0;
    for (int c = 0; c < calls; ++c) {
      for (double& x : scores) x = u(gen);
      const CalibrationResult r = CalibrateScores(scores, 1, h, cs, ScoreMode::kPerAgent);
      for (double q : r.q) covered += q >= 1.0 - cs.epsilon;
    }
    const double rate = static_cast<double>(covered) / trials;
    EXPECT_NEAR(rate, want, 4 * sigma) << "eps " << cs.epsilon << " delta " << cs.delta;
  }
}

}  // namespace
}  // namespace endocp
