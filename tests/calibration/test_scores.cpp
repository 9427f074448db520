// Scores and conformal order statistics against naive references.
#include <algorithm>
#include <cmath>
#include <limits>
#include <random>
#include <vector>

#include <gtest/gtest.h>

#include "calibration/scores.h"

namespace endocp {
namespace {

TEST(ConformalRank, MatchesExactRationalCeiling) {
  // ε = a/100 exactly in rational terms: p = ⌈(K+1)(100−a)/100⌉ in integers.
  for (int64_t k = 1; k <= 400; ++k) {
    for (int a = 1; a < 100; ++a) {
      const int64_t num = (k + 1) * (100 - a);
      const int64_t want = (num + 99) / 100;
      ASSERT_EQ(ConformalRank(k, a / 100.0), want) << "K=" << k << " eps=" << a / 100.0;
    }
  }
}

TEST(ConformalQuantile, EqualsSortedOrderStatistic) {
  std::mt19937_64 gen(7);
  std::uniform_real_distribution<double> u(0.0, 5.0);
  for (int trial = 0; trial < 200; ++trial) {
    const int k = 1 + trial * 3;
    std::vector<double> s(k);
    for (double& v : s) v = u(gen);
    std::vector<double> sorted = s;
    std::sort(sorted.begin(), sorted.end());
    const double eps = 0.05 + 0.3 * (trial % 7) / 7.0;
    const int64_t p = static_cast<int64_t>(std::ceil((k + 1) * (1 - eps) - 1e-12));
    const double want = p > k ? std::numeric_limits<double>::infinity() : sorted[p - 1];
    EXPECT_EQ(ConformalQuantile(s, eps), want) << "K=" << k << " eps=" << eps;
  }
}

TEST(ConformalQuantile, TooFewScoresGiveInfinity) {
  std::vector<double> s{1.0, 2.0, 3.0};  // p = ⌈4·0.9⌉ = 4 > 3
  EXPECT_TRUE(std::isinf(ConformalQuantile(s, 0.1)));
  EXPECT_THROW(ConformalQuantile(s, 0.0), std::invalid_argument);
  EXPECT_THROW(ConformalQuantile(s, 1.0), std::invalid_argument);
}

// Naive triple loop over (t, j, k) with explicit index arithmetic.
std::vector<double> NaiveScores(int rows, int n, int h, const std::vector<double>& state,
                                const std::vector<double>& pred) {
  std::vector<double> u(n * h, 0.0);
  for (int j = 0; j < n; ++j)
    for (int k = 1; k <= h; ++k)
      for (int t = 0; t + k < rows; ++t) {
        const double px = pred[((t * n + j) * h + (k - 1)) * 2 + 0];
        const double py = pred[((t * n + j) * h + (k - 1)) * 2 + 1];
        if (std::isnan(px)) continue;
        const double yx = state[((t + k) * n + j) * 4 + 0];
        const double yy = state[((t + k) * n + j) * 4 + 1];
        const double e = std::sqrt((yx - px) * (yx - px) + (yy - py) * (yy - py));
        if (e > u[j * h + k - 1]) u[j * h + k - 1] = e;
      }
  return u;
}

TEST(EpisodeMaxScores, MatchesNaiveLoopIncludingShortEpisodes) {
  std::mt19937_64 gen(11);
  std::normal_distribution<double> g(0.0, 1.0);
  for (int rows : {1, 2, 3, 7, 10, 11, 25}) {
    const int n = 3, h = 10;
    std::vector<double> state(rows * n * 4), pred(rows * n * h * 2);
    for (double& v : state) v = g(gen);
    for (double& v : pred) v = g(gen);
    // The last row carries no decision (NaN predictions), as the engine writes it.
    for (int j = 0; j < n * h * 2; ++j) pred[(rows - 1) * n * h * 2 + j] = std::nan("");
    std::vector<double> got(n * h, -1.0);
    EpisodeMaxScores(rows, n, h, state.data(), pred.data(), got.data());
    const std::vector<double> want = NaiveScores(rows, n, h, state, pred);
    for (int i = 0; i < n * h; ++i) EXPECT_DOUBLE_EQ(got[i], want[i]) << "rows=" << rows;
    if (rows <= h) {
      // Step k = rows can never be scored: t + k would leave the episode.
      for (int j = 0; j < n; ++j) EXPECT_EQ(got[j * h + rows - 1], 0.0);
    }
  }
}

TEST(EpisodeMaxScores, ExactErrorOfAKnownPrediction) {
  // One agent moving +1 m per step in x; the prediction is 0.5 m off in y at every k.
  const int rows = 6, n = 1, h = 3;
  std::vector<double> state(rows * 4, 0.0), pred(rows * h * 2, 0.0);
  for (int t = 0; t < rows; ++t) state[t * 4] = t;
  for (int t = 0; t < rows; ++t)
    for (int k = 1; k <= h; ++k) {
      pred[(t * h + k - 1) * 2] = t + k;
      pred[(t * h + k - 1) * 2 + 1] = 0.5 * k;  // error grows with k
    }
  std::vector<double> u(h);
  EpisodeMaxScores(rows, n, h, state.data(), pred.data(), u.data());
  EXPECT_DOUBLE_EQ(u[0], 0.5);
  EXPECT_DOUBLE_EQ(u[1], 1.0);
  EXPECT_DOUBLE_EQ(u[2], 1.5);
}

}  // namespace
}  // namespace endocp
