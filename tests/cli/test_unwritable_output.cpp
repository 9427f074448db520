// An output path nobody can write, root included (CI runs as root, for whom a chmod'ed
// directory is writable): /sys refuses every new file (EPERM or EACCES) and /proc has no
// such entry (ENOENT), whoever asks. Each command must exit 2 before any work, with one
// error line that names the output and says its directory is not writable.
#include <filesystem>
#include <sstream>
#include <string>

#include <gmock/gmock.h>
#include <gtest/gtest.h>

#include "tests/scratch.h"

namespace {

using namespace endocp::test;  // CommandResult, Endocp, ScratchDirTest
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

}  // namespace
