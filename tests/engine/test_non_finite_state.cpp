// The non_finite_state path from a real episode: a solver that "converges" to a plan of
// 1e308 controls (finite, so no finiteness check refuses it) drives the state to
// overflow. The episode must stop on the first non-finite row with that status, be
// written, read back by every reader and cut before that row for training.
#include <cmath>
#include <limits>
#include <memory>

#include <gtest/gtest.h>

#include "engine/episode.h"
#include "engine/episode_set_reader.h"
#include "engine/h5_output.h"
#include "engine/training_data.h"
#include "tests/scratch.h"

namespace endocp {
namespace {

class HugeControlSolver : public MpcSolver {
 public:
  SolveInfo Solve(const MpcProblem& problem, const MpcParameters& params, MpcPlan& plan) override {
    const int h = problem.horizon();
    plan.u.leftCols(h).setConstant(1e308);
    plan.x.leftCols(h).setZero();
    plan.slack.topLeftCorner(params.num_obstacles, h).setZero();
    plan.valid = true;
    SolveInfo info;
    info.status = SolveStatus::kConverged;
    info.iterations = 1;
    return info;
  }
  std::string Name() const override { return "huge-controls"; }
};

TEST(NonFiniteState, AnOverflowingEpisodeStopsIsWrittenAndReadsBack) {
  EpisodeSettings s;
  s.scenario.num_agents = 2;
  s.q.assign(2 * s.horizon(), 0.0);
  EpisodeWorker worker(s, std::make_unique<HugeControlSolver>(),
                       MakePredictor(PredictorSettings{}));
  EpisodeRecord rec;
  EpisodeWorker::AllocateRecord(s, rec);
  worker.Run(0, rec);

  ASSERT_EQ(rec.status, EpisodeStatus::kNonFiniteState);
  ASSERT_GE(rec.num_rows, 2);
  const int last = rec.num_rows - 1;
  bool last_finite = true;
  for (int c = 0; c < 2 * 4; ++c) last_finite = last_finite && std::isfinite(rec.StateRow(last)[c]);
  EXPECT_FALSE(last_finite) << "the episode ends on the first non-finite state";
  for (int t = 0; t < last; ++t)
    for (int c = 0; c < 2 * 4; ++c) ASSERT_TRUE(std::isfinite(rec.StateRow(t)[c])) << "row " << t;
  // A 1e308 acceleration over Δ = 0.1 s overflows the speed within a few steps.
  EXPECT_LT(rec.num_rows, 20);
  EXPECT_FALSE(rec.success);

  test::NonUtf8TempDir dir("endocp_non_finite");
  const std::string path = dir.File("non_finite.h5");
  {
    auto out = H5Output::Create(path, H5Settings{});
    EpisodeSetInfo info;
    info.num_agents = 2;
    info.horizon = s.horizon();
    info.q = s.q;
    info.uses_cp = {1, 0};
    auto w = out->BeginSet("/", info);
    w->Append(rec);
    w->Finish();
    out->Commit();
  }
  auto reader = EpisodeSetReader::Open(path);
  EXPECT_EQ(reader->Status(0), EpisodeStatus::kNonFiniteState);
  EpisodeRecord back;
  reader->ReadEpisode(0, back);  // NaN and Inf are allowed anywhere in such an episode
  EXPECT_EQ(back.num_rows, rec.num_rows);

  TrainingDataSettings ts;
  ts.paths = {path};
  H5TrajectorySource source(ts);
  ASSERT_EQ(source.size(), 1);
  Trajectory tr;
  source.Load(0, tr);
  EXPECT_EQ(tr.num_rows, rec.num_rows - 1) << "training stops before the non-finite row";
  for (double x : tr.state) EXPECT_TRUE(std::isfinite(x));
}

}  // namespace
}  // namespace endocp
