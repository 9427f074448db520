// CommitAtomically and its naming helpers, on real files in a scratch directory.
#include "common/atomic_file.h"

#include <unistd.h>

#include <filesystem>
#include <fstream>
#include <string>

#include <gtest/gtest.h>

#include "tests/scratch.h"

namespace endocp {
namespace {

namespace fs = std::filesystem;

class AtomicFile : public test::ScratchDirTest {
 protected:
  static void Write(const std::string& path, const std::string& text) {
    std::ofstream(path, std::ios::binary) << text;
  }
  static std::string Read(const std::string& path) { return test::ReadFile(path); }
};

TEST_F(AtomicFile, TemporaryNamesCarryThePidAndAreRecognised) {
  const std::string t = TemporaryPathFor("/a/b/out.h5");
  EXPECT_EQ(t, "/a/b/out.h5.tmp-" + std::to_string(getpid()));
  EXPECT_TRUE(IsTemporaryName("out.h5.tmp-123"));
  EXPECT_TRUE(IsTemporaryName(fs::path(t).filename().string()));
  EXPECT_FALSE(IsTemporaryName("out.h5"));
  EXPECT_FALSE(IsTemporaryName("tmp-out.h5"));
}

TEST_F(AtomicFile, ParentDirectoryOfBareRootedAndNestedPaths) {
  EXPECT_EQ(ParentDirectory("out.h5"), ".");
  EXPECT_EQ(ParentDirectory("/out.h5"), "/");
  EXPECT_EQ(ParentDirectory("/a/b/out.h5"), "/a/b");
  EXPECT_EQ(ParentDirectory("a/out.h5"), "a");
}

TEST_F(AtomicFile, CommitReplacesTheFinalFileAndLeavesNoTemporary) {
  const std::string final_path = Path("out.txt");
  Write(final_path, "old");
  const std::string temp = TemporaryPathFor(final_path);
  Write(temp, "new content");
  bool renamed = false;
  EXPECT_EQ(CommitAtomically(temp, final_path, &renamed), "");
  EXPECT_TRUE(renamed);
  EXPECT_EQ(Read(final_path), "new content");
  EXPECT_FALSE(fs::exists(temp));
}

TEST_F(AtomicFile, CommitsADirectory) {
  const std::string final_dir = Path("parts");
  const std::string temp = TemporaryPathFor(final_dir);
  fs::create_directory(temp);
  Write(temp + "/manifest.txt", "m");
  EXPECT_EQ(CommitAtomically(temp, final_dir), "");
  EXPECT_EQ(Read(final_dir + "/manifest.txt"), "m");
  EXPECT_FALSE(fs::exists(temp));
}

TEST_F(AtomicFile, AFailedRenameNamesTheFileAndRemovesTheTemporary) {
  // A directory cannot be renamed onto a non-empty directory (as root too).
  const std::string final_dir = Path("parts");
  fs::create_directory(final_dir);
  Write(final_dir + "/owner.txt", "another run");
  const std::string temp = TemporaryPathFor(final_dir);
  fs::create_directory(temp);
  bool renamed = true;
  const std::string failure = CommitAtomically(temp, final_dir, &renamed);
  EXPECT_NE(failure.find("rename from '" + temp + "' failed"), std::string::npos) << failure;
  EXPECT_FALSE(renamed);
  EXPECT_FALSE(fs::exists(temp));
  EXPECT_EQ(Read(final_dir + "/owner.txt"), "another run");
}

TEST_F(AtomicFile, AMissingTemporaryIsReportedNotCommitted) {
  const std::string final_path = Path("out.txt");
  const std::string failure = CommitAtomically(Path("absent.tmp-1"), final_path);
  EXPECT_NE(failure.find("absent.tmp-1"), std::string::npos) << failure;
  EXPECT_FALSE(fs::exists(final_path));
}

}  // namespace
}  // namespace endocp
