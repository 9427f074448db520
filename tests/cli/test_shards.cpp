// Sharded runs as a job array makes them: `simulate --episode-range A:B` on different
// thread counts, `merge` in any order, and `calibrate` / `train` reading the shards as one
// set. The reference for every shard promise is the whole run on one machine: its file (the
// merge must give its bytes), its episodes (a shard's must be the same, index by index),
// its q and its model.
#include <filesystem>
#include <memory>
#include <string>
#include <vector>

#include <gmock/gmock.h>
#include <gtest/gtest.h>

#include "engine/episode_record.h"
#include "engine/episode_set_reader.h"
#include "predictors/lstm_model.h"
#include "tests/scratch.h"

namespace {

using namespace endocp;
using namespace endocp::test;  // Endocp, ReadFile, ScratchDirTest
using ::testing::HasSubstr;
namespace fs = std::filesystem;

constexpr int kEpisodes = 45;
const std::string kRun = "simulate --agents 2 --episodes 45 --no-progress "
                         "--checkpoint-episodes 7";

class Shards : public ScratchDirTest {
 protected:
  // The whole run at 2 threads, and the shards [0, 10) at 1 thread, [10, 31) at 2 and
  // [31, 45) at 1, once per test program (the files are only read).
  static void SetUpTestSuite() {
    dir_s_ = fs::temp_directory_path() / ("endocp_shards_" + std::to_string(getpid()));
    fs::remove_all(dir_s_);
    fs::create_directories(dir_s_);
    Simulate("--threads 2 --out '" + S("whole.h5") + "'");
    Simulate("--threads 1 --episode-range 0:10 --out '" + S("s0.h5") + "'");
    Simulate("--threads 2 --episode-range 10:31 --out '" + S("s1.h5") + "'");
    Simulate("--threads 1 --episode-range 31: --out '" + S("s2.h5") + "'");
  }
  static void TearDownTestSuite() { fs::remove_all(dir_s_); }
  // A failed simulate in SetUpTestSuite fails every test.
  void SetUp() override {
    ScratchDirTest::SetUp();
    ASSERT_TRUE(setup_error_.empty()) << setup_error_;
  }
  static std::string S(const std::string& name) { return (dir_s_ / name).string(); }
  // No ASSERT here: one in SetUpTestSuite would skip the tests, not fail them.
  static bool Simulate(const std::string& args, int seed = 11) {
    const CommandResult r = Endocp(kRun + " --seed " + std::to_string(seed) + " " + args);
    if (r.code != 0) setup_error_ += "simulate " + args + " failed:\n" + r.output;
    return r.code == 0;
  }
  static std::string Quoted(const std::vector<std::string>& names) {
    std::string s;
    for (const std::string& n : names) s += " '" + S(n) + "'";
    return s;
  }
  // The merge of `shards` into Path("merged.h5").
  CommandResult Merge(const std::vector<std::string>& shards) {
    return Endocp("merge --no-progress" + Quoted(shards) + " --out '" + Path("merged.h5") + "'");
  }
  // The scratch directory holds nothing (no merged file, no temporary).
  void ExpectNothingWritten() {
    EXPECT_TRUE(fs::is_empty(dir_)) << "the refused merge left files in " << dir_;
  }
  static fs::path dir_s_;
  static std::string setup_error_;
};
fs::path Shards::dir_s_;
std::string Shards::setup_error_;

TEST_F(Shards, MergedInAnyOrderTheyGiveTheWholeRunsFileByteForByte) {
  const std::string whole = ReadFile(S("whole.h5"));
  ASSERT_FALSE(whole.empty());
  for (const std::vector<std::string>& order :
       {std::vector<std::string>{"s0.h5", "s1.h5", "s2.h5"}, {"s2.h5", "s0.h5", "s1.h5"}}) {
    const CommandResult r = Merge(order);
    ASSERT_EQ(r.code, 0) << r.output;
    EXPECT_THAT(r.output, HasSubstr("45 episodes from 3 shards"));
    EXPECT_TRUE(ReadFile(Path("merged.h5")) == whole)
        << "merging " << order[0] << ", " << order[1] << ", " << order[2]
        << " does not give the bytes of the whole run";
    fs::remove(Path("merged.h5"));
  }
  ExpectNothingWritten();  // and no temporary left behind
}

TEST_F(Shards, AShardHoldsTheWholeRunsEpisodesUnderTheirGlobalIndices) {
  const RunProvenance p = ReadRunProvenance(S("s1.h5"));
  EXPECT_TRUE(p.is_shard());
  EXPECT_EQ(p.shard_begin, 10);
  EXPECT_EQ(p.shard_end, 31);
  EXPECT_EQ(p.shard_run_episodes, kEpisodes);
  EXPECT_FALSE(ReadRunProvenance(S("whole.h5")).is_shard());
  // The stored configuration is the whole run's: the range is not a config key.
  EXPECT_EQ(p.config_text, ReadRunProvenance(S("whole.h5")).config_text);

  const auto shard = EpisodeSetReader::Open(S("s1.h5"));
  const auto whole = EpisodeSetReader::Open(S("whole.h5"));
  ASSERT_EQ(shard->summary().num_episodes, 21);
  EpisodeRecord a, b;
  for (int64_t e = 0; e < 21; ++e) {
    shard->ReadEpisode(e, a);
    whole->ReadEpisode(10 + e, b);
    EXPECT_EQ(a.episode_index, 10 + e);
    ASSERT_EQ(a.num_rows, b.num_rows) << "episode " << 10 + e;
    const size_t n = static_cast<size_t>(a.num_rows) * a.num_agents * 4;
    EXPECT_TRUE(std::equal(a.state.begin(), a.state.begin() + n, b.state.begin()))
        << "episode " << 10 + e << " has other states in the shard than in the whole run";
  }
}

TEST_F(Shards, MergeRefusesABadSetNamingTheShardsAndWritesNothing) {
  ASSERT_TRUE(Simulate("--threads 2 --episode-range 5:20 --out '" + S("overlap.h5") + "'"))
      << setup_error_;
  ASSERT_TRUE(Simulate("--threads 2 --episode-range 10:31 --out '" + S("seed12.h5") + "'", 12))
      << setup_error_;
  ASSERT_TRUE(Simulate("--threads 2 --episode-range 10:31 --deflate 1 --out '" +
                       S("deflate1.h5") + "'"))
      << setup_error_;
  struct Case {
    std::vector<std::string> shards;
    std::vector<std::string> message;  // parts the error must contain
  };
  const std::vector<Case> cases = {
      {{"s0.h5", "s2.h5"}, {"episodes [10, 31) are in no shard", "s0.h5", "s2.h5"}},
      {{"s1.h5", "s2.h5"}, {"episodes [0, 10) are in no shard", "s1.h5"}},
      {{"s0.h5", "s1.h5"}, {"episodes [31, 45) are in no shard", "s1.h5"}},
      {{"s0.h5", "overlap.h5", "s1.h5", "s2.h5"},
       {"overlap in episodes [5, 10)", "s0.h5", "overlap.h5"}},
      {{"s0.h5", "seed12.h5", "s2.h5"},
       {"not shards of one run", "seed12.h5", "seed = 11", "seed = 12"}},
      {{"s0.h5", "deflate1.h5", "s2.h5"}, {"not shards of one run", "deflate1.h5"}},
      {{"s0.h5", "s1.h5", "s1.h5", "s2.h5"}, {"s1.h5 is given twice"}},
  };
  for (const Case& c : cases) {
    const CommandResult r = Merge(c.shards);
    EXPECT_EQ(r.code, 2) << r.output;
    EXPECT_THAT(r.output, HasSubstr("nothing written"));
    for (const std::string& part : c.message) EXPECT_THAT(r.output, HasSubstr(part));
    ExpectNothingWritten();
  }
}

TEST_F(Shards, AnEpisodeRangeOutsideTheRunIsRefused) {
  for (const char* range : {"40:50", "45:", "7:7", "x:3", "12"}) {
    const CommandResult r =
        Endocp(kRun + " --seed 11 --episode-range " + range + " --out '" + Path("bad.h5") + "'");
    EXPECT_EQ(r.code, 2) << range << ": " << r.output;
    EXPECT_THAT(r.output, HasSubstr("--episode-range")) << range;
    EXPECT_FALSE(fs::exists(Path("bad.h5")));
  }
}

TEST_F(Shards, CalibrateReadsTheShardsAsTheMergedFile) {
  const CommandResult whole = Endocp("calibrate --json --eps 0.2 --delta 0.1 --in '" +
                                     S("whole.h5") + "'");
  ASSERT_EQ(whole.code, 0) << whole.output;
  const CommandResult shards =
      Endocp("calibrate --json --eps 0.2 --delta 0.1 --in" + Quoted({"s0.h5", "s1.h5", "s2.h5"}));
  ASSERT_EQ(shards.code, 0) << shards.output;
  EXPECT_THAT(whole.output, HasSubstr("\"K\": 45"));
  // The documents differ only in the `in` list.
  const auto radii = [](const std::string& doc) { return doc.substr(0, doc.find("\"in\"")); };
  EXPECT_THAT(shards.output, HasSubstr("s2.h5"));
  EXPECT_EQ(radii(shards.output), radii(whole.output));
  // The order matters only as it would in a merged file: q is an order statistic, the same.
  const CommandResult two = Endocp("calibrate --json --eps 0.2 --delta 0.1 --in '" + S("s0.h5") +
                                   "' --in '" + S("s1.h5") + "'");
  ASSERT_EQ(two.code, 0) << two.output;
  EXPECT_THAT(two.output, HasSubstr("\"K\": 31"));
  EXPECT_NE(two.output.substr(0, two.output.find("\"in\"")), radii(whole.output));
}

TEST_F(Shards, TrainReadsTheShardsAsTheMergedFile) {
  // Ranges that cross the shards' boundaries.
  const std::string args = " --episodes 4:36 --test-episodes 36: --layers 1 --hidden 8 "
                           "--epochs 2 --no-progress --out ";
  const CommandResult whole = Endocp("train --data '" + S("whole.h5") + "'" + args + "'" +
                                     Path("whole.lstm.h5") + "'");
  ASSERT_EQ(whole.code, 0) << whole.output;
  const CommandResult shards = Endocp("train --data" + Quoted({"s0.h5", "s1.h5", "s2.h5"}) +
                                      args + "'" + Path("shards.lstm.h5") + "'");
  ASSERT_EQ(shards.code, 0) << shards.output;
  const auto a = LoadLstmModel(Path("whole.lstm.h5"));
  const auto b = LoadLstmModel(Path("shards.lstm.h5"));
  ASSERT_EQ(a->num_params(), b->num_params());
  EXPECT_TRUE(a->params() == b->params()) << "the shards trained other weights than the whole run";
  // The validation and held-out tables are the same.
  const auto table = [](const std::string& out) { return out.substr(out.find("Validation")); };
  EXPECT_EQ(table(shards.output), table(whole.output));
}

}  // namespace
