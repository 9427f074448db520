// H5TrajectorySource: the LSTM trainer's view of `endocp simulate` files — exact states,
// ranges and groups, the bounded cache, clear errors, and training from a file equal to
// training from the same episodes in memory.
#include "engine/training_data.h"

#include <gmock/gmock.h>
#include <gtest/gtest.h>
#include <unistd.h>

#include <cmath>
#include <cstdio>
#include <cstring>
#include <string>
#include <vector>

#include "common/atomic_file.h"
#include "engine/h5_output.h"
#include "predictors/lstm_trainer.h"
#include "predictors/trajectory_source.h"

namespace endocp {
namespace {

using ::testing::HasSubstr;

std::string TempPath(const std::string& name) {
  return ::testing::TempDir() + "endocp_td_" + std::to_string(getpid()) + "_" + name;
}

// Smooth bicycle-like motion with distinct values per (set, episode, row, agent).
Trajectory MakeEpisode(int agents, int rows, int salt) {
  Trajectory t;
  t.num_agents = agents;
  t.num_rows = rows;
  t.state.resize(static_cast<size_t>(rows) * agents * 4);
  for (int r = 0; r < rows; ++r) {
    for (int i = 0; i < agents; ++i) {
      double* q = t.state.data() + (static_cast<size_t>(r) * agents + i) * 4;
      const double a = 0.3 * salt + 2.0 * i;
      q[0] = 4 * std::cos(a) + 0.1 * r * std::cos(a + 3 + 0.01 * r);
      q[1] = 4 * std::sin(a) + 0.1 * r * std::sin(a + 3 + 0.01 * r);
      q[2] = a + 3 + 0.01 * r;
      q[3] = std::min(2.0, 0.15 * r) + 1e-3 * salt;
    }
  }
  return t;
}

void WriteSet(H5Output& out, const std::string& group, const std::vector<Trajectory>& eps,
              double dt, const std::vector<EpisodeStatus>& statuses = {}) {
  const int n = eps[0].num_agents, h = 3;
  EpisodeSetInfo info;
  info.num_agents = n;
  info.horizon = h;
  info.dt = dt;
  info.q.assign(static_cast<size_t>(n) * h, 0.0);
  info.uses_cp.assign(n, 0);
  std::unique_ptr<EpisodeSetWriter> w = out.BeginSet(group, info);
  EpisodeRecord rec;
  for (size_t e = 0; e < eps.size(); ++e) {
    rec.Allocate(n, h, eps[e].num_rows);
    rec.episode_index = static_cast<int64_t>(e);
    rec.num_rows = eps[e].num_rows;
    std::copy(eps[e].state.begin(), eps[e].state.end(), rec.state.begin());
    if (e < statuses.size()) rec.status = statuses[e];
    w->Append(rec);
  }
  w->Finish();
}

class TrainingData : public ::testing::Test {
 protected:
  void SetUp() override {
    path_ = TempPath(std::string(::testing::UnitTest::GetInstance()->current_test_info()->name()) + ".h5");
    for (int e = 0; e < 5; ++e) a_.push_back(MakeEpisode(2, 12 + e, e));
    for (int e = 0; e < 3; ++e) b_.push_back(MakeEpisode(3, 14, 10 + e));
    auto out = H5Output::Create(path_, H5Settings{});
    WriteSet(*out, "/a", a_, 0.1);
    WriteSet(*out, "/b", b_, 0.1);
    WriteSet(*out, "/slow", {MakeEpisode(2, 12, 99)}, 0.2);
    out->Commit();
  }
  void TearDown() override { std::remove(path_.c_str()); }

  TrainingDataSettings Settings(std::vector<std::string> groups) const {
    TrainingDataSettings s;
    s.paths = {path_};
    s.groups = std::move(groups);
    return s;
  }

