// After a refused write, every HDF5 object is closed: in a forked child whose files may
// grow to at most L bytes (RLIMIT_FSIZE, SIGXFSZ ignored: writes past L fail with EFBIG,
// as on a full disk), each writer (an episode set, a model file, a run file) is driven
// until it throws; then the child counts what libhdf5 still has open (files, groups,
// datasets, attributes, dataspaces, datatypes, property lists) against its count before
// the write. L runs over fractions of the clean file's size, so the failure lands in
// different calls: file creation, dataset creation, chunk writes, the flush, the close.

#include <cstdio>
#include <filesystem>
#include <functional>
#include <iterator>
#include <memory>
#include <sstream>
#include <string>
#include <vector>

#include <gmock/gmock.h>
#include <gtest/gtest.h>
#include <hdf5.h>

#include "common/atomic_file.h"
#include "engine/episode.h"
#include "engine/episode_sets.h"
#include "engine/h5_output.h"
#include "predictors/lstm_model.h"
#include "tests/limited_child.h"
#include "tests/scratch.h"

namespace endocp {
namespace {

namespace fs = std::filesystem;
using ::testing::HasSubstr;

// What one writer left behind in the child.
struct Report {
  bool threw = false;
  bool write_failure = false;  // the exception was a WriteFailure
  std::string what;
  int64_t open_objects = -1;   // groups, datasets, types, attributes open in any file
  int64_t open_files = -1;     // files libhdf5 still holds open
  int64_t extra_ids = -1;      // dataspaces, datatypes, property lists made and left open
};

// Dataspaces, datatypes and property lists are not file objects, so H5Fget_obj_count does
// not see them, and H5Inmembers refuses library types. HDF5 1.10 numbers the identifiers of
// one type consecutively, so those created during a write lie between a probe identifier
// made before it and one made after it; the ones still valid were left open.
struct IdKind {
  hid_t (*make)();
  herr_t (*close)(hid_t);
};
const IdKind kKinds[] = {
    {[] { const hsize_t d = 1; return H5Screate_simple(1, &d, nullptr); }, H5Sclose},
    {[] { return H5Tcopy(H5T_NATIVE_DOUBLE); }, H5Tclose},
    {[] { return H5Pcreate(H5P_DATASET_CREATE); }, H5Pclose},
};

hid_t Probe(const IdKind& k) {
  const hid_t id = k.make();
  k.close(id);
  return id;
}

// Identifiers of the kinds above made after `before` (one probe per kind) and still open.
int64_t StillOpenSince(const std::vector<hid_t>& before) {
  int64_t open = 0;
  for (size_t i = 0; i < std::size(kKinds); ++i) {
    const hid_t after = Probe(kKinds[i]);
    for (hid_t id = before[i] + 1; id < after; ++id) open += H5Iis_valid(id) > 0;
  }
  return open;
}

// Runs `body` in a child limited to `limit` bytes per file and returns its report.
Report RunLimited(int64_t limit, const std::function<void()>& body) {
  const std::string text = test::RunWithFileSizeLimit(limit, [&] {
    H5open();
    H5Eset_auto2(H5E_DEFAULT, nullptr, nullptr);
    std::vector<hid_t> before;
    for (const IdKind& k : kKinds) before.push_back(Probe(k));
    Report r;
    try {
      body();
    } catch (const WriteFailure& e) {
      r.threw = r.write_failure = true;
      r.what = e.what();
    } catch (const std::exception& e) {
      r.threw = true;
      r.what = e.what();
    }
    std::ostringstream line;
    line << r.threw << ' ' << r.write_failure << ' '
         << H5Fget_obj_count(H5F_OBJ_ALL, H5F_OBJ_DATASET | H5F_OBJ_GROUP | H5F_OBJ_DATATYPE |
                                              H5F_OBJ_ATTR)
         << ' ' << H5Fget_obj_count(H5F_OBJ_ALL, H5F_OBJ_FILE) << ' ' << StillOpenSince(before) << ' '
         << r.what;
    return line.str();
  });
  Report r;
  std::istringstream in(text);
  in >> r.threw >> r.write_failure >> r.open_objects >> r.open_files >> r.extra_ids;
  std::getline(in, r.what);
  return r;
}

class WriteFailureCleanup : public test::ScratchDirTest {
 protected:
  // Writes with `write(path)` once without a limit (for the size), then under limits from
  // 1/16 of that size to one byte short of it; each must fail with a WriteFailure naming
  // `path`, leave no HDF5 object open, and leave no file behind.
  void ExpectCleanFailures(const std::function<void(const std::string&)>& write) {
    const std::string clean = Path("clean.h5");
    write(clean);
    const int64_t size = static_cast<int64_t>(fs::file_size(clean));
    ASSERT_GT(size, 4096);
    std::vector<int64_t> limits;
    for (int k = 1; k < 16; k += 2) limits.push_back(size * k / 16);
    limits.push_back(size - 1);
    const std::string out = Path("out.h5");
    for (int64_t limit : limits) {
      SCOPED_TRACE("limit " + std::to_string(limit) + " of " + std::to_string(size) + " bytes");
      const Report r = RunLimited(limit, [&] { write(out); });
      EXPECT_TRUE(r.threw);
      EXPECT_TRUE(r.write_failure) << r.what;
      EXPECT_THAT(r.what, HasSubstr(out));
      EXPECT_EQ(r.open_objects, 0) << "HDF5 objects left open";
      // With HDF5's sec2 driver, libhdf5 1.10.8 kept a file whose close failed (its flush
      // of dirty metadata failed again) open internally, with no identifier left to close
      // it by; endocp's write driver (common/hdf5_write_driver.h) lets the close finish.
      EXPECT_EQ(r.open_files, 0) << "libhdf5 still holds the file";
      EXPECT_EQ(r.extra_ids, 0) << "HDF5 identifiers left open";
      for (const auto& e : fs::directory_iterator(dir_))
        EXPECT_NE(e.path().filename().string().rfind("out.h5", 0), 0u) << "left behind: " << e.path();
    }
  }
};

EpisodeSettings Settings() {
  EpisodeSettings s;
  s.q.assign(s.scenario.num_agents * s.mpc.horizon, 0.2);
  s.max_time = 8.0;
  return s;
}

// One simulated episode, appended many times (with rising indices) by the writers below.
const EpisodeRecord& OneEpisode() {
  static const EpisodeRecord record = [] {
    const EpisodeSettings s = Settings();
    EpisodeWorker worker(s, SolverSettings{}, PredictorSettings{});
    EpisodeRecord r;
    r.Allocate(s.num_agents(), s.horizon(), s.max_steps() + 1);
    worker.Run(0, r);
    return r;
  }();
  return record;
}

void WriteEpisodeSet(H5Output& out, const std::string& group, int episodes) {
  std::unique_ptr<EpisodeSetWriter> set = out.BeginSet(group, MakeSetInfo(Settings(), "test"));
  EpisodeRecord r = OneEpisode();
  for (int e = 0; e < episodes; ++e) {
    r.episode_index = e;
    set->Append(r);
  }
  set->Finish();
}

LstmModel SomeModel() {
  LstmConfig c;
  c.num_layers = 2;
  c.hidden = 24;
  LstmModel m(c);
  for (int64_t i = 0; i < m.num_params(); ++i) m.params()(i) = 0.001 * static_cast<double>(i % 97);
  return m;
}

TEST_F(WriteFailureCleanup, EpisodeSetWriter) {
  OneEpisode();  // simulated once, before any fork
  ExpectCleanFailures([](const std::string& path) {
    std::unique_ptr<H5Output> out = H5Output::Create(path, H5Settings{});
    out->WriteProvenance(RunProvenance{"test", "none", "a = 1\n", "none", 7, "", "", ""});
    WriteEpisodeSet(*out, "/", 60);
    out->Commit();
  });
}

TEST_F(WriteFailureCleanup, ModelWriter) {
  ExpectCleanFailures([](const std::string& path) { SaveLstmModel(SomeModel(), path); });
}

// A run file as `endocp reproduce` assembles it: groups copied from committed units, small
// arrays and attributes, a model group.
TEST_F(WriteFailureCleanup, RunFileWriter) {
  OneEpisode();
  const std::string unit = Path("unit.h5.keep");
  {
    std::unique_ptr<H5Output> u = H5Output::Create(unit, H5Settings{});
    WriteEpisodeSet(*u, "/", 30);
    u->Commit();
  }
  const LstmModel model = SomeModel();
  ExpectCleanFailures([&](const std::string& path) {
    std::unique_ptr<H5Output> out = H5Output::Create(path, H5Settings{});
    out->CopyGroup(unit, "/", "/sets/ncp_test");
    out->CopyGroup(unit, "/", "/sets/bcp_test");
    out->WriteDoubles("/methods/bcp/q", {10}, std::vector<double>(10, 0.5));
    out->WriteInts("/methods/bcp/iterations", {1}, {1});
    out->WriteStrings("/methods/names", {"ncp", "bcp"});
    out->SetStringAttr("/methods", "note", "test");
    out->SetDoubleAttr("/methods", "eps", 0.1);
    out->WithGroup("/predictors/bcp", [&](int64_t id) { WriteLstmModel(model, id, path); });
    out->Commit();
  });
}

}  // namespace
}  // namespace endocp
