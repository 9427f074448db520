// The reduction stage against a naive computation, and independent of how the file was
// chunked.
#include <algorithm>
#include <cmath>
#include <filesystem>
#include <random>
#include <string>
#include <vector>

#include <gtest/gtest.h>

#include "engine/calibration_reduce.h"
#include "engine/h5_output.h"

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
    ASSERT_FALSE(a.rank.too_small());
    const std::vector<double> want = NaiveRadii(eps, a.rank.p, mode == ScoreMode::kJoint);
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

}  // namespace
}  // namespace endocp
