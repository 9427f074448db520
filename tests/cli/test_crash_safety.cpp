// Crash safety as a user meets it: SIGKILL at many moments, Ctrl-C once and twice, and
// --resume afterwards, each compared byte for byte with a clean run. Every interruption
// is timed by the run's own progress (journal units committed, the message the first
// Ctrl-C prints), never by the clock, so a loaded machine changes how long a test takes
// but not what it checks. These tests kill processes and run serially (RUN_SERIAL).
#include <fcntl.h>
#include <poll.h>
#include <sys/stat.h>
#include <sys/wait.h>
#include <unistd.h>

#include <algorithm>
#include <chrono>
#include <csignal>
#include <filesystem>
#include <fstream>
#include <map>
#include <random>
#include <set>
#include <sstream>
#include <string>
#include <thread>
#include <vector>

#include <gmock/gmock.h>
#include <gtest/gtest.h>

#include "common/atomic_file.h"
#include "tests/h5_damage.h"
#include "tests/scratch.h"

namespace {

using namespace endocp::test;  // CommandResult, Endocp, ReadFile, ScratchDirTest
using ::testing::HasSubstr;
namespace fs = std::filesystem;

// Sanitizer builds run endocp 5-10 times slower (about 20 minutes for this program under
// ASan at full size). Their runs keep every test's number of units, so kills still land on
// as many different stages, with fewer episodes in each unit and smaller sets.
#if defined(__SANITIZE_ADDRESS__) || defined(__SANITIZE_THREAD__)
constexpr int kUnit = 10;        // episodes per simulate checkpoint unit
constexpr int kSetDivisor = 2;   // divides the set sizes of the small protocol
constexpr int kTrainData = 40;   // episodes of training data
constexpr int kTrainHidden = 8;  // LSTM width of the train test
constexpr int kStudySeeds = 2;   // seeds of the multi-seed study (a kill in each after the first)
constexpr char kIpoptEpisodeTime[] = "2.5";  // [s] of the second-Ctrl-C test's Ipopt episodes
#else
constexpr int kUnit = 50;
constexpr int kSetDivisor = 1;
constexpr int kTrainData = 100;
constexpr int kTrainHidden = 16;
constexpr int kStudySeeds = 3;
constexpr char kIpoptEpisodeTime[] = "5";
#endif

// `simulate` with `units` checkpoint units of kUnit episodes each.
std::string SimulateUnits(int units, int seed, int threads) {
  return "simulate --episodes " + std::to_string(units * kUnit) + " --seed " +
         std::to_string(seed) + " --checkpoint-episodes " + std::to_string(kUnit) +
         " --threads " + std::to_string(threads) + " --no-progress";
}

// Longest wait for a run to reach a state (generous: a stuck run fails, a slow one waits).
constexpr auto kPatience = std::chrono::seconds(300);

// A running `endocp` whose stdout and stderr arrive on one pipe.
class Child {
 public:
  explicit Child(const std::string& args) {
    int fds[2];
    if (pipe(fds) != 0) return;
    const std::string cmd = "exec " + std::string(ENDOCP_BINARY) + " " + args;
    pid_ = fork();
    if (pid_ == 0) {
      dup2(fds[1], 1);
      dup2(fds[1], 2);
      close(fds[0]);
      close(fds[1]);
      execl("/bin/sh", "sh", "-c", cmd.c_str(), static_cast<char*>(nullptr));
      _exit(127);
    }
    close(fds[1]);
    out_ = fds[0];
    fcntl(out_, F_SETFL, O_NONBLOCK);
  }
  Child(const Child&) = delete;
  Child& operator=(const Child&) = delete;
  ~Child() {
    if (running()) Signal(SIGKILL);
    Wait();
    if (out_ >= 0) close(out_);
  }

