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

#include "common/random.h"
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
  const std::string in_flight = owner->UnitPath("episodes.0") + ".tmp-999999";
  std::ofstream(in_flight) << "partial";
  EXPECT_FALSE(Refusal(out, id_, true).empty());
  EXPECT_TRUE(std::filesystem::exists(in_flight));
}

TEST_F(Journal, AReleasedJournalResumesAndCleansStaleTemporaries) {
  const std::string out = Path("run.h5");
  std::string stale_unit;
  {
    auto first = RunJournal::Open(out, id_, false);
    stale_unit = first->UnitPath("episodes.0") + ".tmp-999999";
    std::ofstream(stale_unit) << "partial";
    std::ofstream(out + ".tmp-999999") << "partial output";
  }  // the owner ends (as a killed process would, the lock goes with it)
  EXPECT_THAT(Refusal(out, id_, false), HasSubstr("--resume"));
  auto resumed = RunJournal::Open(out, id_, true);
  EXPECT_TRUE(resumed->resumed());
  EXPECT_FALSE(std::filesystem::exists(stale_unit));
  EXPECT_FALSE(std::filesystem::exists(out + ".tmp-999999"));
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
    j->Remove();
  }
  EXPECT_FALSE(std::filesystem::exists(out + ".parts"));
  auto again = RunJournal::Open(out, id_, false);
  EXPECT_FALSE(again->resumed());
}

}  // namespace
}  // namespace endocp
