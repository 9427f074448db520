// The journal's one-writer lock and its refusals, with several RunJournal objects in one
// process: flock locks belong to an open file description, so a second Open here is
// refused exactly as another process's would be.
#include "engine/journal.h"

#include <unistd.h>

#include <filesystem>
#include <fstream>
#include <memory>
#include <string>

#include <gmock/gmock.h>
#include <gtest/gtest.h>

#include "common/atomic_file.h"
#include "common/random.h"
#include "tests/limited_child.h"
#include "tests/scratch.h"

namespace endocp {
namespace {

using ::testing::HasSubstr;

class Journal : public test::ScratchDirTest {
 protected:
  const RunJournal::Identity id_{"endocp test", "[simulate]\nseed = 1\n"};
};

std::string Refusal(const std::string& out, const RunJournal::Identity& id, bool resume) {
  try {
    RunJournal::Open(out, id, resume);
  } catch (const std::invalid_argument& e) {
    return e.what();
  }
  return "";
}

TEST_F(Journal, ASecondWriterIsRefusedAndNamesTheOwner) {
  const std::string out = Path("run.h5");
  auto owner = RunJournal::Open(out, id_, false);
  const std::string pid = "process " + std::to_string(getpid());
  for (bool resume : {false, true}) {
    const std::string why = Refusal(out, id_, resume);
    EXPECT_THAT(why, HasSubstr("another endocp run")) << "resume " << resume;
    EXPECT_THAT(why, HasSubstr(pid));
    EXPECT_THAT(why, HasSubstr("host "));
    EXPECT_THAT(why, HasSubstr(out));
  }
  // The refused resume deleted nothing of the owner's: a unit in flight survives.
  const std::string in_flight = TemporaryPathFor(owner->UnitPath("episodes.0"));
  std::ofstream(in_flight) << "partial";
  EXPECT_FALSE(Refusal(out, id_, true).empty());
  EXPECT_TRUE(std::filesystem::exists(in_flight));
}

TEST_F(Journal, AReleasedJournalResumesAndCleansStaleTemporaries) {
  const std::string out = Path("run.h5");
  std::string stale_unit;
  {
    auto first = RunJournal::Open(out, id_, false);
    stale_unit = first->UnitPath("episodes.0") + ".tmp-999999-00000000deadbeef";
    std::ofstream(stale_unit) << "partial";
    std::ofstream(out + ".tmp-999999-00000000deadbeef") << "partial output";
  }  // the owner ends (as a killed process would, the lock goes with it)
  EXPECT_THAT(Refusal(out, id_, false), HasSubstr("--resume"));
  auto resumed = RunJournal::Open(out, id_, true);
  EXPECT_TRUE(resumed->resumed());
  EXPECT_FALSE(std::filesystem::exists(stale_unit));
  EXPECT_FALSE(std::filesystem::exists(out + ".tmp-999999-00000000deadbeef"));
  // And it owns the journal now.
  EXPECT_THAT(Refusal(out, id_, true), HasSubstr("process " + std::to_string(getpid())));
}

TEST_F(Journal, ResumeRefusesAnotherIdentityAndSaysWhatDiffers) {
  const std::string out = Path("run.h5");
  { auto first = RunJournal::Open(out, id_, false); }
  const std::string why = Refusal(out, {"endocp test", "[simulate]\nseed = 2\n"}, true);
  EXPECT_THAT(why, HasSubstr("configuration differs"));
  EXPECT_THAT(why, HasSubstr("seed = 2"));
  EXPECT_THAT(Refusal(out, {"endocp other", id_.config_text}, true), HasSubstr("endocp version"));
}

// The digest spelled out for 9 bytes: the size, one whole little-endian word, then the
// ninth byte zero-padded.
TEST_F(Journal, FileDigestIsTheHashChainOfTheSizeAndTheLittleEndianWords) {
  const std::string path = Path("nine.bin");
  std::ofstream(path, std::ios::binary) << "\x01\x02\x03\x04\x05\x06\x07\x08\xff";
  const uint64_t want = HashChain(HashChain(HashChain(9), 0x0807060504030201ULL), 0xffULL);
  EXPECT_EQ(RunJournal::FileDigest(path), want);
  std::ofstream(Path("empty.bin"), std::ios::binary);
  EXPECT_EQ(RunJournal::FileDigest(Path("empty.bin")), HashChain(0));
  EXPECT_THROW(RunJournal::FileDigest(Path("missing.bin")), std::runtime_error);
}

TEST_F(Journal, ResumeRefusesAnInputFileWithOtherBytesAndNamesItsOption) {
  const std::string out = Path("run.h5");
  const std::string model = Path("model.h5");
  std::ofstream(model, std::ios::binary) << "first";
  RunJournal::Identity id = id_;
  id.inputs = {{"--model", model}};
  { auto first = RunJournal::Open(out, id, false); }
  std::ofstream(model, std::ios::binary) << "other";  // same size, other bytes
  const std::string why = Refusal(out, id, true);
  EXPECT_THAT(why, HasSubstr("the input differs"));
  EXPECT_THAT(why, HasSubstr("the input file of --model ('" + model + "') has other content"));
  std::ofstream(model, std::ios::binary) << "first";
  EXPECT_TRUE(RunJournal::Open(out, id, true)->resumed());
}

TEST_F(Journal, RemoveDeletesTheDirectoryAndANewRunStartsAfresh) {
  const std::string out = Path("run.h5");
  {
    auto j = RunJournal::Open(out, id_, false);
    EXPECT_TRUE(std::filesystem::exists(j->directory() + "/owner.txt"));
    EXPECT_EQ(j->Remove(), "");
  }
  EXPECT_FALSE(std::filesystem::exists(out + ".parts"));
  auto again = RunJournal::Open(out, id_, false);
  EXPECT_FALSE(again->resumed());
}

// A line only one side has (a shard's episode range against a whole run) is quoted as it
// is, and the other side as having none: the refusal had quoted the header of the input
// files as the old value.
TEST_F(Journal, ResumeRefusalOfALineOnlyOneSideHasQuotesIt) {
  const std::string out = Path("run.h5");
  const RunJournal::Identity shard{"endocp test", id_.config_text + "episode-range = \"0:10\"\n"};
  { auto first = RunJournal::Open(out, shard, false); }
  const std::string why = Refusal(out, id_, true);
  EXPECT_THAT(why, HasSubstr("the interrupted run has 'episode-range = \"0:10\"', this one no such line"));
  EXPECT_THAT(why, ::testing::Not(HasSubstr("--- input files ---")));
}

// A killed run's journal directory into which someone put their own files: a resume
// refuses it, naming them, and deletes nothing (issue 29: resume had deleted a note, a
// 2.6 MB HDF5 file and a subfolder without a word).
TEST_F(Journal, ResumeRefusesForeignEntriesNamesThemAndDeletesNone) {
  namespace fs = std::filesystem;
  const std::string out = Path("run.h5");
  std::string dir, unit;
  {
    auto first = RunJournal::Open(out, id_, false);
    dir = first->directory();
    unit = first->UnitPath("episodes.0");
    std::ofstream(unit) << "a unit";
  }
  std::ofstream(dir + "/notes.txt") << "my notes";
  std::ofstream(dir + "/my.h5") << std::string(1 << 16, 'x');
  fs::create_directory(dir + "/mysub");
  std::ofstream(dir + "/mysub/a.txt") << "a";
  std::ofstream(Path("victim")) << "victim";
  fs::create_symlink(Path("victim"), dir + "/episodes.100.h5");  // a unit's name, not a file
  const std::string why = Refusal(out, id_, true);
  EXPECT_THAT(why, HasSubstr("--resume refused"));
  for (const char* name : {"'notes.txt' (a file)", "'my.h5' (a file)", "'mysub' (a directory)",
                           "'episodes.100.h5' (a symbolic link)"})
    EXPECT_THAT(why, HasSubstr(name)) << why;
  for (const char* name : {"notes.txt", "my.h5", "mysub/a.txt", "episodes.0.h5"})
    EXPECT_TRUE(fs::exists(dir + "/" + name)) << name;
  EXPECT_TRUE(fs::is_symlink(dir + "/episodes.100.h5"));
  EXPECT_EQ(test::ReadFile(Path("victim")), "victim");
  // Once they are moved out, the journal resumes.
  fs::remove(dir + "/notes.txt");
  fs::remove(dir + "/my.h5");
  fs::remove_all(dir + "/mysub");
  fs::remove(dir + "/episodes.100.h5");
  EXPECT_TRUE(RunJournal::Open(out, id_, true)->resumed());
}

// What appears in the directory while the run works is left, with the directory, and
// named; the journal's own files go.
TEST_F(Journal, RemoveDeletesOnlyTheJournalsOwnFiles) {
  namespace fs = std::filesystem;
  const std::string out = Path("run.h5");
  auto j = RunJournal::Open(out, id_, false);
  std::ofstream(j->UnitPath("episodes.0")) << "unit";
  std::ofstream(j->directory() + "/notes.txt") << "mine";
  const std::string warning = j->Remove();
  EXPECT_THAT(warning, HasSubstr("'notes.txt' (a file)"));
  EXPECT_THAT(warning, HasSubstr("left in place"));
  EXPECT_TRUE(fs::exists(j->directory() + "/notes.txt"));
  EXPECT_FALSE(fs::exists(j->UnitPath("episodes.0")));
  EXPECT_FALSE(fs::exists(j->directory() + "/manifest.txt"));
}

// Unit names are of the journal's kinds, so no caller can make it write or delete a name
// it does not know.
TEST_F(Journal, UnitNamesAreTheJournalsKinds) {
  auto j = RunJournal::Open(Path("run.h5"), id_, false);
  for (const char* ok : {"episodes.0", "set.bcp_cal", "set.icp.iter_1.cal.part.0-10",
                         "predictor.iscp_1", "checkpoint"})
    EXPECT_NO_THROW(j->UnitPath(ok)) << ok;
  j->set_unit_prefix("s12.");
  EXPECT_NO_THROW(j->UnitPath("set.ncp_test"));
  j->set_unit_prefix("");
  for (const char* bad : {"my", "notes", "episodes/0", "../episodes.0", "s1.my"})
    EXPECT_THROW(j->UnitPath(bad), std::invalid_argument) << bad;
}

TEST_F(Journal, AJournalDirectoryThatIsALinkIsRefusedAndItsTargetUntouched) {
  namespace fs = std::filesystem;
  fs::create_directory(Path("elsewhere"));
  std::ofstream(Path("elsewhere/manifest.txt")) << "not ours";
  fs::create_directory_symlink(Path("elsewhere"), Path("run.h5.parts"));
  for (bool resume : {false, true}) {
    const std::string why = Refusal(Path("run.h5"), id_, resume);
    EXPECT_THAT(why, HasSubstr("symbolic link")) << why;
  }
  EXPECT_EQ(test::ReadFile(Path("elsewhere/manifest.txt")), "not ours");
}

// Links planted under the names of a killed run's temporaries beside the output are not
// endocp's: a resume leaves them (and their targets) alone, and deletes the real ones.
TEST_F(Journal, AResumeDeletesOnlyRegularTemporariesBesideTheOutput) {
  namespace fs = std::filesystem;
  const std::string out = Path("run.h5");
  { auto first = RunJournal::Open(out, id_, false); }
  std::ofstream(Path("victim")) << "victim";
  const std::string link = out + ".tmp-4242-00000000deadbeef";
  const std::string real = out + ".tmp-4243-00000000deadbeef";
  fs::create_symlink(Path("victim"), link);
  std::ofstream(real) << "a killed run's output";
  EXPECT_TRUE(RunJournal::Open(out, id_, true)->resumed());
  EXPECT_TRUE(fs::is_symlink(link));
  EXPECT_FALSE(fs::exists(real));
  EXPECT_EQ(test::ReadFile(Path("victim")), "victim");
}

// A start that the system refuses (no room: a file-size limit here, a full disk alike)
// is a WriteFailure and leaves no directory behind, neither the journal nor its temporary.
TEST_F(Journal, AFailedStartLeavesNothingBehindAndIsAWriteFailure) {
  namespace fs = std::filesystem;
  const std::string out = Path("run.h5");
  const RunJournal::Identity big{"endocp test", std::string(4096, '#') + "\n"};
  const std::string what = test::RunWithFileSizeLimit(1024, [&]() -> std::string {
    try {
      RunJournal::Open(out, big, false);
    } catch (const WriteFailure& e) {
      return std::string("WriteFailure: ") + e.what();
    } catch (const std::exception& e) {
      return std::string("other: ") + e.what();
    }
    return "no error";
  });
  EXPECT_THAT(what, HasSubstr("WriteFailure: cannot write"));
  EXPECT_THAT(what, HasSubstr("the file is too large"));
  for (const auto& e : fs::directory_iterator(dir_))
    ADD_FAILURE() << "left behind: " << e.path();
}

}  // namespace
}  // namespace endocp