  bool started() const { return pid_ > 0; }
  void Signal(int sig) const { kill(pid_, sig); }
  // Whether the process still runs (reaps it, keeping its status, once it has ended).
  bool running() {
    if (done_) return false;
    Drain();
    if (waitpid(pid_, &status_, WNOHANG) == pid_) done_ = true;
    return !done_;
  }
  // Exit code, or 128 + signal.
  int Wait() {
    if (!done_ && pid_ > 0) {
      waitpid(pid_, &status_, 0);
      done_ = true;
    }
    Drain();
    return WIFEXITED(status_) ? WEXITSTATUS(status_) : 128 + WTERMSIG(status_);
  }
  // Waits until the output holds `text` or the process ends; returns whether it appeared.
  bool WaitForOutput(const std::string& text) {
    const auto until = std::chrono::steady_clock::now() + kPatience;
    while (output_.find(text) == std::string::npos && std::chrono::steady_clock::now() < until) {
      if (!running()) return output_.find(text) != std::string::npos;
      pollfd p{out_, POLLIN, 0};
      poll(&p, 1, 5);
    }
    return output_.find(text) != std::string::npos;
  }
  const std::string& output() {
    Drain();
    return output_;
  }

 private:
  void Drain() {
    char buf[4096];
    ssize_t got;
    while (out_ >= 0 && (got = read(out_, buf, sizeof buf)) > 0) output_.append(buf, got);
  }
  pid_t pid_ = -1;
  int out_ = -1;
  int status_ = 0;
  bool done_ = false;
  std::string output_;
};

// What the journal of `out` has committed: each unit file (not the manifest or the owner,
// not a temporary) with its size and modification time, so a rewritten unit (train's
// checkpoint) counts as progress too.
std::set<std::string> Committed(const std::string& out) {
  std::set<std::string> units;
  std::error_code ec;
  for (const auto& e : fs::directory_iterator(out + ".parts", ec)) {
    const std::string name = e.path().filename().string();
    if (name == "manifest.txt" || name == "owner.txt" || endocp::IsTemporaryName(name)) continue;
    struct stat st {};
    if (stat(e.path().c_str(), &st) != 0) continue;
    units.insert(name + ":" + std::to_string(st.st_size) + ":" +
                 std::to_string(st.st_mtim.tv_sec) + "." + std::to_string(st.st_mtim.tv_nsec));
  }
  return units;
}

// Waits until the journal of `out` has changed `changes` times since `before`, or the
// child has ended. Returns whether the child is still running.
bool WaitForUnits(Child& child, const std::string& out, int changes) {
  std::set<std::string> seen = Committed(out);
  int changed = 0;
  const auto until = std::chrono::steady_clock::now() + kPatience;
  while (changed < changes && std::chrono::steady_clock::now() < until) {
    if (!child.running()) return false;
    const std::set<std::string> now = Committed(out);
    if (now != seen) {
      ++changed;
      seen = now;
    }
    std::this_thread::sleep_for(std::chrono::milliseconds(1));
  }
  return child.running();
}

class CrashSafety : public ScratchDirTest {
 protected:
  void ExpectNoTemporaryFiles() const {
    for (const auto& e : fs::recursive_directory_iterator(dir_))
      EXPECT_FALSE(endocp::IsTemporaryName(e.path().filename().string())) << e.path();
  }

