// CheckpointedSetWriter and ReplayCheckpoints without the CLI: a run cancelled after a
// known number of episodes, its journal then damaged (a stray temporary unit of a killed
// writer, a committed unit truncated afterwards), and a resume, whose final file must be
// byte for byte the file of an uninterrupted run. The flow is `endocp simulate`'s
// (tools/endocp/simulate.cpp): replay the journal, then run the rest through the writer.
#include <atomic>
#include <cstdint>
#include <filesystem>
#include <fstream>
#include <memory>
#include <string>

#include <gmock/gmock.h>
#include <gtest/gtest.h>

#include "common/atomic_file.h"
#include "engine/batch.h"
#include "engine/checkpoint_writer.h"
#include "engine/episode_sets.h"
#include "engine/h5_output.h"
#include "engine/journal.h"
#include "tests/scratch.h"

namespace endocp {
namespace {

namespace fs = std::filesystem;
using ::testing::HasSubstr;

constexpr int64_t kEpisodes = 40;
constexpr int64_t kChunk = 8;  // five units

EpisodeSettings Settings() {
  EpisodeSettings s;
  s.q.assign(s.scenario.num_agents * s.mpc.horizon, 0.2);
  s.seed = 23;
  s.max_time = 8.0;  // short episodes; timeouts are a legitimate outcome
  return s;
}

struct Outcome {
  int64_t replayed = 0;  // episodes read back from the journal
  bool cancelled = false;
  std::string damaged;   // ReplayCheckpoints' report of an unreadable unit
};

class CheckpointWriter : public test::ScratchDirTest {
 protected:
  // One invocation of the simulate flow on `out`; cancels once `cancel_after` episodes
  // (counted from episode 0) are written, and commits the output only when not cancelled.
  Outcome RunOnce(const std::string& out, bool resume, int64_t cancel_after) {
    const EpisodeSettings es = Settings();
    std::unique_ptr<RunJournal> journal = RunJournal::Open(out, {"test", "checkpoint"}, resume);
    std::unique_ptr<H5Output> output = H5Output::Create(out, H5Settings{});
    const EpisodeSetInfo info = MakeSetInfo(es, "checkpoint writer test");
    std::unique_ptr<EpisodeSetWriter> writer = output->BeginSet("/", info);
    AggregateMetrics totals;
    Outcome o;
    BatchSettings batch;
    batch.end_episode = kEpisodes;
    batch.threads = 2;
    batch.first_episode = ReplayCheckpoints(*journal, info, kEpisodes, *writer, totals, &o.damaged);
    o.replayed = batch.first_episode;
    CheckpointedSetWriter checkpointed(*writer, *journal, info, kChunk, batch.first_episode,
                                       &totals);
    std::atomic<bool> cancel{false};
    const BatchResult r = RunBatch({es, SolverSettings{}, PredictorSettings{}, batch}, &checkpointed,
        [&](int64_t done, int64_t, const AggregateMetrics&) {
          if (done >= cancel_after) cancel = true;
        },
        &cancel);
    o.cancelled = r.cancelled;
    if (o.cancelled) return o;  // the output is dropped uncommitted, the journal stays
    checkpointed.Finish();
    output->Commit();
    EXPECT_EQ(journal->Remove(), "");
    return o;
  }

  // Committed units (not the manifest or owner, not temporaries) in the journal of `out`.
  int CommittedUnits(const std::string& out) const {
    int n = 0;
    for (const auto& e : fs::directory_iterator(out + ".parts")) {
      const std::string name = e.path().filename().string();
      if (name.rfind("episodes.", 0) == 0 && !IsTemporaryName(name)) ++n;
    }
    return n;
  }

  void SetUp() override {
    ScratchDirTest::SetUp();
    const Outcome clean = RunOnce(Path("clean.h5"), false, kEpisodes + 1);
    ASSERT_FALSE(clean.cancelled);
    clean_ = test::ReadFile(Path("clean.h5"));
    ASSERT_FALSE(clean_.empty());
    // Cancelled after 20 episodes: units 0 and 8 are complete, 16 may be too (episodes in
    // flight when the cancel arrives still finish and are written).
    const Outcome cut = RunOnce(Path("x.h5"), false, 20);
    ASSERT_TRUE(cut.cancelled);
    ASSERT_FALSE(fs::exists(Path("x.h5")));
    ASSERT_GE(CommittedUnits(Path("x.h5")), 2);
    ASSERT_LT(CommittedUnits(Path("x.h5")), kEpisodes / kChunk);
  }

  std::string clean_;  // the uninterrupted run's file
};

TEST_F(CheckpointWriter, AResumeReplaysEveryCommittedUnitToTheSameBytes) {
  const int units = CommittedUnits(Path("x.h5"));
  const Outcome resumed = RunOnce(Path("x.h5"), true, kEpisodes + 1);
  EXPECT_FALSE(resumed.cancelled);
  EXPECT_EQ(resumed.replayed, units * kChunk);
  EXPECT_EQ(resumed.damaged, "");
  EXPECT_TRUE(test::ReadFile(Path("x.h5")) == clean_) << "resumed file differs from a clean run";
  EXPECT_FALSE(fs::exists(Path("x.h5.parts")));
}

TEST_F(CheckpointWriter, AStrayTemporaryAndATruncatedUnitAreRedoneToTheSameBytes) {
  const std::string parts = Path("x.h5.parts");
  // A killed writer's half-written unit beyond the committed ones (the reopened journal
  // deletes it; tests/engine/test_journal.cpp checks that) ...
  const std::string stray = parts + "/episodes.32.h5" + std::string(kTemporaryMarker) + "4000000-0123456789abcdef";
  ASSERT_TRUE(IsTemporaryName(fs::path(stray).filename().string()));
  { std::ofstream(stray, std::ios::binary) << "HDF\x89 half a unit"; }
  // ... and unit 8, committed, then cut to half its size (a damaged disk, a bad copy).
  const fs::path unit8 = parts + "/episodes.8.h5";
  ASSERT_TRUE(fs::exists(unit8));
  fs::resize_file(unit8, fs::file_size(unit8) / 2);

  const Outcome resumed = RunOnce(Path("x.h5"), true, kEpisodes + 1);
  EXPECT_FALSE(resumed.cancelled);
  EXPECT_EQ(resumed.replayed, kChunk) << "only unit 0 is intact";
  EXPECT_THAT(resumed.damaged, HasSubstr("episodes.8"));
  EXPECT_TRUE(test::ReadFile(Path("x.h5")) == clean_) << "resumed file differs from a clean run";
  EXPECT_FALSE(fs::exists(parts));
}

}  // namespace
}  // namespace endocp
