// CommitAtomically and its naming helpers, on real files in a scratch directory.
#include "common/atomic_file.h"

#include <sys/stat.h>
#include <unistd.h>

#include <cerrno>

#include <filesystem>
#include <fstream>
#include <set>
#include <string>

#include <gmock/gmock.h>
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

TEST_F(AtomicFile, TemporaryNamesAreFreshUnpredictableAndRecognised) {
  const std::string prefix = "/a/b/out.h5.tmp-" + std::to_string(getpid()) + "-";
  std::set<std::string> names;
  for (int i = 0; i < 64; ++i) {
    const std::string t = TemporaryPathFor("/a/b/out.h5");
    ASSERT_EQ(t.rfind(prefix, 0), 0u) << t;
    const std::string suffix = t.substr(prefix.size());
    EXPECT_EQ(suffix.size(), 16u) << t;
    EXPECT_EQ(suffix.find_first_not_of("0123456789abcdef"), std::string::npos) << t;
    EXPECT_TRUE(IsTemporaryName(fs::path(t).filename().string())) << t;
    EXPECT_TRUE(IsTemporaryNameFor(fs::path(t).filename().string(), "out.h5")) << t;
    names.insert(t);
  }
  // 64 draws of 64 random bits: a repeat would mean the names are predictable.
  EXPECT_EQ(names.size(), 64u);
  EXPECT_TRUE(IsTemporaryName("out.h5.tmp-123-0123456789abcdef"));
  EXPECT_FALSE(IsTemporaryName("out.h5.tmp-123"));  // the old, predictable form
  EXPECT_FALSE(IsTemporaryName("out.h5.tmp-123-0123456789abcdeg"));
  EXPECT_FALSE(IsTemporaryName("out.h5.tmp-x-0123456789abcdef"));
  EXPECT_FALSE(IsTemporaryName("out.h5"));
  EXPECT_FALSE(IsTemporaryName("tmp-out.h5"));
  EXPECT_FALSE(IsTemporaryNameFor("out.h5x.tmp-1-0123456789abcdef", "out.h5"));
  EXPECT_FALSE(IsTemporaryNameFor("ut.h5.tmp-1-0123456789abcdef", "out.h5"));
}

// A planted link (or any entry) under the name a writer is about to create is an error,
// never followed: the link's target keeps its bytes.
TEST_F(AtomicFile, CreateExclusiveFileRefusesAPlantedLinkAndLeavesItsTarget) {
  Write(Path("victim"), "the victim's bytes");
  const std::string temp = TemporaryPathFor(Path("out.h5"));
  fs::create_symlink(Path("victim"), temp);
  errno = 0;
  const int fd = CreateExclusiveFile(temp);
  EXPECT_EQ(fd, -1);
  EXPECT_EQ(errno, EEXIST);
  if (fd >= 0) close(fd);
  // A dangling link too: O_EXCL does not create its target.
  fs::create_symlink(Path("nowhere"), Path("dangling"));
  EXPECT_EQ(CreateExclusiveFile(Path("dangling")), -1);
  EXPECT_FALSE(fs::exists(Path("nowhere")));
  EXPECT_EQ(Read(Path("victim")), "the victim's bytes");
  const int ok = CreateExclusiveFile(Path("fresh"));
  EXPECT_GE(ok, 0);
  if (ok >= 0) close(ok);
  EXPECT_TRUE(fs::is_regular_file(Path("fresh")));
}

TEST_F(AtomicFile, AnOutputMustBeANewPathOrARegularFile) {
  EXPECT_EQ(OutputTargetProblem(Path("missing.h5")), "");
  Write(Path("old.h5"), "x");
  EXPECT_EQ(OutputTargetProblem(Path("old.h5")), "");
  ASSERT_EQ(mkfifo(Path("fifo").c_str(), 0600), 0);
  EXPECT_THAT(OutputTargetProblem(Path("fifo")), ::testing::HasSubstr("is a FIFO"));
  fs::create_directory(Path("dir"));
  EXPECT_THAT(OutputTargetProblem(Path("dir")), ::testing::HasSubstr("is a directory"));
  fs::create_symlink(Path("old.h5"), Path("link"));
  EXPECT_THAT(OutputTargetProblem(Path("link")), ::testing::HasSubstr("is a symbolic link"));
  // The message names the path.
  EXPECT_THAT(OutputTargetProblem(Path("fifo")), ::testing::HasSubstr("'" + Path("fifo") + "'"));
}

TEST_F(AtomicFile, TheSameFileUnderAnotherNameIsTheSameFile) {
  Write(Path("data.h5"), "x");
  fs::create_hard_link(Path("data.h5"), Path("alias.h5"));
  Write(Path("other.h5"), "x");
  EXPECT_THAT(SameFileProblem(Path("data.h5"), Path("data.h5")), ::testing::HasSubstr("also an input"));
  EXPECT_THAT(SameFileProblem(Path("alias.h5"), Path("data.h5")), ::testing::HasSubstr("under another name"));
  EXPECT_THAT(SameFileProblem(Path("./data.h5"), Path("data.h5")), ::testing::HasSubstr("under another name"));
  EXPECT_EQ(SameFileProblem(Path("other.h5"), Path("data.h5")), "");
  EXPECT_EQ(SameFileProblem(Path("missing.h5"), Path("data.h5")), "");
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
