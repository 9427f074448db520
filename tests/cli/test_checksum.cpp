// Fletcher-32 checksums: one flipped byte inside a stored chunk of every dataset kind is
// caught by `endocp verify`, by the readers (EpisodeSetReader, LoadLstmModel) and by the
// commands that read (calibrate, train --data, simulate --model), each with exit 1 and one
// line naming the file and the dataset; flipped metadata gives a message, never a crash.
#include <hdf5.h>

#include <cmath>
#include <cstdint>
#include <filesystem>
#include <fstream>
#include <iterator>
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
using endocp::test::DamageData;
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
  // /q is compact (its values in its object header, under the header's checksum).
  for (const std::string dataset : {"/state", "/prediction", "/episode_offset", "/status",
                                    "/solve_status", "/collided", "/scores", "/q"}) {
    const std::string bad = DamageData(clean, dataset, Path("bad.h5"));
    const endocp::FileCheck c = endocp::VerifyFile(bad);
    ASSERT_FALSE(c.problems.empty()) << dataset;
    EXPECT_THAT(c.problems[0], HasSubstr("'" + dataset + "': "));
    EXPECT_THAT(c.problems[0], HasSubstr("checksum mismatch"));
    try {
      ReadAll(bad);
      ADD_FAILURE() << dataset << ": the reader used damaged data";
    } catch (const endocp::h5::DamagedData& e) {
      EXPECT_THAT(e.what(), HasSubstr(bad));
      EXPECT_THAT(e.what(), HasSubstr("dataset '" + dataset + "'"));
    }
    const CommandResult v = Endocp("verify " + Quote(bad));
    EXPECT_EQ(v.code, 1) << v.output;
    EXPECT_THAT(v.output, HasSubstr("'" + dataset + "': "));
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
    const std::string bad = DamageData(clean, dataset, Path("bad_model.h5"));
    EXPECT_THROW(endocp::LoadLstmModel(bad), endocp::h5::DamagedData) << dataset;
    const endocp::FileCheck c = endocp::VerifyFile(bad);
    ASSERT_FALSE(c.problems.empty()) << dataset;
    EXPECT_THAT(c.problems[0], HasSubstr("'" + dataset + "': "));
    EXPECT_THAT(c.problems[0], HasSubstr("checksum mismatch"));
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
  // Small arrays are compact: their values are in their object headers, under the
  // headers' checksums, not in chunks (the empty one stores nothing at all).
  EXPECT_EQ(c.datasets_with_data, 0);
  EXPECT_EQ(c.checksummed, 0);
  for (const std::string dataset : {"/methods/icp/q", "/methods/icp/rank_k",
                                    "/methods/icp/test_set"}) {
    const std::string bad = DamageData(path, dataset, Path("bad_run.h5"));
    const CommandResult v = Endocp("verify " + Quote(bad));
    EXPECT_EQ(v.code, 1) << v.output;
    EXPECT_THAT(v.output, HasSubstr(bad + ": object '" + dataset + "': cannot open: metadata "
                                    "checksum mismatch"));
  }
  // A large array is one deflated chunk with the Fletcher-32 filter.
  {
    auto out = endocp::H5Output::Create(path, endocp::H5Settings{});
    out->WriteProvenance({"v", "c", "[reproduce]\n", "libs", 7, "", "", ""});
    out->SetStringAttr("/", "format", "endocp-run");
    out->WriteDoubles("/methods/icp/q", {200, 2, 10}, std::vector<double>(4000, 0.25));
    out->Commit();
  }
  const endocp::FileCheck big = endocp::VerifyFile(path);
  EXPECT_TRUE(big.problems.empty()) << ::testing::PrintToString(big.problems);
  EXPECT_EQ(big.checksummed, 1);
  const std::string bad = DamageData(path, "/methods/icp/q", Path("bad_run.h5"));
  EXPECT_THAT(Endocp("verify " + Quote(bad)).output,
              HasSubstr(bad + ": dataset '/methods/icp/q': checksum mismatch"));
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

// Fletcher-32 covers a chunk's bytes, not the index that says which chunk is where. Three
// one-field edits of the version-1 B-tree key of /state's first chunk (issue 29), each at
// an offset computed from the file: the chunk moved to another place (it had read as
// zeros, verify OK, calibrate q = 5 m), a key that only the read path trips over (the same
// zeros), and a stored size of 2 bytes (every reader had died of SIGSEGV in libhdf5's
// Fletcher-32 filter). Each is found before libhdf5 reads, by verify and by every reader.
TEST_F(Checksum, AChunkIndexDamagedInAnyFieldIsFoundBeforeAnyRead) {
  const std::string clean = Simulate("clean.h5");
  const endocp::test::Extent chunk = endocp::test::FirstChunk(clean, "/state");
  const uint64_t key = endocp::test::ChunkKeyOffset(clean, chunk.address, 3);
  ASSERT_GT(key, 0u) << "no B-tree key for /state's first chunk";
  struct Edit {
    const char* what;
    uint64_t at;    // the byte flipped (XOR 0xFF), or, with size, where `value` goes
    int size;       // 0: flip; else the field's width
    uint64_t value;
  };
  const Edit edits[] = {
      {"the chunk's place (axis 1)", key + 8 + 8, 0, 0},
      {"the key's element-bytes coordinate", key + 8 + 8 * 3 + 7, 0, 0},
      {"a stored size of 2 bytes", key, 4, 2},
  };
  for (const Edit& e : edits) {
    SCOPED_TRACE(e.what);
    const std::string bad = Path("index.h5");
    fs::copy_file(clean, bad, fs::copy_options::overwrite_existing);
    if (e.size == 0) {
      std::fstream io(bad, std::ios::in | std::ios::out | std::ios::binary);
      io.seekg(static_cast<std::streamoff>(e.at));
      const char c = static_cast<char>(io.get());
      io.seekp(static_cast<std::streamoff>(e.at));
      io.put(static_cast<char>(c ^ 0xFF));
    } else {
      endocp::test::WriteLe(bad, e.at, e.value, e.size);
    }
    const endocp::FileCheck check = endocp::VerifyFile(bad);
    ASSERT_EQ(check.problems.size(), 1u) << ::testing::PrintToString(check.problems);
    EXPECT_THAT(check.problems[0], HasSubstr("dataset '/state': damaged chunk index"));
    for (const std::string& command :
         {"verify " + Quote(bad), "calibrate --in " + Quote(bad),
          "train --epochs 1 --hidden 4 --layers 1 --no-progress --out " + Quote(Path("m.h5")) +
              " --data " + Quote(bad),
          "merge " + Quote(bad) + " --no-progress --out " + Quote(Path("merged.h5"))}) {
      const CommandResult r = Endocp(command);
      EXPECT_EQ(r.code, 1) << command << "\n" << r.output;
      EXPECT_THAT(r.output, HasSubstr("dataset '/state': damaged chunk index")) << command;
    }
    EXPECT_FALSE(fs::exists(Path("m.h5")));
    EXPECT_FALSE(fs::exists(Path("merged.h5")));
  }
}

// Stored scores that are not distances (NaN, an infinity, a negative value), written with a
// valid checksum, had passed verify and reached users through endocp.scores; every reader
// refuses them.
TEST_F(Checksum, StoredScoresThatAreNotTheTrajectoriesAreRefused) {
  const std::string clean = Simulate("clean.h5");
  const double values[] = {std::nan(""), INFINITY, -0.5};
  for (double v : values) {
    SCOPED_TRACE(v);
    const std::string bad = Path("scores.h5");
    fs::copy_file(clean, bad, fs::copy_options::overwrite_existing);
    {
      const hid_t f = H5Fopen(bad.c_str(), H5F_ACC_RDWR, H5P_DEFAULT);
      const hid_t d = H5Dopen2(f, "/scores", H5P_DEFAULT);
      const hid_t space = H5Dget_space(d);
      const hsize_t at[3] = {2, 1, 3}, one[3] = {1, 1, 1};
      H5Sselect_hyperslab(space, H5S_SELECT_SET, at, nullptr, one, nullptr);
      const hid_t mem = H5Screate_simple(3, one, nullptr);
      ASSERT_GE(H5Dwrite(d, H5T_NATIVE_DOUBLE, mem, space, H5P_DEFAULT, &v), 0);
      H5Sclose(mem);
      H5Sclose(space);
      H5Dclose(d);
      H5Fclose(f);
    }
    const CommandResult r = Endocp("verify " + Quote(bad));
    EXPECT_EQ(r.code, 1) << r.output;
    EXPECT_THAT(r.output, HasSubstr("dataset '/scores': episode 2 holds U[1][4]")) << r.output;
    EXPECT_THROW(ReadAll(bad), std::runtime_error);
  }
}

// Metadata outside the chunks: the provenance attributes and the dataset names (kept in
// checksummed object headers), and the dimension lists in the global heap (no checksum;
// read by endocp first, without libhdf5, whose reader had crashed on a damaged object
// size). A flip in each is a message from verify, never an OK and never a crash.
TEST_F(Checksum, FlippedAttributesNamesAndDimensionListsAreFoundNeverACrash) {
  const std::string clean = Simulate("clean.h5");
  const size_t config = endocp::test::FindInFile(clean, "[simulate]");
  const size_t name = endocp::test::FindInFile(clean, "solve_iterations");
  const size_t heap = endocp::test::FindInFile(clean, "GCOL");
  ASSERT_NE(config, std::string::npos);
  ASSERT_NE(name, std::string::npos);
  ASSERT_NE(heap, std::string::npos);
  struct Spot {
    const char* what;
    uint64_t at;
  };
  // The collection's objects (16-byte header, then 8 bytes: one reference each) run up to
  // the free space (index 0). The last is live: libhdf5 leaves the lists that a later
  // attachment replaced in place, and those were written earlier.
  uint64_t last = heap + 16;
  {
    std::ifstream in(clean, std::ios::binary);
    const std::string bytes{std::istreambuf_iterator<char>(in), std::istreambuf_iterator<char>()};
    for (uint64_t at = heap + 16; bytes[at] != 0 || bytes[at + 1] != 0; at += 24) last = at;
  }
  const Spot spots[] = {
      {"the stored configuration", config + 3},
      {"a dataset's name", name + 2},
      {"a dimension list's size", last + 8},
      {"a dimension list's reference", last + 16 + 1},
      {"a dimension list's index", last},
  };
  for (const Spot& s : spots) {
    const std::string bad = Path("meta.h5");
    fs::copy_file(clean, bad, fs::copy_options::overwrite_existing);
    std::fstream io(bad, std::ios::in | std::ios::out | std::ios::binary);
    io.seekg(static_cast<std::streamoff>(s.at));
    const char c = static_cast<char>(io.get());
    io.seekp(static_cast<std::streamoff>(s.at));
    io.put(static_cast<char>(c ^ 0xFF));
    io.close();
    const CommandResult v = Endocp("verify " + Quote(bad));
    EXPECT_EQ(v.code, 1) << s.what << "\n" << v.output;
    EXPECT_THAT(v.output, HasSubstr("DAMAGED")) << s.what << "\n" << v.output;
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
  const CommandResult mixed = Endocp("verify " + Quote(clean) + " " + Quote(Path("text.h5")));
  EXPECT_EQ(mixed.code, 1) << mixed.output;
  EXPECT_THAT(mixed.output, HasSubstr(clean + ": OK (simulate file"));
  EXPECT_THAT(mixed.output, HasSubstr(Path("text.h5") + ": cannot open as HDF5"));
  // A file that is not there is a usage error, as in every command, found before any file
  // is read: not "DAMAGED".
  const CommandResult missing = Endocp("verify " + Quote(clean) + " " + Quote(Path("missing.h5")));
  EXPECT_EQ(missing.code, 2) << missing.output;
  EXPECT_THAT(missing.output, HasSubstr("'" + Path("missing.h5") + "' does not exist"));
  EXPECT_THAT(missing.output, ::testing::Not(HasSubstr("OK (simulate file")));
  EXPECT_EQ(Endocp("verify").code, 2);
  const CommandResult help = Endocp("verify --help");
  EXPECT_EQ(help.code, 0);
  EXPECT_THAT(help.output, HasSubstr("Fletcher-32"));
  EXPECT_THAT(help.output, HasSubstr("checkpoint unit"));
}

}  // namespace
