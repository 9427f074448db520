// Fletcher-32 checksums: one flipped byte inside a stored chunk of every dataset kind is
// caught by `endocp verify`, by the readers (EpisodeSetReader, LoadLstmModel) and by the
// commands that read (calibrate, train --data, simulate --model), each with exit 1 and one
// line naming the file and the dataset; flipped metadata gives a message, never a crash.
#include <hdf5.h>

#include <cstdint>
#include <filesystem>
#include <fstream>
#include <sstream>
#include <string>
#include <utility>
#include <vector>

#include <gmock/gmock.h>
#include <gtest/gtest.h>

#include "common/hdf5_handle.h"
#include "engine/episode_record.h"
#include "engine/episode_set_reader.h"
#include "engine/file_check.h"
#include "engine/h5_output.h"
#include "predictors/lstm_model.h"
#include "tests/h5_damage.h"
#include "tests/scratch.h"

namespace {

namespace fs = std::filesystem;
using ::testing::HasSubstr;
using endocp::test::CommandResult;
using endocp::test::DamageChunk;
using endocp::test::Endocp;
using endocp::test::FlipByte;
using endocp::test::HeaderAddress;

// stderr only, and its lines.
CommandResult EndocpStderr(const std::string& args) {
  return endocp::test::Run(std::string("{ ") + ENDOCP_BINARY + " " + args + " 2>&1 1>/dev/null; }");
}
std::vector<std::string> Lines(const std::string& text) {
  std::vector<std::string> lines;
  std::istringstream in(text);
  for (std::string line; std::getline(in, line);)
    if (!line.empty()) lines.push_back(line);
  return lines;
}

std::string Quote(const std::string& path) { return "'" + path + "'"; }

// Expects exit 1 and exactly one stderr line naming `file` and `dataset`, saying checksum.
void ExpectOneChecksumLine(const CommandResult& r, const std::string& file,
                           const std::string& dataset, const std::string& what) {
  EXPECT_EQ(r.code, 1) << what << "\n" << r.output;
  const std::vector<std::string> lines = Lines(r.output);
  ASSERT_EQ(lines.size(), 1u) << what << "\n" << r.output;
  EXPECT_THAT(lines[0], HasSubstr(file)) << what;
  EXPECT_THAT(lines[0], HasSubstr("dataset '" + dataset + "'")) << what;
  EXPECT_THAT(lines[0], HasSubstr("checksum mismatch")) << what;
}

// Reads every episode (what calibrate and train do), so any damaged chunk throws.
void ReadAll(const std::string& path) {
  auto reader = endocp::EpisodeSetReader::Open(path);
  endocp::EpisodeRecord record;
  for (int64_t e = 0; e < reader->summary().num_episodes; ++e) reader->ReadEpisode(e, record);
}

class Checksum : public endocp::test::ScratchDirTest {
 protected:
  // A small simulate file: 6 two-agent episodes, chunks of 64 rows (several per dataset).
  std::string Simulate(const std::string& name, const std::string& extra = "") {
    const CommandResult r = Endocp("simulate --episodes 6 --horizon 5 --chunk-rows 64 "
                                   "--no-progress --threads 1 --out " +
                                   Quote(Path(name)) + " " + extra);
    EXPECT_EQ(r.code, 0) << r.output;
    return Path(name);
  }
  std::string Model(const std::string& name, bool checksum = true) {
    endocp::LstmConfig c;
    c.num_layers = 1;
    c.hidden = 4;
    c.neighbours = 1;
    endocp::LstmModel m(c);
    endocp::SaveLstmModel(m, Path(name), checksum);
    return Path(name);
  }
};

TEST_F(Checksum, EveryDatasetKindOfASimulateFileCatchesAFlippedByte) {
  const std::string clean = Simulate("clean.h5");
  {
    const endocp::FileCheck c = endocp::VerifyFile(clean);
    EXPECT_TRUE(c.problems.empty()) << ::testing::PrintToString(c.problems);
    EXPECT_EQ(c.kind, "simulate file");
    EXPECT_EQ(c.checksummed, c.datasets_with_data);
    EXPECT_GT(c.datasets, 20);
  }
  ASSERT_NO_THROW(ReadAll(clean));
  // float64 trajectories, int64 offsets, enum int8 labels, int8 flags, float64 per-episode
  // values and the written-once set description.
  for (const std::string dataset : {"/state", "/prediction", "/episode_offset", "/status",
                                    "/solve_status", "/collided", "/scores", "/q"}) {
    const std::string bad = DamageChunk(clean, dataset, Path("bad.h5"));
    const endocp::FileCheck c = endocp::VerifyFile(bad);
    ASSERT_FALSE(c.problems.empty()) << dataset;
    EXPECT_THAT(c.problems[0], HasSubstr("dataset '" + dataset + "': checksum mismatch"));
    try {
      ReadAll(bad);
      ADD_FAILURE() << dataset << ": the reader used damaged data";
    } catch (const endocp::h5::DamagedData& e) {
      EXPECT_THAT(e.what(), HasSubstr(bad));
      EXPECT_THAT(e.what(), HasSubstr("dataset '" + dataset + "'"));
    }
    const CommandResult v = Endocp("verify " + Quote(bad));
    EXPECT_EQ(v.code, 1) << v.output;
    EXPECT_THAT(v.output, HasSubstr("dataset '" + dataset + "': checksum mismatch"));
    ExpectOneChecksumLine(EndocpStderr("calibrate --in " + Quote(bad)), bad, dataset,
                          "calibrate, " + dataset);
  }
}

TEST_F(Checksum, TrainRefusesDamagedData) {
  const std::string clean = Simulate("clean.h5");
  for (const std::string dataset : {"/state", "/episode_offset"}) {
    const std::string bad = DamageChunk(clean, dataset, Path("bad.h5"));
    ExpectOneChecksumLine(EndocpStderr("train --no-progress --epochs 1 --hidden 4 --threads 1 "
                                       "--data " + Quote(bad) + " --out " + Quote(Path("m.h5"))),
                          bad, dataset, "train " + dataset);
    EXPECT_FALSE(fs::exists(Path("m.h5")));
  }
}

TEST_F(Checksum, DamagedModelWeightsFailToLoadWithExitOne) {
  const std::string clean = Model("model.h5");
  ASSERT_NO_THROW(endocp::LoadLstmModel(clean));
  EXPECT_EQ(endocp::VerifyFile(clean).kind, "model file");
  for (const std::string dataset : {"/lstm/layer_0/w_input", "/normalization/input_std"}) {
    const std::string bad = DamageChunk(clean, dataset, Path("bad_model.h5"));
    EXPECT_THROW(endocp::LoadLstmModel(bad), endocp::h5::DamagedData) << dataset;
    const endocp::FileCheck c = endocp::VerifyFile(bad);
    ASSERT_FALSE(c.problems.empty()) << dataset;
    EXPECT_THAT(c.problems[0], HasSubstr("dataset '" + dataset + "': checksum mismatch"));
    ExpectOneChecksumLine(EndocpStderr("simulate --episodes 1 --agents 2 --predictor lstm "
                                       "--no-progress --model " + Quote(bad) + " --out " +
                                       Quote(Path("s.h5"))),
                          bad, dataset, "--model " + dataset);
  }
}

TEST_F(Checksum, RunFileArraysCarryChecksums) {
  const std::string path = Path("run.h5");
  {
    auto out = endocp::H5Output::Create(path, endocp::H5Settings{});
    out->WriteProvenance({"v", "c", "[reproduce]\n", "libs", 7, "", "", ""});
    out->SetStringAttr("/", "format", "endocp-run");
    out->WriteDoubles("/methods/icp/q", {3, 2, 5}, std::vector<double>(30, 0.25));
    out->WriteInts("/methods/icp/rank_k", {3}, {10, 20, 30});
    out->WriteStrings("/methods/icp/test_set", {"/sets/ncp/test", "/sets/icp/iter_1/test", "x"});
    out->WriteDoubles("/methods/icp/empty", {0}, {});
    out->Commit();
  }
  const endocp::FileCheck c = endocp::VerifyFile(path);
  EXPECT_TRUE(c.problems.empty()) << ::testing::PrintToString(c.problems);
  EXPECT_EQ(c.kind, "run file");
  EXPECT_EQ(c.datasets, 4);
  EXPECT_EQ(c.datasets_with_data, 3);
  EXPECT_EQ(c.checksummed, 3);  // the empty one stores nothing to check
  for (const std::string dataset : {"/methods/icp/q", "/methods/icp/rank_k",
                                    "/methods/icp/test_set"}) {
    const std::string bad = DamageChunk(path, dataset, Path("bad_run.h5"));
    const CommandResult v = Endocp("verify " + Quote(bad));
    EXPECT_EQ(v.code, 1) << v.output;
    EXPECT_THAT(v.output, HasSubstr(bad + ": dataset '" + dataset + "': checksum mismatch"));
  }
}

TEST_F(Checksum, CheckpointUnitsAreRecognisedAndChecked) {
  const std::string clean = Simulate("clean.h5");
  const std::string unit = Path("episodes.0.h5");
  {
    auto reader = endocp::EpisodeSetReader::Open(clean);
    endocp::H5Settings raw;
    raw.deflate_level = 0;
    auto out = endocp::H5Output::Create(unit, raw);
    auto set = out->BeginSet("/", reader->info());
    endocp::EpisodeRecord r;
    for (int64_t e = 0; e < reader->summary().num_episodes; ++e) {
      reader->ReadEpisode(e, r);
      set->Append(r);
    }
    out->Commit();
  }
  const CommandResult ok = Endocp("verify " + Quote(unit));
  EXPECT_EQ(ok.code, 0) << ok.output;
  EXPECT_THAT(ok.output, HasSubstr(": OK (checkpoint unit, "));
  EXPECT_THAT(ok.output, HasSubstr("checksummed yes)"));
  const std::string bad = DamageChunk(unit, "/slack", Path("bad_unit.h5"));
  EXPECT_EQ(Endocp("verify " + Quote(bad)).code, 1);
}

TEST_F(Checksum, FlippedMetadataGivesAMessageNeverACrash) {
  const std::string clean = Simulate("clean.h5");
  struct Spot {
    const char* what;
    uint64_t at;
  };
  const std::vector<Spot> spots = {
      {"superblock", 12},
      {"superblock checksum", 44},
      {"root group header", HeaderAddress(clean, "/") + 8},
      {"/state header", HeaderAddress(clean, "/state") + 8},
      {"/episode_offset header", HeaderAddress(clean, "/episode_offset") + 20},
  };
  for (const Spot& s : spots) {
    const std::string bad = Path("meta.h5");
    fs::copy_file(clean, bad, fs::copy_options::overwrite_existing);
    FlipByte(bad, s.at);
    // libhdf5 1.10.8 leaks a little of its own state on some failed opens of corrupt files
    // (docs/fuzzing.md); under ASan, LeakSanitizer's exit status would hide ours.
    const std::string lsan =
        "LSAN_OPTIONS=print_suppressions=0:suppressions=" + std::string(ENDOCP_SOURCE_DIR) +
        "/tests/fuzz/lsan.supp ";
    const CommandResult v = endocp::test::Run(lsan + ENDOCP_BINARY + " verify " + Quote(bad));
    EXPECT_EQ(v.code, 1) << s.what << "\n" << v.output;
    EXPECT_THAT(v.output, HasSubstr(bad)) << s.what;
    const CommandResult c = endocp::test::Run("{ " + lsan + ENDOCP_BINARY + " calibrate --in " +
                                              Quote(bad) + " 2>&1 1>/dev/null; }");
    EXPECT_EQ(c.code, 1) << s.what << "\n" << c.output;
    EXPECT_EQ(Lines(c.output).size(), 1u) << s.what << "\n" << c.output;
    EXPECT_THAT(c.output, HasSubstr(bad)) << s.what;
  }
}

TEST_F(Checksum, NoChecksumFilesVerifyAndSaySo) {
  const std::string plain = Simulate("plain.h5", "--no-checksum");
  const endocp::FileCheck c = endocp::VerifyFile(plain);
  EXPECT_TRUE(c.problems.empty()) << ::testing::PrintToString(c.problems);
  EXPECT_EQ(c.checksummed, 0);
  const CommandResult v = Endocp("verify " + Quote(plain) + " " + Quote(Model("m.h5", false)));
  EXPECT_EQ(v.code, 0) << v.output;
  EXPECT_THAT(v.output, HasSubstr(plain + ": OK (simulate file, "));
  EXPECT_THAT(v.output, HasSubstr("datasets, checksummed no)"));
  EXPECT_THAT(v.output, HasSubstr("m.h5: OK (model file, "));
  // The setting is part of the stored configuration, hence of the resume identity.
  EXPECT_THAT(endocp::ReadRunProvenance(plain).config_text, HasSubstr("no-checksum = true"));
  EXPECT_THAT(endocp::ReadRunProvenance(Simulate("crc.h5")).config_text,
              HasSubstr("no-checksum = false"));
}

TEST_F(Checksum, VerifyExitCodes) {
  const std::string clean = Simulate("clean.h5");
  std::ofstream(Path("text.h5")) << "not hdf5\n";
  const CommandResult mixed = Endocp("verify " + Quote(clean) + " " + Quote(Path("text.h5")) +
                                     " " + Quote(Path("missing.h5")));
  EXPECT_EQ(mixed.code, 1) << mixed.output;
  EXPECT_THAT(mixed.output, HasSubstr(clean + ": OK (simulate file"));
  EXPECT_THAT(mixed.output, HasSubstr(Path("text.h5") + ": cannot open as HDF5"));
  EXPECT_THAT(mixed.output, HasSubstr(Path("missing.h5") + ": cannot open: No such file"));
  EXPECT_EQ(Endocp("verify").code, 2);
  const CommandResult help = Endocp("verify --help");
  EXPECT_EQ(help.code, 0);
  EXPECT_THAT(help.output, HasSubstr("Fletcher-32"));
  EXPECT_THAT(help.output, HasSubstr("checkpoint unit"));
}

}  // namespace