  // Runs `args --out out`, SIGKILLs it `kills` times, each time after 1 or 2 more journal
  // units and a random 0-15 ms more (so kills land inside unit writes as well as between
  // them), resuming each time with --resume; the last resume runs to the end. Returns the
  // number of kills that hit a running process.
  int KillNineAndResume(const std::string& args, const std::string& out, uint64_t seed,
                        int kills) {
    std::mt19937_64 rng(seed);
    int done = 0;
    for (int attempt = 0; attempt <= kills; ++attempt) {
      Child child(args + " --out " + out + (attempt > 0 ? " --resume" : ""));
      if (!child.started()) return -1;
      if (attempt < kills) {
        const int units = 1 + static_cast<int>(rng() % 2);
        if (WaitForUnits(child, out, units)) {
          std::this_thread::sleep_for(std::chrono::milliseconds(rng() % 16));
          if (child.running()) {
            child.Signal(SIGKILL);
            EXPECT_EQ(child.Wait(), 128 + SIGKILL);
            ++done;
            continue;
          }
        }
      }
      const int code = child.Wait();
      EXPECT_EQ(code, 0) << "attempt " << attempt << ":\n" << child.output();
      return done;
    }
    return done;
  }
};

TEST_F(CrashSafety, SimulateSurvivesKillNineAndResumesToTheSameBytes) {
  const std::string args = SimulateUnits(20, 11, 2);
  const CommandResult clean = Endocp(args + " --out " + Path("clean.h5"));
  ASSERT_EQ(clean.code, 0) << clean.output;
  // 20 units and at most 2 per attempt: all three kills land on a running process.
  EXPECT_EQ(KillNineAndResume(args, Path("killed.h5"), 11, 3), 3);
  EXPECT_TRUE(ReadFile(Path("clean.h5")) == ReadFile(Path("killed.h5")))
      << "after SIGKILLs the resumed file differs from a clean run";
  EXPECT_FALSE(fs::exists(Path("killed.h5.parts")));
  ExpectNoTemporaryFiles();
}

TEST_F(CrashSafety, TrainSurvivesKillNineAndResumesToTheSameModelFile) {
  ASSERT_EQ(Endocp("simulate --episodes " + std::to_string(kTrainData) +
                   " --seed 3 --no-progress --out " + Path("data.h5")).code, 0);
  const std::string args = "train --data " + Path("data.h5") + " --epochs 12 --hidden " +
                           std::to_string(kTrainHidden) +
                           " --layers 1 --patience 100 --threads 2 --no-progress";
  const CommandResult clean = Endocp(args + " --out " + Path("clean.h5"));
  ASSERT_EQ(clean.code, 0) << clean.output;
  // One checkpoint per epoch: 12 of them, at most 6 used by the kills.
  EXPECT_EQ(KillNineAndResume(args, Path("killed.h5"), 7, 3), 3);
  EXPECT_TRUE(ReadFile(Path("clean.h5")) == ReadFile(Path("killed.h5")))
      << "after SIGKILLs the resumed model file differs from a clean run";
  EXPECT_FALSE(fs::exists(Path("killed.h5.parts")));
  ExpectNoTemporaryFiles();
}

// A small protocol: every set and predictor is a unit, about twenty of them (the same
// number whatever kSetDivisor is).
const std::string kSmallProtocol =
    "reproduce --tune-episodes " + std::to_string(80 / kSetDivisor) + " --cal-episodes " +
    std::to_string(80 / kSetDivisor) + " --iteration-cal " + std::to_string(40 / kSetDivisor) +
    " --iteration-tune " + std::to_string(20 / kSetDivisor) + " --test-episodes " +
    std::to_string(20 / kSetDivisor) +
    " --train-epochs 2 --train-hidden 6 --train-layers 1 --eps 0.3 --delta 0.2 "
    "--max-iterations 2 --no-progress --no-report --threads 2";

TEST_F(CrashSafety, ReproduceSurvivesKillNineAndResumesToTheSameBytes) {
  const std::string args = kSmallProtocol;
  const CommandResult clean = Endocp(args + " --out " + Path("clean.h5"));
  ASSERT_EQ(clean.code, 0) << clean.output;
  // A real run file is recognised and clean; a flipped byte of a predictor's weights in it
  // is found.
  const CommandResult ok = Endocp("verify " + Path("clean.h5"));
  EXPECT_EQ(ok.code, 0) << ok.output;
  EXPECT_THAT(ok.output, HasSubstr("OK (run file, "));
  EXPECT_THAT(ok.output, HasSubstr("checksummed yes)"));
  const std::string weights = "/predictors/bcp/lstm/layer_0/w_input";
  DamageData(Path("clean.h5"), weights, Path("damaged.h5"));
  const CommandResult bad = Endocp("verify " + Path("damaged.h5"));
  EXPECT_EQ(bad.code, 1) << bad.output;
  EXPECT_THAT(bad.output, HasSubstr("'" + weights + "': "));  // compact: in its header
  EXPECT_THAT(bad.output, HasSubstr("checksum mismatch"));
  fs::remove(Path("damaged.h5"));
  EXPECT_EQ(KillNineAndResume(args, Path("killed.h5"), 2026, 3), 3);
  EXPECT_TRUE(ReadFile(Path("clean.h5")) == ReadFile(Path("killed.h5")))
      << "after SIGKILLs the resumed run file differs from a clean run";
  EXPECT_FALSE(fs::exists(Path("killed.h5.parts")));
  ExpectNoTemporaryFiles();
}

// A 3-seed study killed inside seed 2 and again inside seed 3: each resume reads back the
// completed seeds' units from their namespaces (s1., s2.) and the final file is the clean
// run's, byte for byte.
TEST_F(CrashSafety, MultiSeedReproduceResumesPerSeedToTheSameBytes) {
  const std::string args = kSmallProtocol + " --seeds 1-" + std::to_string(kStudySeeds);
  const CommandResult clean = Endocp(args + " --out " + Path("clean.h5"));
  ASSERT_EQ(clean.code, 0) << clean.output;
  const std::string out = Path("killed.h5");
  std::set<std::string> want;  // every seed's namespace of units
  for (int s = 1; s <= kStudySeeds; ++s) want.insert("s" + std::to_string(s));
  for (int s = 2; s <= kStudySeeds; ++s) {
    const std::string seed = "seed " + std::to_string(s) + " (" + std::to_string(s) + " of " +
                             std::to_string(kStudySeeds) + ")";
    Child child(args + " --out " + out + (fs::exists(out + ".parts") ? " --resume" : ""));
    ASSERT_TRUE(child.WaitForOutput(seed)) << child.output();
    ASSERT_TRUE(WaitForUnits(child, out, 1)) << child.output();
    child.Signal(SIGKILL);
    EXPECT_EQ(child.Wait(), 128 + SIGKILL);
  }
  std::set<std::string> namespaces;
  for (const std::string& unit : Committed(out)) namespaces.insert(unit.substr(0, unit.find('.')));
  EXPECT_EQ(namespaces, want);
  const CommandResult resumed = Endocp(args + " --out " + out + " --resume");
  ASSERT_EQ(resumed.code, 0) << resumed.output;
  EXPECT_THAT(resumed.output, HasSubstr("units read back from the interrupted run"));
  EXPECT_TRUE(ReadFile(Path("clean.h5")) == ReadFile(out))
      << "after SIGKILLs the resumed multi-seed run file differs from a clean run";
  EXPECT_FALSE(fs::exists(out + ".parts"));
  ExpectNoTemporaryFiles();
}

TEST_F(CrashSafety, AKilledRunsJournalRefusesOtherOptionsAndANewRun) {
  const std::string args = kSmallProtocol + " --out " + Path("other.h5");
  {
    Child child(args);
    ASSERT_TRUE(WaitForUnits(child, Path("other.h5"), 1)) << child.output();
    child.Signal(SIGKILL);
    child.Wait();
  }
  ASSERT_TRUE(fs::exists(Path("other.h5.parts/manifest.txt")));
  const CommandResult r = Endocp(args + " --seed 5 --resume");
  EXPECT_EQ(r.code, 2) << r.output;
  EXPECT_THAT(r.output, HasSubstr("seed"));
  const CommandResult again = Endocp(args);
  EXPECT_EQ(again.code, 2) << "without --resume an interrupted run's journal must not be reused";
  EXPECT_THAT(again.output, HasSubstr("--resume"));

  // reproduce reads its units back on --resume; a damaged one stops it, naming the unit.
  std::string unit;
  for (const auto& e : fs::directory_iterator(Path("other.h5.parts"))) {
    const std::string name = e.path().filename().string();
    if (name.rfind("set.", 0) == 0 && !endocp::IsTemporaryName(name)) unit = e.path().string();
  }
  ASSERT_FALSE(unit.empty()) << "the first unit of a reproduce run is an episode set";
  const std::string saved = Path("saved_unit.h5");
  fs::copy_file(unit, saved);
  DamageChunk(saved, "/set/state", unit);
  const CommandResult damaged = Endocp(args + " --resume");
  EXPECT_EQ(damaged.code, 1) << damaged.output;
  EXPECT_THAT(damaged.output, HasSubstr(unit + ": dataset '/set/state': checksum mismatch"));
}

// The message the first Ctrl-C prints (tools/endocp/main.cpp).
constexpr char kFirstInterrupt[] = "signal again to abort";
// What the clean stop prints once the episodes in flight are written.
constexpr char kResumeHint[] = "add --resume";

// SIGTERM (a scheduler's, a `kill`) stops a run exactly as Ctrl-C does.
TEST_F(CrashSafety, CtrlCStopsCleanlyAndResumeGivesTheSameBytes) {
  const std::string args = SimulateUnits(12, 12, 2);
  const CommandResult clean = Endocp(args + " --out " + Path("clean.h5"));
  ASSERT_EQ(clean.code, 0) << clean.output;
  for (const int sig : {SIGINT, SIGTERM}) {
    SCOPED_TRACE(sig == SIGINT ? "SIGINT" : "SIGTERM");
    {
      Child child(args + " --out " + Path("int.h5"));
      ASSERT_TRUE(WaitForUnits(child, Path("int.h5"), 3)) << child.output();
      child.Signal(sig);
      EXPECT_EQ(child.Wait(), 130) << child.output();
      EXPECT_THAT(child.output(), HasSubstr(kResumeHint));
    }
    // No output and no temporary file; the completed checkpoints stay for --resume.
    EXPECT_FALSE(fs::exists(Path("int.h5")));
    EXPECT_TRUE(fs::exists(Path("int.h5.parts/manifest.txt")));
    ExpectNoTemporaryFiles();
    const CommandResult resumed = Endocp(args + " --out " + Path("int.h5") + " --resume");
    ASSERT_EQ(resumed.code, 0) << resumed.output;
    EXPECT_TRUE(ReadFile(Path("clean.h5")) == ReadFile(Path("int.h5")));
    EXPECT_FALSE(fs::exists(Path("int.h5.parts")));
    fs::remove(Path("int.h5"));
  }
}

// A unit damaged on disk is never replayed into the output: the resume names the unit and
// the dataset whose checksum failed, simulates that unit (and those after it) again, and
// ends with the bytes of a clean run. A resume that changes --no-checksum is refused like
// any changed option.
TEST_F(CrashSafety, ADamagedUnitIsReportedAndSimulatedAgainOnResume) {
  const int episodes = 12 * kUnit;  // 12 units (600 episodes; 120 in sanitizer builds)
  const std::string args = "simulate --episodes " + std::to_string(episodes) +
                           " --seed 14 --checkpoint-episodes " + std::to_string(kUnit) +
                           " --threads 2 --no-progress";
  const CommandResult clean = Endocp(args + " --out " + Path("clean.h5"));
  ASSERT_EQ(clean.code, 0) << clean.output;
  const std::string out = Path("int.h5");
  {
    Child child(args + " --out " + out);
    ASSERT_TRUE(WaitForUnits(child, out, 2)) << child.output();
    child.Signal(SIGINT);
    ASSERT_EQ(child.Wait(), 130) << child.output();
  }
  const CommandResult changed = Endocp(args + " --out " + out + " --resume --no-checksum");
  EXPECT_EQ(changed.code, 2) << changed.output;
  EXPECT_THAT(changed.output, HasSubstr("no-checksum"));

  const std::string unit = out + ".parts/episodes.0.h5";
  ASSERT_TRUE(fs::exists(unit));
  const std::string saved = Path("unit0.h5");
  fs::copy_file(unit, saved);
  DamageChunk(saved, "/state", unit);
  const CommandResult damaged = Endocp(args + " --out " + out + " --resume");
  ASSERT_EQ(damaged.code, 0) << damaged.output;
  EXPECT_THAT(damaged.output, HasSubstr(unit + ": dataset '/state': checksum mismatch"));
  EXPECT_THAT(damaged.output, HasSubstr("simulated again"));
  EXPECT_THAT(damaged.output,
              HasSubstr("resuming: 0 of " + std::to_string(episodes) + " episodes"));
  EXPECT_TRUE(ReadFile(Path("clean.h5")) == ReadFile(out));
  ExpectNoTemporaryFiles();
}

// Ipopt episodes of 5 s (50 steps, two agents) take about half a second, so the clean stop
// after the first Ctrl-C is still waiting for them when the second arrives: the second
// must end the process at once, without the clean stop's message, and the journal must
// still resume to the same bytes. (At the default 30 s an episode takes 3-7 s and this
// test over a minute; one thread keeps the Ipopt lock from being handed over.) Sanitizer
// builds, several times slower, run episodes of 2.5 s, which take longer still.
TEST_F(CrashSafety, SecondCtrlCExitsAtOnceAndTheRunStillResumes) {
  const std::string args = std::string("simulate --solver ipopt --episodes 4 --max-time ") +
                           kIpoptEpisodeTime +
                           " --seed 13 --checkpoint-episodes 1 --threads 1 --no-progress";
  const CommandResult clean = Endocp(args + " --out " + Path("clean.h5"));
  ASSERT_EQ(clean.code, 0) << clean.output;
  {
    Child child(args + " --out " + Path("int.h5"));
    ASSERT_TRUE(WaitForUnits(child, Path("int.h5"), 1)) << child.output();
    child.Signal(SIGINT);
    ASSERT_TRUE(child.WaitForOutput(kFirstInterrupt)) << child.output();
    child.Signal(SIGINT);
    EXPECT_EQ(child.Wait(), 130) << child.output();
    EXPECT_THAT(child.output(), ::testing::Not(HasSubstr(kResumeHint)))
        << "the second Ctrl-C must not wait for the clean stop";
  }
  EXPECT_FALSE(fs::exists(Path("int.h5")));
  const CommandResult resumed = Endocp(args + " --out " + Path("int.h5") + " --resume");
  ASSERT_EQ(resumed.code, 0) << resumed.output;
  EXPECT_TRUE(ReadFile(Path("clean.h5")) == ReadFile(Path("int.h5")));
  ExpectNoTemporaryFiles();
}

// One writer per output: a second run and a --resume started while the first works are
// refused at once, naming the owner, and the first run then completes untouched.
TEST_F(CrashSafety, ASecondRunOrAResumeOfALiveRunIsRefused) {
  const std::string args =
      "simulate --episodes 300 --seed 14 --checkpoint-episodes 50 --threads 1 --no-progress";
  const CommandResult clean = Endocp(args + " --out " + Path("clean.h5"));
  ASSERT_EQ(clean.code, 0) << clean.output;
  Child owner(args + " --out " + Path("x.h5"));
  ASSERT_TRUE(WaitForUnits(owner, Path("x.h5"), 1)) << owner.output();
  char host[256] = {};
  gethostname(host, sizeof host - 1);
  for (const char* extra : {"", " --resume"}) {
    const CommandResult second = Endocp(args + " --out " + Path("x.h5") + extra);
    EXPECT_EQ(second.code, 2) << extra << ": " << second.output;
    EXPECT_THAT(second.output, HasSubstr("another endocp run")) << extra;
    EXPECT_THAT(second.output, HasSubstr(std::string("on host ") + host)) << extra;
  }
  EXPECT_EQ(owner.Wait(), 0) << owner.output();
  EXPECT_TRUE(ReadFile(Path("clean.h5")) == ReadFile(Path("x.h5")));
  ExpectNoTemporaryFiles();
}

// Started in the same instant (twice), exactly one of two runs of one output works; the other is
// refused with the owner's name, whichever side of the journal's creation it lands on.
TEST_F(CrashSafety, TwoRunsStartedTogetherGiveOneWriter) {
  const std::string args =
      "simulate --episodes 200 --seed 15 --checkpoint-episodes 50 --threads 1 --no-progress --out " +
      Path("x.h5");
  for (int round = 0; round < 2; ++round) {
    Child a(args), b(args);
    const int ca = a.Wait(), cb = b.Wait();
    EXPECT_EQ(std::min(ca, cb), 0) << a.output() << b.output();
    EXPECT_EQ(std::max(ca, cb), 2) << a.output() << b.output();
    EXPECT_THAT((ca == 2 ? a : b).output(), HasSubstr("another endocp run"));
    EXPECT_FALSE(fs::exists(Path("x.h5.parts")));
    fs::remove(Path("x.h5"));
  }
  ExpectNoTemporaryFiles();
}

// Write failures: a file-size limit (RLIMIT_FSIZE with SIGXFSZ ignored, so a write past it
// fails with EFBIG as a full disk fails with ENOSPC) placed, from a clean run's file sizes,
// so that it hits one chosen file: the final file, a later unit, the first unit, a model
// file, a reproduce run file and one of its units. Each must end with one message naming
// that file and the cause, exit 1, no signal, no temporary file; then --resume without the
// limit must complete to the bytes of the clean run.
class WriteLimit : public CrashSafety {
 protected:
  // Runs `args --out out` with every file limited to `bytes` and checks the failure
  // against `file`, the path the message must name.
  void ExpectFailureOn(const std::string& args, const std::string& out, int64_t bytes,
                       const std::string& file) {
    SCOPED_TRACE(file + " at " + std::to_string(bytes) + " bytes");
    const CommandResult r = endocp::test::Run("trap '' XFSZ; exec prlimit --fsize=" +
                                              std::to_string(bytes) + " " + ENDOCP_BINARY + " " +
                                              args + " --out " + out);
    EXPECT_EQ(r.code, 1) << r.output;
    const std::string message = "failed: cannot write '" + file + "'";
    const size_t at = r.output.find(message);
    EXPECT_NE(at, std::string::npos) << r.output;
    EXPECT_EQ(r.output.find("failed:", at + message.size()), std::string::npos)
        << "one message, not several:\n" << r.output;
    EXPECT_THAT(r.output, HasSubstr("the file is too large"));
    EXPECT_THAT(r.output, HasSubstr("--resume"));
    EXPECT_THAT(r.output, ::testing::Not(HasSubstr("HDF5-DIAG")));
    ExpectNoTemporaryFiles();
  }
  // --resume without the limit; the result must be the clean run's bytes.
  void ExpectResumeGives(const std::string& args, const std::string& out,
                         const std::string& clean) {
    const CommandResult r = Endocp(args + " --out " + out + " --resume");
    ASSERT_EQ(r.code, 0) << r.output;
    EXPECT_TRUE(ReadFile(out) == ReadFile(clean)) << out << " differs from a clean run";
    EXPECT_FALSE(fs::exists(out + ".parts"));
    ExpectNoTemporaryFiles();
    fs::remove(out);
  }
  static int64_t Size(const std::string& path) { return static_cast<int64_t>(fs::file_size(path)); }
  // The sizes of the committed units in `out`.parts/, by file name.
  static std::map<std::string, int64_t> UnitSizes(const std::string& out) {
    std::map<std::string, int64_t> sizes;
    for (const auto& e : fs::directory_iterator(out + ".parts")) {
      const std::string name = e.path().filename().string();
      if (name != "manifest.txt" && name != "owner.txt" && !endocp::IsTemporaryName(name))
        sizes[name] = Size(e.path().string());
    }
    return sizes;
  }
};

TEST_F(WriteLimit, SimulateFinalFileLaterUnitAndFirstUnit) {
  // Four units of 50 episodes; with this seed the first is smaller than the second (its
  // episodes are shorter), so a limit between them passes unit 0 and stops unit 50.
  const std::string args =
      "simulate --episodes 200 --seed 17 --checkpoint-episodes 50 --threads 2 --no-progress";
  const std::string out = Path("x.h5");
  ASSERT_EQ(Endocp(args + " --out " + Path("clean.h5")).code, 0);
  // The final file, one byte short: every unit is committed first.
  ExpectFailureOn(args, out, Size(Path("clean.h5")) - 1, out);
  const std::map<std::string, int64_t> units = UnitSizes(out);
  ASSERT_EQ(units.size(), 4u);
  const int64_t first = units.at("episodes.0.h5"), second = units.at("episodes.50.h5");
  ExpectResumeGives(args, out, Path("clean.h5"));
  // A later unit.
  ASSERT_LT(first, second) << "the seed no longer gives a first unit smaller than the second";
  ExpectFailureOn(args, out, (first + second) / 2, out + ".parts/episodes.50.h5");
  EXPECT_EQ(UnitSizes(out).size(), 1u) << "unit 0 and only it is committed";
  ExpectResumeGives(args, out, Path("clean.h5"));
  // The first unit: nothing is committed.
  ExpectFailureOn(args, out, first / 2, out + ".parts/episodes.0.h5");
  EXPECT_TRUE(UnitSizes(out).empty());
  ExpectResumeGives(args, out, Path("clean.h5"));
}

// A limit of 100 bytes stops the journal's start itself (its manifest holds the whole
// configuration): exit 1 as for every refused write, and nothing is left, neither the
// journal nor its temporary directory (which had stayed forever, with exit 2).
TEST_F(WriteLimit, AJournalThatCannotStartLeavesNothing) {
  for (const std::string& args : {std::string("simulate --episodes 20 --no-progress"),
                                  std::string("reproduce --no-progress --no-report")}) {
    const CommandResult r = endocp::test::Run("trap '' XFSZ; exec prlimit --fsize=100 " +
                                              std::string(ENDOCP_BINARY) + " " + args +
                                              " --out " + Path("x.h5"));
    EXPECT_EQ(r.code, 1) << args << "\n" << r.output;
    EXPECT_THAT(r.output, HasSubstr("the file is too large")) << r.output;
    for (const auto& e : fs::directory_iterator(dir_)) ADD_FAILURE() << "left behind: " << e.path();
    fs::remove_all(Path("x.h5.parts"));
  }
}

TEST_F(WriteLimit, TrainModelFile) {
  ASSERT_EQ(Endocp("simulate --episodes 100 --seed 3 --no-progress --out " + Path("data.h5")).code, 0);
  // Three layers of one unit: the model file (a group and three datasets per layer) is
  // larger than the training checkpoint (flat vectors), so a limit just below the model's
  // size lets every checkpoint through and stops the model file.
  const std::string args = "train --data " + Path("data.h5") +
                           " --epochs 2 --hidden 1 --layers 3 --patience 100 --threads 2 "
                           "--no-progress";
  const std::string out = Path("model.h5");
  ASSERT_EQ(Endocp(args + " --out " + Path("clean.h5")).code, 0);
  ExpectFailureOn(args, out, Size(Path("clean.h5")) - 1, out);
  EXPECT_EQ(UnitSizes(out).count("checkpoint.h5"), 1u);
  ExpectResumeGives(args, out, Path("clean.h5"));
}

TEST_F(WriteLimit, ReproduceRunFileAndAUnit) {
  const std::string args = kSmallProtocol;
  const std::string out = Path("run.h5");
  ASSERT_EQ(Endocp(args + " --out " + Path("clean.h5")).code, 0);
  // The run file, one byte short: it is assembled from the committed units at the end.
  ExpectFailureOn(args, out, Size(Path("clean.h5")) - 1, out);
  const std::map<std::string, int64_t> units = UnitSizes(out);
  ASSERT_GE(units.size(), 10u);
  ExpectResumeGives(args, out, Path("clean.h5"));
  // The largest unit, one byte short: it alone fails, whatever was committed before it.
  const auto largest = std::max_element(units.begin(), units.end(), [](const auto& a, const auto& b) {
    return a.second < b.second;
  });
  ExpectFailureOn(args, out, largest->second - 1, out + ".parts/" + largest->first);
  ExpectResumeGives(args, out, Path("clean.h5"));
}

TEST_F(CrashSafety, AnExistingOutputSurvivesAnInterruptedRun) {
  const std::string first = "simulate --episodes 50 --seed 1 --no-progress --out " + Path("x.h5");
  ASSERT_EQ(Endocp(first).code, 0);
  const std::string before = ReadFile(Path("x.h5"));
  ASSERT_FALSE(before.empty());
  for (int sig : {SIGINT, SIGKILL}) {
    Child child(SimulateUnits(12, 2, 2) + " --out " + Path("x.h5"));
    ASSERT_TRUE(WaitForUnits(child, Path("x.h5"), 2)) << child.output();
    child.Signal(sig);
    child.Wait();
    EXPECT_TRUE(ReadFile(Path("x.h5")) == before) << "signal " << sig << " damaged the old output";
    fs::remove_all(Path("x.h5.parts"));
    for (const auto& e : fs::directory_iterator(dir_))
      if (endocp::IsTemporaryName(e.path().filename().string())) fs::remove(e.path());
  }
}

}  // namespace
