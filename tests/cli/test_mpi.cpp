// The same endocp binary under mpirun (docs/scaling.md): simulate and train on 2 and 3
// ranks (3 splits the work unevenly) against the one-process run, byte for byte; a rank
// killed with SIGKILL, then --resume; ranks that do not share the journal; an error every
// rank meets, printed once. The reference is always the run without mpirun.
#include <signal.h>
#include <unistd.h>

#include <chrono>
#include <filesystem>
#include <fstream>
#include <sstream>
#include <string>
#include <thread>

#include <gmock/gmock.h>
#include <gtest/gtest.h>

#include "tests/scratch.h"
#include "tests/test_sizes.h"

namespace {

using namespace endocp::test;  // Endocp, Run, ReadFile, ScratchDirTest
using ::testing::HasSubstr;
using ::testing::Not;
namespace fs = std::filesystem;

// mpirun for R ranks on this 2-core machine: more ranks than cores (--oversubscribe), no
// binding (TBB in a rank may use every core), and root allowed (CI containers run as root).
// In the ASan stage the ranks keep every ASan and UBSan check but not LeakSanitizer's:
// Open MPI keeps allocations from MPI_Init to exit in components it unloads at
// MPI_Finalize, so their stacks cannot even be named, let alone suppressed. endocp's own
// code is leak-checked by every other test, which runs the same code without MPI.
std::string Mpirun(int ranks) {
  std::string cmd = std::string("ASAN_OPTIONS=\"${ASAN_OPTIONS:-}:detect_leaks=0\" ") +
                    ENDOCP_MPIRUN + " --oversubscribe --bind-to none -np " + std::to_string(ranks);
  if (geteuid() == 0) cmd += " --allow-run-as-root";
  return cmd;
}

// A test-sized protocol: every method, two iterations, a few seconds.
constexpr char kTinyReproduce[] =
    "reproduce --tune-episodes 16 --cal-episodes 20 --iteration-cal 16 --iteration-tune 8 "
    "--test-episodes 8 --train-epochs 2 --train-hidden 6 --train-layers 1 --eps 0.3 "
    "--delta 0.2 --max-iterations 2 --no-progress --no-report ";

class Mpi : public ScratchDirTest {
 protected:
  void SetUp() override {
    ScratchDirTest::SetUp();
    if (std::string(ENDOCP_MPIRUN).empty())
      GTEST_SKIP() << "this build has no MPI (ENDOCP_MPI=OFF or none found): nothing to test";
  }
  CommandResult OnRanks(int ranks, const std::string& args) {
    return endocp::test::Run(Mpirun(ranks) + " " + ENDOCP_BINARY + " " + args);
  }
  std::string Sim(int episodes, const std::string& out) const {
    return "simulate --agents 2 --episodes " + std::to_string(episodes) +
           " --seed 5 --no-progress --checkpoint-episodes 7 --out '" + Path(out) + "'";
  }
  // "episodes.<digits>.h5": a committed unit (a temporary has a suffix after ".h5").
  static bool IsUnitName(const std::string& name) {
    const std::string head = "episodes.", tail = ".h5";
    if (name.size() <= head.size() + tail.size() || name.compare(0, head.size(), head) != 0 ||
        name.compare(name.size() - tail.size(), tail.size(), tail) != 0)
      return false;
    const std::string digits = name.substr(head.size(), name.size() - head.size() - tail.size());
    return digits.find_first_not_of("0123456789") == std::string::npos;
  }
  // The committed units in the journal of `out` (temporary files excluded).
  int Units(const std::string& out) const {
    int n = 0;
    std::error_code ec;
    for (const auto& e : fs::directory_iterator(Path(out) + ".parts", ec)) {
      const std::string name = e.path().filename().string();
      if (IsUnitName(name)) ++n;
    }
    return n;
  }
};

TEST_F(Mpi, SimulateOnTwoAndThreeRanksGivesTheOneProcessFileByteForByte) {
  // 45 episodes in units of 7: 7 units, the last one of 3 episodes; on 3 ranks 2 + 2 + 3.
  ASSERT_EQ(Endocp(Sim(45, "one.h5") + " --threads 2").code, 0);
  const std::string one = ReadFile(Path("one.h5"));
  ASSERT_FALSE(one.empty());
  for (int ranks : {2, 3}) {
    const std::string out = "r" + std::to_string(ranks) + ".h5";
    const CommandResult r = OnRanks(ranks, Sim(45, out) + " --threads 1 --json");
    ASSERT_EQ(r.code, 0) << r.output;
    EXPECT_TRUE(ReadFile(Path(out)) == one) << ranks << " ranks gave other bytes";
    EXPECT_THAT(r.output, HasSubstr("\"ranks\": " + std::to_string(ranks)));
    EXPECT_THAT(r.output, HasSubstr("\"episodes_simulated\": 45"));
    EXPECT_FALSE(fs::exists(Path(out) + ".parts")) << "the journal was left behind";
  }
  // Without --threads the header and the JSON give each rank's thread count, not 0 (the
  // count of a rank with no unit left to simulate was reported).
  const CommandResult table = OnRanks(2, Sim(4, "default_threads.h5"));
  ASSERT_EQ(table.code, 0) << table.output;
  EXPECT_THAT(table.output, Not(HasSubstr(" 0 threads")));
  EXPECT_THAT(table.output, ::testing::ContainsRegex(", [1-9][0-9]* threads? on each of 2 ranks"));
  const CommandResult json = OnRanks(2, Sim(4, "default_threads_json.h5") + " --json");
  ASSERT_EQ(json.code, 0) << json.output;
  EXPECT_THAT(json.output, ::testing::ContainsRegex("\"threads\": [1-9]"));
}

TEST_F(Mpi, SimulateWithAciOnTwoRanksGivesTheOneProcessFileByteForByte) {
  // Each rank's units hold the ACI columns, which rank 0 joins like the others.
  const std::string aci = " --aci --aci-window 20 --aci-cap 2";
  ASSERT_EQ(Endocp(Sim(20, "aci_one.h5") + aci + " --threads 2").code, 0);
  const CommandResult r = OnRanks(2, Sim(20, "aci_two.h5") + aci + " --threads 1");
  ASSERT_EQ(r.code, 0) << r.output;
  EXPECT_THAT(r.output, HasSubstr("aci step misses"));
  EXPECT_TRUE(ReadFile(Path("aci_two.h5")) == ReadFile(Path("aci_one.h5")));
}

TEST_F(Mpi, TrainOnTwoAndThreeRanksGivesTheOneProcessModelByteForByte) {
  ASSERT_EQ(Endocp(Sim(40, "data.h5")).code, 0);
  // Batches of 16 in 8 gradient chunks: 3 ranks take 2, 3 and 3 chunks of each batch.
  const std::string train = "train --data '" + Path("data.h5") +
                            "' --epochs 3 --hidden 12 --layers 1 --no-progress --out ";
  ASSERT_EQ(Endocp(train + "'" + Path("one.h5") + "' --threads 2").code, 0);
  const std::string one = ReadFile(Path("one.h5"));
  ASSERT_FALSE(one.empty());
  for (int ranks : {2, 3}) {
    const std::string out = Path("m" + std::to_string(ranks) + ".h5");
    const CommandResult r = OnRanks(ranks, train + "'" + out + "' --threads 1");
    ASSERT_EQ(r.code, 0) << r.output;
    EXPECT_TRUE(ReadFile(out) == one) << ranks << " ranks gave another model";
  }
}

TEST_F(Mpi, ReproduceOnTwoAndThreeRanksGivesTheOneProcessRunFileByteForByte) {
  // Every set in blocks over the ranks, every training data-parallel (tiny budgets).
  const std::string run = std::string(kTinyReproduce) + "--out ";
  const CommandResult one_run = Endocp(run + "'" + Path("one.h5") + "' --threads 2");
  ASSERT_EQ(one_run.code, 0) << one_run.output;
  const std::string one = ReadFile(Path("one.h5"));
  ASSERT_FALSE(one.empty());
  for (int ranks : {2, 3}) {
    const std::string out = Path("p" + std::to_string(ranks) + ".h5");
    const CommandResult r = OnRanks(ranks, run + "'" + out + "' --threads 1");
    ASSERT_EQ(r.code, 0) << r.output;
    EXPECT_TRUE(ReadFile(out) == one) << ranks << " ranks gave another run file";
    EXPECT_FALSE(fs::exists(out + ".parts")) << "the journal was left behind";
  }
}

TEST_F(Mpi, TwoSeedReproduceOnTwoRanksGivesTheOneProcessRunFileByteForByte) {
  // Every rank runs both seeds alike, each in its journal namespace; rank 0 writes the file.
  const std::string run = std::string(kTinyReproduce) + "--seeds 2,5 --out ";
  const CommandResult one_run = Endocp(run + "'" + Path("one.h5") + "' --threads 2");
  ASSERT_EQ(one_run.code, 0) << one_run.output;
  const std::string one = ReadFile(Path("one.h5"));
  ASSERT_FALSE(one.empty());
  const std::string out = Path("p2.h5");
  const CommandResult r = OnRanks(2, run + "'" + out + "' --threads 1");
  ASSERT_EQ(r.code, 0) << r.output;
  EXPECT_THAT(r.output, HasSubstr("Over 2 seeds"));
  EXPECT_TRUE(ReadFile(out) == one) << "2 ranks gave another multi-seed run file";
  EXPECT_FALSE(fs::exists(out + ".parts")) << "the journal was left behind";
}

// The pid of rank `rank` of the run writing `out`, from the environment mpirun gives it.
pid_t FindRank(int rank, const std::string& out) {
  for (const auto& e : fs::directory_iterator("/proc")) {
    const std::string pid = e.path().filename().string();
    if (pid.find_first_not_of("0123456789") != std::string::npos) continue;
    std::ifstream cmdline(e.path() / "cmdline"), environ(e.path() / "environ");
    const std::string args((std::istreambuf_iterator<char>(cmdline)), {});
    const std::string env((std::istreambuf_iterator<char>(environ)), {});
    if (args.find(out) == std::string::npos || args.find("simulate") == std::string::npos)
      continue;
    if (env.find("OMPI_COMM_WORLD_RANK=" + std::to_string(rank) + '\0') != std::string::npos)
      return static_cast<pid_t>(std::stol(pid));
  }
  return -1;
}

TEST_F(Mpi, AKilledRankStopsTheRunNamingItAndResumeRedoesNoUnit) {
  // 100 units of 7 (40 in sanitizer builds, which run several times slower: the run still
  // cannot finish before the kill lands).
  const int all_units = endocp::test::Sized(100, 40), episodes = 7 * all_units;
  ASSERT_EQ(Endocp(Sim(episodes, "one.h5") + " --threads 2").code, 0);
  const std::string out = Path("run.h5");
  // Rank 1 takes the second half of the units (episodes 350…699 of 700); kill it once its
  // second unit is committed.
  const std::string second_unit =
      "run.h5.parts/episodes." + std::to_string(7 * (all_units / 2) + 7) + ".h5";
  std::thread killer([&] {
    const auto deadline = std::chrono::steady_clock::now() + std::chrono::seconds(300);
    while (std::chrono::steady_clock::now() < deadline) {
      if (fs::exists(Path(second_unit))) {
        const pid_t pid = FindRank(1, out);
        if (pid > 0) kill(pid, SIGKILL);
        return;
      }
      std::this_thread::sleep_for(std::chrono::milliseconds(5));
    }
  });
  const CommandResult killed = OnRanks(2, Sim(episodes, "run.h5") + " --threads 1");
  killer.join();
  ASSERT_NE(killed.code, 0) << "the run finished before rank 1 was killed:\n" << killed.output;
  EXPECT_THAT(killed.output, HasSubstr("rank 1")) << killed.output;
  EXPECT_FALSE(fs::exists(out)) << "a killed run left an output file";
  const int units = Units("run.h5");
  ASSERT_GE(units, 2) << killed.output;
  ASSERT_LT(units, all_units);

  const CommandResult resumed = OnRanks(2, Sim(episodes, "run.h5") + " --threads 1 --resume --json");
  ASSERT_EQ(resumed.code, 0) << resumed.output;
  // Only the missing units were simulated: none twice, none lost (the bytes say so too).
  EXPECT_THAT(resumed.output,
              HasSubstr("\"episodes_simulated\": " + std::to_string(episodes - 7 * units)));
  EXPECT_TRUE(ReadFile(out) == ReadFile(Path("one.h5"))) << "the resumed file differs";
}

TEST_F(Mpi, RanksThatDoNotShareTheJournalAreRefusedAndNothingIsLeft) {
  // Two working directories and a relative --out: each rank sees another "<out>.parts",
  // as ranks on nodes without a shared filesystem would.
  const fs::path a = dir_ / "a", b = dir_ / "b";
  fs::create_directories(a);
  fs::create_directories(b);
  std::string cmd = Mpirun(1) + " -wdir '" + a.string() + "' " + ENDOCP_BINARY +
                    " simulate --episodes 20 --no-progress --out x.h5 : -np 1 -wdir '" +
                    b.string() + "' " + ENDOCP_BINARY +
                    " simulate --episodes 20 --no-progress --out x.h5";
  const CommandResult r = endocp::test::Run(cmd);
  EXPECT_EQ(r.code, 2) << r.output;
  EXPECT_THAT(r.output, HasSubstr("do not share the journal directory"));
  EXPECT_THAT(r.output, HasSubstr("rank(s) 1 of 2"));
  EXPECT_TRUE(fs::is_empty(a)) << "files were left in " << a;
  EXPECT_TRUE(fs::is_empty(b)) << "files were left in " << b;
}

TEST_F(Mpi, AnErrorEveryRankMeetsIsPrintedOnceWithTheUsualExitCode) {
  const CommandResult r = OnRanks(3, "simulate --episodes 0 --no-progress --out '" +
                                         Path("x.h5") + "'");
  EXPECT_EQ(r.code, 2) << r.output;
  int lines = 0;  // "--episodes: expected a value > 0, got 0", once, not once per rank
  std::istringstream in(r.output);
  for (std::string line; std::getline(in, line);)
    if (line.find("--episodes") != std::string::npos && line.find("> 0") != std::string::npos)
      ++lines;
  EXPECT_EQ(lines, 1) << r.output;
}

}  // namespace
