// The merge of shards through the library (engine/shard_merge.h), with the shards written
// by RunBatch as `simulate --episode-range` writes them. The reference is the whole run
// written in one batch: the merged file must have its bytes, whatever the merge's thread
// count. Also run under TSan (scripts/test.sh): the merge compresses on worker threads.
#include <filesystem>
#include <string>
#include <vector>

#include <gtest/gtest.h>

#include "engine/batch.h"
#include "engine/episode_sets.h"
#include "engine/h5_output.h"
#include "engine/shard_merge.h"
#include "tests/scratch.h"

namespace endocp {
namespace {

namespace fs = std::filesystem;
using test::ReadFile;

class ShardMerge : public test::ScratchDirTest {
 protected:
  void SetUp() override {
    ScratchDirTest::SetUp();
    settings_.scenario.num_agents = 2;
    settings_.q.assign(2 * settings_.mpc.horizon, 0.2);
    settings_.seed = 23;
    settings_.max_time = 10.0;
    // Small chunks, so that the 40 episodes fill many of them.
    storage_.chunk_rows = 64;
  }

  // Episodes [begin, end) of a run of kEpisodes, as a shard (or the whole run when
  // begin = 0 and end = kEpisodes and whole is true).
  void Write(const std::string& path, int64_t begin, int64_t end, bool whole, int threads) {
    std::unique_ptr<H5Output> out = H5Output::Create(path, storage_);
    RunProvenance p;
    p.version = "test";
    p.config_text = "[simulate]\nseed = 23\n";
    p.seed = settings_.seed;
    if (!whole) {
      p.shard_begin = begin;
      p.shard_end = end;
      p.shard_run_episodes = kEpisodes;
    }
    out->WriteProvenance(p);
    EpisodeSetInfo info = MakeSetInfo(settings_, "test");
    info.first_episode_index = begin;
    std::unique_ptr<EpisodeSetWriter> set = out->BeginSet("/", info);
    BatchSettings batch;
    batch.end_episode = end;
    batch.first_episode = begin;
    batch.threads = threads;
    RunBatch({settings_, SolverSettings{}, PredictorSettings{}, batch}, set.get());
    set->Finish();
    out->Commit();
  }

  static constexpr int64_t kEpisodes = 40;
  EpisodeSettings settings_;
  H5Settings storage_;
};

TEST_F(ShardMerge, AnyThreadCountGivesTheWholeRunsBytes) {
  Write(Path("whole.h5"), 0, kEpisodes, true, 2);
  Write(Path("b.h5"), 17, kEpisodes, false, 2);
  Write(Path("a.h5"), 0, 17, false, 1);
  const std::string whole = ReadFile(Path("whole.h5"));
  const ShardMergePlan plan = PlanShardMerge({Path("b.h5"), Path("a.h5")});
  ASSERT_EQ(plan.episodes, kEpisodes);
  ASSERT_EQ(plan.shards.size(), 2u);
  EXPECT_EQ(plan.shards[0].path, Path("a.h5"));  // in range order
  EXPECT_EQ(plan.storage.chunk_rows, 64);
  EXPECT_EQ(plan.storage.deflate_level, 4);
  EXPECT_TRUE(plan.storage.checksum);
  for (int threads : {1, 2, 3}) {
    const std::string merged = Path("merged" + std::to_string(threads) + ".h5");
    int64_t last = 0;
    const ShardMergeResult r = MergeShards(
        plan, merged, [&](int64_t done, int64_t) { last = done; }, nullptr, threads);
    EXPECT_FALSE(r.cancelled);
    EXPECT_EQ(r.metrics.episodes, kEpisodes);
    EXPECT_EQ(last, kEpisodes);
    EXPECT_TRUE(ReadFile(merged) == whole) << threads << " threads: not the whole run's bytes";
  }
}

TEST_F(ShardMerge, ACancelledMergeLeavesNothing) {
  Write(Path("a.h5"), 0, 25, false, 2);
  Write(Path("b.h5"), 25, kEpisodes, false, 2);
  const ShardMergePlan plan = PlanShardMerge({Path("a.h5"), Path("b.h5")});
  std::atomic<bool> cancel{false};
  const ShardMergeResult r = MergeShards(
      plan, Path("m.h5"), [&](int64_t done, int64_t) { cancel = done >= 10; }, &cancel, 2);
  EXPECT_TRUE(r.cancelled);
  EXPECT_FALSE(fs::exists(Path("m.h5")));
  for (const auto& e : fs::directory_iterator(dir_))
    EXPECT_TRUE(e.path().filename() == "a.h5" || e.path().filename() == "b.h5")
        << "left behind: " << e.path();
}

TEST_F(ShardMerge, StorageIsReadFromTheFile) {
  storage_.chunk_rows = 100;
  storage_.deflate_level = 0;
  storage_.checksum = false;
  Write(Path("a.h5"), 0, 3, false, 1);
  const H5Settings s = ReadSetStorage(Path("a.h5"), "/");
  EXPECT_EQ(s.chunk_rows, 100);
  EXPECT_EQ(s.deflate_level, 0);
  EXPECT_FALSE(s.checksum);
}

}  // namespace
}  // namespace endocp