  std::string path_;
  std::vector<Trajectory> a_, b_;
};

TEST_F(TrainingData, LoadsExactStatesOverGroupsAndRanges) {
  H5TrajectorySource all(Settings({"/a", "/b"}));
  ASSERT_EQ(all.size(), 8);
  EXPECT_EQ(all.dt(), 0.1);
  Trajectory t;
  for (int64_t i = 0; i < 8; ++i) {
    const Trajectory& want = i < 5 ? a_[i] : b_[i - 5];
    EXPECT_EQ(all.num_agents(i), want.num_agents);
    EXPECT_EQ(all.num_rows(i), want.num_rows);
    all.Load(i, t);
    EXPECT_EQ(t.num_agents, want.num_agents);
    EXPECT_EQ(t.num_rows, want.num_rows);
    EXPECT_EQ(t.state, want.state) << all.Describe(i);
  }
  EXPECT_EQ(all.Describe(6), "/b:1");

  TrainingDataSettings s = Settings({"/a", "/b"});
  s.episode_begin = 1;
  s.episode_end = 3;
  H5TrajectorySource range(s);
  ASSERT_EQ(range.size(), 4);  // episodes 1, 2 of /a and of /b
  range.Load(1, t);
  EXPECT_EQ(t.state, a_[2].state);
  range.Load(2, t);
  EXPECT_EQ(t.state, b_[1].state);
}

// A non_finite_state episode ends on its non-finite row: training sees the rows before it.
// The same row in an episode that ended otherwise is damage, and is refused.
TEST_F(TrainingData, NonFiniteStateEpisodesLoseTheirLastRowOtherNaNsAreRefused) {
  std::vector<Trajectory> eps = {MakeEpisode(2, 10, 1), MakeEpisode(2, 9, 2), MakeEpisode(2, 1, 3)};
  for (Trajectory* t : {&eps[0], &eps[2]}) t->state[t->state.size() - 3] = std::nan("");
  const std::string path = TempPath("nonfinite.h5");
  {
    auto out = H5Output::Create(path, H5Settings{});
    WriteSet(*out, "/ok", eps, 0.1,
             {EpisodeStatus::kNonFiniteState, EpisodeStatus::kAllAtGoal,
              EpisodeStatus::kNonFiniteState});
    WriteSet(*out, "/bad", {eps[0]}, 0.1, {EpisodeStatus::kCollision});
    out->Commit();
  }
  TrainingDataSettings s = Settings({"/ok"});
  s.paths = {path};
  H5TrajectorySource source(s);
  ASSERT_EQ(source.size(), 2);  // the 1-row episode has nothing left
  EXPECT_EQ(source.num_rows(0), 9);
  EXPECT_EQ(source.num_rows(1), 9);
  Trajectory t;
  source.Load(0, t);
  ASSERT_EQ(t.num_rows, 9);
  EXPECT_TRUE(std::equal(t.state.begin(), t.state.end(), eps[0].state.begin()));
  source.Load(1, t);
  EXPECT_EQ(t.state, eps[1].state);

  s.groups = {"/bad"};
  H5TrajectorySource bad(s);
  try {
    bad.Load(0, t);
    ADD_FAILURE() << "a NaN state in a collision episode was accepted";
  } catch (const std::runtime_error& e) {
    EXPECT_THAT(e.what(), HasSubstr(path));
    EXPECT_THAT(e.what(), HasSubstr("/bad/state"));
    EXPECT_THAT(e.what(), HasSubstr("row 9 (episode 0, step 9)"));
  }
  std::remove(path.c_str());
}

TEST_F(TrainingData, CacheIsBoundedAndSparesRereads) {
  Trajectory t;
  TrainingDataSettings s = Settings({"/a"});
  s.cache_bytes = 0;
  H5TrajectorySource uncached(s);
  for (int pass = 0; pass < 2; ++pass)
    for (int64_t i = 0; i < uncached.size(); ++i) uncached.Load(i, t);
  EXPECT_EQ(uncached.file_reads(), 10);
  EXPECT_EQ(uncached.cached_bytes(), 0);

  s.cache_bytes = (12 + 13) * 2 * 4 * sizeof(double);  // exactly episodes 0 and 1
  H5TrajectorySource bounded(s);
  for (int pass = 0; pass < 2; ++pass)
    for (int64_t i = 0; i < bounded.size(); ++i) {
      bounded.Load(i, t);
      EXPECT_EQ(t.state, a_[i].state);
    }
  EXPECT_EQ(bounded.cached_bytes(), s.cache_bytes);
  EXPECT_EQ(bounded.file_reads(), 5 + 3);  // the 3 uncached episodes are read again
}

TEST_F(TrainingData, BadInputsGiveClearErrors) {
  try {
    H5TrajectorySource missing(Settings({"/nope"}));
    ADD_FAILURE();
  } catch (const std::runtime_error& e) {
    EXPECT_THAT(e.what(), HasSubstr(path_));
    EXPECT_THAT(e.what(), HasSubstr("/nope"));
  }
  try {
    H5TrajectorySource mixed(Settings({"/a", "/slow"}));
    ADD_FAILURE();
  } catch (const std::runtime_error& e) {
    EXPECT_THAT(e.what(), HasSubstr("dt"));
  }
  TrainingDataSettings s = Settings({"/a"});
  s.episode_begin = 7;  // past the end of /a
  EXPECT_THROW(H5TrajectorySource{s}, std::invalid_argument);
  s.episode_begin = 3;
  s.episode_end = 2;
  EXPECT_THROW(H5TrajectorySource{s}, std::invalid_argument);
  s = Settings({"/a"});
  s.paths = {TempPath("absent.h5")};
  EXPECT_THROW(H5TrajectorySource{s}, InputFileError);  // a bad argument, not a bad file
}

TEST_F(TrainingData, TrainingFromTheFileEqualsTrainingFromMemory) {
  LstmTrainSettings s;
  s.model.num_layers = 1;
  s.model.hidden = 6;
  s.horizon = 4;
  s.epochs = 2;
  s.batch_size = 3;
  s.threads = 2;
  TrainingDataSettings d = Settings({"/a"});
  d.cache_bytes = 0;  // every epoch reads the file again
  H5TrajectorySource file(d);
  InMemoryTrajectorySource memory(a_, 0.1);
  const LstmTrainResult from_file = TrainLstm(file, s);
  const LstmTrainResult from_memory = TrainLstm(memory, s);
  ASSERT_EQ(from_file.model->num_params(), from_memory.model->num_params());
  EXPECT_EQ(0, std::memcmp(from_file.model->params().data(), from_memory.model->params().data(),
                           sizeof(double) * from_file.model->num_params()));
  EXPECT_EQ(from_file.model->config().dt, 0.1);
}

}  // namespace
}  // namespace endocp
