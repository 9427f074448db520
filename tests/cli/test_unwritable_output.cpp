// Outputs endocp must never write: paths nobody can write, and paths an attacker prepared.
//
// An output path nobody can write, root included (CI runs as root, for whom a chmod'ed
// directory is writable): /sys refuses every new file (EPERM or EACCES) and /proc has no
// such entry (ENOENT), whoever asks. Each command must exit 2 before any work, with one
// error line that names the output and says its directory is not writable.
#include <sys/stat.h>
#include <unistd.h>

#include <cstdint>
#include <filesystem>
#include <fstream>
#include <sstream>
#include <string>
#include <utility>
#include <vector>

#include <gmock/gmock.h>
#include <gtest/gtest.h>

#include "tests/scratch.h"

namespace {

using namespace endocp::test;  // CommandResult, Endocp, ReadFile, ScratchDirTest
using ::testing::HasSubstr;
namespace fs = std::filesystem;

// The lines of `text` that hold "error".
int ErrorLines(const std::string& text) {
  std::istringstream in(text);
  int n = 0;
  for (std::string line; std::getline(in, line);) n += line.find("error") != std::string::npos;
  return n;
}

class UnwritableOutput : public ScratchDirTest {};

TEST_F(UnwritableOutput, EveryCommandNamesTheOutputAndExitsTwoEvenForRoot) {
  ASSERT_EQ(Endocp("simulate --episodes 5 --seed 1 --no-progress --out " + Path("data.h5")).code, 0);
  const std::string commands[] = {
      "simulate --episodes 5 --no-progress",
      "train --data " + Path("data.h5") + " --epochs 1 --hidden 4 --layers 1 --no-progress",
      "reproduce --no-progress --no-report",
      "merge " + Path("data.h5") + " --no-progress",
  };
  for (const std::string dir : {"/sys", "/proc"}) {
    const std::string out = dir + "/endocp-test-output.h5";
    for (const std::string& command : commands) {
      const CommandResult r = Endocp(command + " --out " + out);
      EXPECT_EQ(r.code, 2) << command << " --out " << out << ":\n" << r.output;
      EXPECT_THAT(r.output, HasSubstr("'" + out + "' cannot be written")) << r.output;
      EXPECT_THAT(r.output, HasSubstr("directory '" + dir + "' is not writable")) << r.output;
      EXPECT_EQ(ErrorLines(r.output), 1) << r.output;
      EXPECT_FALSE(fs::exists(out));
    }
  }
}

// Issue 29's filesystem attacks, each as a user (or an attacker sharing the output's
// folder) meets it. CI runs as root, for whom none of these is stopped by permissions.
class OutputSafety : public ScratchDirTest {
 protected:
  void SetUp() override {
    ScratchDirTest::SetUp();
    ASSERT_EQ(Endocp("simulate --episodes 6 --seed 1 --no-progress --quiet --out " + Path("data.h5")).code, 0);
  }
  // The commands that write an --out, each as small as it gets.
  std::vector<std::string> Writers() const {
    return {"simulate --episodes 5 --no-progress",
            "train --data " + Path("data.h5") + " --epochs 1 --hidden 4 --layers 1 --no-progress",
            "reproduce --no-progress --no-report",
            "merge " + Path("data.h5") + " --no-progress"};
  }
};

// `--out /dev/null` had replaced /dev/null with a regular file for the whole machine; a
// FIFO, a directory and a link fare alike. Each is refused before any work, exit 2, naming
// it, and is left as it was: no journal directory, no temporary.
TEST_F(OutputSafety, AFifoADirectoryOrALinkAsOutIsRefusedBeforeAnyWork) {
  ASSERT_EQ(mkfifo(Path("fifo").c_str(), 0600), 0);
  fs::create_directory(Path("adir"));
  { std::ofstream(Path("target.h5")) << "the link's target"; }
  fs::create_symlink(Path("target.h5"), Path("link.h5"));
  const std::pair<std::string, std::string> outs[] = {
      {"fifo", "is a FIFO"}, {"adir", "is a directory"}, {"link.h5", "is a symbolic link"}};
  for (const std::string& command : Writers()) {
    for (const auto& [name, kind] : outs) {
      const CommandResult r = Endocp(command + " --out " + Path(name));
      EXPECT_EQ(r.code, 2) << command << " --out " << name << ":\n" << r.output;
      EXPECT_THAT(r.output, HasSubstr("'" + Path(name) + "' exists and " + kind)) << r.output;
      EXPECT_EQ(ErrorLines(r.output), 1) << r.output;
      EXPECT_FALSE(fs::exists(Path(name) + ".parts")) << command << " " << name;
    }
  }
  struct stat st {};
  ASSERT_EQ(lstat(Path("fifo").c_str(), &st), 0);
  EXPECT_TRUE(S_ISFIFO(st.st_mode));
  EXPECT_TRUE(fs::is_directory(Path("adir")) && fs::is_empty(Path("adir")));
  EXPECT_TRUE(fs::is_symlink(Path("link.h5")));
  EXPECT_EQ(ReadFile(Path("target.h5")), "the link's target");
  for (const auto& e : fs::directory_iterator(dir_))
    EXPECT_EQ(e.path().filename().string().find(".tmp-"), std::string::npos) << e.path();
}

// An attacker who can write to the output's folder plants links under the temporary names
// the next processes would use ("<out>.tmp-<pid>", "<out>.parts.tmp-<pid>"): endocp had
// written the victim through one and left the output a link to it.
TEST_F(OutputSafety, PlantedTemporaryLinksAreNeverFollowed) {
  const std::string victim = Path("victim");
  { std::ofstream(victim) << "the victim's bytes"; }
  const std::string out = Path("x.h5");
  for (int p = getpid() + 1; p <= getpid() + 400; ++p) {
    fs::create_symlink(victim, out + ".tmp-" + std::to_string(p));
    fs::create_symlink(victim, out + ".parts.tmp-" + std::to_string(p));
  }
  const CommandResult r = Endocp("simulate --episodes 20 --seed 3 --checkpoint-episodes 5 "
                                 "--no-progress --quiet --out " + out);
  ASSERT_EQ(r.code, 0) << r.output;
  EXPECT_EQ(ReadFile(victim), "the victim's bytes");
  EXPECT_TRUE(fs::is_regular_file(fs::symlink_status(out)));
  EXPECT_EQ(Endocp("verify " + out).code, 0);
  int links = 0;
  for (const auto& e : fs::directory_iterator(dir_)) links += fs::is_symlink(e.symlink_status());
  EXPECT_EQ(links, 800) << "the planted links are someone else's: endocp leaves them";
}

// train --data X --out X and simulate --model M --out M had replaced their input; the same
// file under another name (a hard link) too.
TEST_F(OutputSafety, AnOutputThatIsAnInputIsRefused) {
  const std::string train = "train --epochs 1 --hidden 4 --layers 1 --no-progress --quiet --data ";
  ASSERT_EQ(Endocp(train + Path("data.h5") + " --out " + Path("model.h5")).code, 0);
  fs::create_hard_link(Path("data.h5"), Path("alias.h5"));
  const std::string data = ReadFile(Path("data.h5")), model = ReadFile(Path("model.h5"));
  const std::pair<std::string, std::string> cases[] = {
      {train + Path("data.h5") + " --out " + Path("data.h5"), "is also an input"},
      {train + Path("data.h5") + " --out " + Path("alias.h5"), "under another name"},
      {"simulate --episodes 5 --no-progress --predictor lstm --model " + Path("model.h5") +
           " --out " + Path("model.h5"),
       "is also an input"},
  };
  for (const auto& [command, message] : cases) {
    const CommandResult r = Endocp(command);
    EXPECT_EQ(r.code, 2) << command << "\n" << r.output;
    EXPECT_THAT(r.output, HasSubstr(message)) << r.output;
  }
  EXPECT_TRUE(ReadFile(Path("data.h5")) == data);
  EXPECT_TRUE(ReadFile(Path("model.h5")) == model);
}

// A log line that cannot be written (stderr on a full device) must never end a run: the
// run had died of SIGABRT inside its own failure path.
TEST_F(OutputSafety, AnUnwritableStderrNeverEndsARun) {
  const std::string commands[] = {
      "simulate --episodes 8 --checkpoint-episodes 4 --out " + Path("s.h5"),
      "train --data " + Path("data.h5") + " --epochs 1 --hidden 4 --layers 1 --out " + Path("m.h5"),
      "simulate --episodes 5 --threads 100000 --out " + Path("refused.h5"),
  };
  for (const std::string& command : commands) {
    const CommandResult r =
        endocp::test::Run("(" + std::string(ENDOCP_BINARY) + " " + command + " 2>/dev/full)");
    const bool refused = command.find("100000") != std::string::npos;
    EXPECT_EQ(r.code, refused ? 2 : 0) << command << "\n" << r.output;
  }
  EXPECT_EQ(Endocp("verify " + Path("s.h5") + " " + Path("m.h5")).code, 0);
}

// What a command prints on stdout is its result: when stdout cannot take it, the exit
// status says so (calibrate, --print-config and --version had exited 0).
TEST_F(OutputSafety, AnUnwritableStdoutIsAFailure) {
  const std::string commands[] = {"calibrate --in " + Path("data.h5"), "simulate --print-config",
                                  "--version", "calibrate --in " + Path("data.h5") + " --json"};
  for (const std::string& command : commands) {
    const CommandResult r = endocp::test::Run("(" + std::string(ENDOCP_BINARY) + " " + command + " >/dev/full)");
    EXPECT_NE(r.code, 0) << command << "\n" << r.output;
    EXPECT_THAT(r.output, ::testing::ContainsRegex("cannot write (to standard output|the JSON "
                                                   "document to stdout)")) << command;
  }
}

// Values the options allow had exhausted the machine: --threads 100000 grew to 24 GB, and
// --batch 100000000 allocated 5.5 GB whatever the data. Threads are bounded by the cores
// (exit 2 before any work, the bound in --help); a batch is bounded by the data.
TEST_F(OutputSafety, ThreadCountsAreBoundedByTheCoresAndBatchesByTheData) {
  for (const std::string& command :
       {std::string("simulate --episodes 5 --threads 100000"),
        "train --data " + Path("data.h5") + " --threads 100000",
        std::string("reproduce --threads 100000 --no-report"),
        std::string("bench --threads 1 100000"), "merge " + Path("data.h5") + " --threads 100000"}) {
    const bool has_out = command.rfind("bench", 0) != 0;
    const CommandResult r = Endocp(command + (has_out ? " --out " + Path("t.h5") : ""));
    EXPECT_EQ(r.code, 2) << command << "\n" << r.output;
    EXPECT_THAT(r.output, HasSubstr("usable cores")) << r.output;
    EXPECT_FALSE(fs::exists(Path("t.h5")));
  }
  EXPECT_THAT(Endocp("simulate --help").output, HasSubstr("at most 4 x the usable cores"));
  // A batch of 10^8 agent-episodes on 6 episodes holds the 12 there are. Under a 1 GiB
  // address-space limit (without sanitizers, which reserve terabytes) it had died of
  // bad_alloc.
  std::string limit;
#if !defined(__SANITIZE_ADDRESS__) && !defined(__SANITIZE_THREAD__)
  limit = "prlimit --as=" + std::to_string(std::int64_t{1} << 30) + " ";
#endif
  const CommandResult big = endocp::test::Run(
      limit + ENDOCP_BINARY + " train --data " + Path("data.h5") +
      " --epochs 1 --hidden 4 --layers 1 --batch 100000000 --threads 1 --no-progress --out " +
      Path("big.h5"));
  EXPECT_EQ(big.code, 0) << big.output;
  EXPECT_THAT(Endocp("train --help").output, HasSubstr("bounds its memory"));
}

}  // namespace
