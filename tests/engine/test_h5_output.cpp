// H5Output / EpisodeSetReader: exact round trips, the on-disk layout, byte-identical files,
// crash-safe temporaries and the reader's validation. Layout: docs/file_format.md.
#include "engine/h5_output.h"
#include "engine/episode_set_reader.h"

#include <gmock/gmock.h>
#include <gtest/gtest.h>
#include <stdlib.h>
#include <sys/stat.h>
#include <unistd.h>

#include <chrono>
#include <cmath>
#include <cstdlib>
#include <cstring>
#include <filesystem>
#include <fstream>
#include <iterator>
#include <limits>
#include <memory>
#include <random>
#include <sstream>
#include <string>
#include <thread>
#include <vector>

// The engine links HDF5 privately; the raw-API checks below use it directly.
#if __has_include(<hdf5.h>)
#include <hdf5.h>
#else
#include <hdf5/serial/hdf5.h>
#endif

namespace endocp {
namespace {

using ::testing::HasSubstr;

constexpr int kN = 3;
constexpr int kH = 4;
constexpr int kChunkRows = 7;
constexpr double kNaN = std::numeric_limits<double>::quiet_NaN();

class TempDir {
 public:
  TempDir() {
    std::string pattern = ::testing::TempDir() + "endocp_h5_XXXXXX";
    char* made = mkdtemp(pattern.data());
    EXPECT_NE(made, nullptr);
    path_ = pattern;
  }
  ~TempDir() {
    std::error_code ec;
    std::filesystem::permissions(path_, std::filesystem::perms::owner_all, ec);
    std::filesystem::remove_all(path_, ec);
  }
  std::string File(const std::string& name) const { return path_ + "/" + name; }
  const std::string& path() const { return path_; }

 private:
  std::string path_;
};

bool Exists(const std::string& path) { return std::filesystem::exists(path); }

std::string ReadAll(const std::string& path) {
  std::ifstream in(path, std::ios::binary);
  std::ostringstream out;
  out << in.rdbuf();
  return out.str();
}

// Deterministic values with varied bit patterns (not just small integers), so the round
// trip would notice any precision loss.
class Values {
 public:
  explicit Values(uint64_t seed) : rng_(seed) {}
  double Real(double lo, double hi) {
    const double u = static_cast<double>(rng_() >> 11) * 0x1.0p-53;
    return lo + (hi - lo) * u;
  }
  int Int(int lo, int hi) {
    return lo + static_cast<int>(rng_() % static_cast<uint64_t>(hi - lo + 1));
  }

 private:
  std::mt19937_64 rng_;
};

EpisodeSetInfo MakeInfo(int n = kN, int h = kH) {
  EpisodeSetInfo info;
  info.num_agents = n;
  info.horizon = h;
  info.dt = 0.1;
  info.description = "test set: ego uses CP";
  for (int i = 0; i < n; ++i) {
    for (int k = 0; k < h; ++k) info.q.push_back(0.05 * (k + 1) + 0.01 * i);
    info.uses_cp.push_back(i == 0 ? 1 : 0);
  }
  return info;
}

// An episode as a worker would produce it: the final row has no decision (NaN control and
// prediction, kNotSolved), earlier rows cycle through every solve status.
EpisodeRecord MakeRecord(int64_t index, int rows, int n = kN, int h = kH) {
  EpisodeRecord r;
  r.Allocate(n, h, rows + 3);  // capacity larger than used, as in the engine
  r.episode_index = index;
  r.num_rows = rows;
  Values v(1000 + static_cast<uint64_t>(index));
  for (auto& x : r.state) x = v.Real(-10, 10);
  for (auto& x : r.control) x = v.Real(-1, 1);
  for (auto& x : r.prediction) x = v.Real(-10, 10);
  for (auto& x : r.slack) x = v.Real(0, 0.2);
  for (size_t i = 0; i < r.solve_status.size(); ++i) {
    r.solve_status[i] = static_cast<int8_t>((i + static_cast<size_t>(index)) % 5);
    r.solve_iterations[i] = static_cast<int16_t>(v.Int(0, 3000));
  }
  const int last = rows - 1;
  for (int i = 0; i < n * 2; ++i) r.ControlRow(last)[i] = kNaN;
  for (int i = 0; i < n * h * 2; ++i) r.PredictionRow(last)[i] = kNaN;
  for (int i = 0; i < n; ++i) {
    r.solve_status[static_cast<size_t>(last) * n + i] = 5;
    r.solve_iterations[static_cast<size_t>(last) * n + i] = 0;
    r.slack[static_cast<size_t>(last) * n + i] = kNaN;
  }
  for (auto& x : r.start) x = v.Real(-5, 5);
  for (auto& x : r.goal) x = v.Real(-5, 5);
  for (auto& x : r.scores) x = v.Real(0, 3);
  r.status = static_cast<EpisodeStatus>(index % kNumEpisodeStatus);
  r.success = static_cast<int8_t>(index % 2);
  for (int i = 0; i < n; ++i) {
    r.collided[i] = static_cast<int8_t>((index + i) % 3 == 0);
    r.reached_goal[i] = static_cast<int8_t>((index + i) % 2);
    r.nav_time[i] = r.reached_goal[i] ? v.Real(1, 20) : kNaN;
    r.deviation[i] = v.Real(0, 2);
    r.solver_failures[i] = v.Int(0, 5);
    r.solves[i] = v.Int(5, 500);
    r.predictor_failures[i] = v.Int(0, 7);
  }
  r.min_distance = v.Real(0.1, 3);
  r.solve_time_s = v.Real(0, 1);  // wall time: must not reach the file
  return r;
}

// 1 row, exactly chunk_rows, more than chunk_rows, and lengths that make chunks split
// episodes; more episodes than the per-episode chunk (min(1024, 7)).
std::vector<EpisodeRecord> MakeRecords() {
  const int lengths[] = {1, kChunkRows, kChunkRows + 1, 2 * kChunkRows + 3, 3, 20, 1, 5, 9, 2};
  std::vector<EpisodeRecord> records;
  for (size_t e = 0; e < std::size(lengths); ++e) {
    records.push_back(MakeRecord(static_cast<int64_t>(e), lengths[e]));
  }
  return records;
}

RunProvenance MakeProvenance() {
  RunProvenance p;
  p.version = "0.1.0";
  p.git_commit = "0123456789ab";
  // Longer than the 64 KiB an attribute may take in an object header.
  p.config_text = "[run]\nseed = 42\n";
  while (p.config_text.size() < 100000) p.config_text += "# padding line for a long config\n";
  p.library_versions = "tbb=2021.8, eigen=3.4.0, ipopt=3.11.9, hdf5=" + Hdf5Version();
  p.seed = 0xFEDCBA9876543210ULL;  // above INT64_MAX: must survive as uint64
  return p;
}

H5Settings SmallChunks() {
  H5Settings s;
  s.chunk_rows = kChunkRows;
  s.deflate_level = 4;
  return s;
}

void WriteFile(const std::string& path, const std::vector<EpisodeRecord>& records,
               const H5Settings& settings = SmallChunks()) {
  auto out = H5Output::Create(path, settings);
  out->WriteProvenance(MakeProvenance());
  auto writer = out->BeginSet("/", MakeInfo());
  for (const auto& r : records) writer->Append(r);
  writer->Finish();
  out->Commit();
}

int64_t TotalRows(const std::vector<EpisodeRecord>& records) {
  int64_t s = 0;
  for (const auto& r : records) s += r.num_rows;
  return s;
}

// Bitwise, so NaNs (and their payloads) compare equal to themselves.
template <typename T>
void ExpectSameBits(const std::vector<T>& want, const std::vector<T>& got, size_t count,
                    const char* what, int64_t e) {
  ASSERT_GE(want.size(), count) << what;
  ASSERT_GE(got.size(), count) << what;
  for (size_t i = 0; i < count; ++i) {
    ASSERT_EQ(std::memcmp(&want[i], &got[i], sizeof(T)), 0)
        << what << " of episode " << e << " differs at element " << i << ": " << +want[i]
        << " vs " << +got[i];
  }
}

void ExpectSameRecord(const EpisodeRecord& want, const EpisodeRecord& got) {
  const int64_t e = want.episode_index;
  ASSERT_EQ(got.episode_index, want.episode_index);
  ASSERT_EQ(got.num_agents, want.num_agents);
  ASSERT_EQ(got.horizon, want.horizon);
  ASSERT_EQ(got.num_rows, want.num_rows);
  const auto rn = static_cast<size_t>(want.num_rows) * want.num_agents;
  const auto n = static_cast<size_t>(want.num_agents);
  ExpectSameBits(want.state, got.state, rn * 4, "state", e);
  ExpectSameBits(want.control, got.control, rn * 2, "control", e);
  ExpectSameBits(want.prediction, got.prediction, rn * want.horizon * 2, "prediction", e);
  ExpectSameBits(want.solve_status, got.solve_status, rn, "solve_status", e);
  ExpectSameBits(want.solve_iterations, got.solve_iterations, rn, "solve_iterations", e);
  ExpectSameBits(want.slack, got.slack, rn, "slack", e);
  ExpectSameBits(want.start, got.start, n * 2, "start", e);
  ExpectSameBits(want.goal, got.goal, n * 2, "goal", e);
  ExpectSameBits(want.scores, got.scores, n * want.horizon, "scores", e);
  ExpectSameBits(want.collided, got.collided, n, "collided", e);
  ExpectSameBits(want.reached_goal, got.reached_goal, n, "reached_goal", e);
  ExpectSameBits(want.nav_time, got.nav_time, n, "nav_time", e);
  ExpectSameBits(want.deviation, got.deviation, n, "deviation", e);
  ExpectSameBits(want.solver_failures, got.solver_failures, n, "solver_failures", e);
  ExpectSameBits(want.solves, got.solves, n, "solves", e);
  ExpectSameBits(want.predictor_failures, got.predictor_failures, n, "predictor_failures", e);
  EXPECT_EQ(got.status, want.status) << e;
  EXPECT_EQ(got.success, want.success) << e;
  EXPECT_EQ(std::memcmp(&got.min_distance, &want.min_distance, sizeof(double)), 0) << e;
  EXPECT_TRUE(std::isnan(got.solve_time_s)) << "solve_time is not stored";
}

// ---------------------------------------------------------------------------------------
// Raw HDF5 helpers

struct RawFile {
  explicit RawFile(const std::string& path, unsigned flags = H5F_ACC_RDONLY)
      : id(H5Fopen(path.c_str(), flags, H5P_DEFAULT)) {
    EXPECT_GE(id, 0) << path;
  }
  ~RawFile() {
    if (id >= 0) H5Fclose(id);
  }
  hid_t id;
};

std::vector<hsize_t> Dims(hid_t loc, const char* name, std::vector<hsize_t>* max_dims = nullptr) {
  const hid_t d = H5Dopen2(loc, name, H5P_DEFAULT);
  EXPECT_GE(d, 0) << name;
  const hid_t s = H5Dget_space(d);
  std::vector<hsize_t> dims(static_cast<size_t>(H5Sget_simple_extent_ndims(s)));
  std::vector<hsize_t> maxes(dims.size());
  H5Sget_simple_extent_dims(s, dims.data(), maxes.data());
  if (max_dims != nullptr) *max_dims = maxes;
  H5Sclose(s);
  H5Dclose(d);
  return dims;
}

// "f8", "i1", "u8", "e1" (enum of 1-byte base), "s" (string).
std::string TypeCode(hid_t type) {
  const size_t size = H5Tget_size(type);
  switch (H5Tget_class(type)) {
    case H5T_FLOAT: return "f" + std::to_string(size);
    case H5T_INTEGER:
      return (H5Tget_sign(type) == H5T_SGN_NONE ? "u" : "i") + std::to_string(size);
    case H5T_ENUM: return "e" + std::to_string(size);
    case H5T_STRING: return "s";
    default: return "?";
  }
}

std::string DatasetType(hid_t loc, const char* name) {
  const hid_t d = H5Dopen2(loc, name, H5P_DEFAULT);
  const hid_t t = H5Dget_type(d);
  std::string code = TypeCode(t);
  H5Tclose(t);
  H5Dclose(d);
  return code;
}

std::vector<std::string> EnumLabels(hid_t loc, const char* name) {
  const hid_t d = H5Dopen2(loc, name, H5P_DEFAULT);
  const hid_t t = H5Dget_type(d);
  std::vector<std::string> labels;
  for (int8_t v = 0; v < 16; ++v) {
    char buf[64];
    if (H5Tenum_nameof(t, &v, buf, sizeof(buf)) >= 0) labels.emplace_back(buf);
  }
  H5Eclear2(H5E_DEFAULT);
  H5Tclose(t);
  H5Dclose(d);
  return labels;
}

std::string AttrType(hid_t loc, const char* name) {
  const hid_t a = H5Aopen(loc, name, H5P_DEFAULT);
  EXPECT_GE(a, 0) << name;
  const hid_t t = H5Aget_type(a);
  std::string code = TypeCode(t);
  H5Tclose(t);
  H5Aclose(a);
  return code;
}

int64_t IntAttr(hid_t loc, const char* name) {
  int64_t v = 0;
  const hid_t a = H5Aopen(loc, name, H5P_DEFAULT);
  H5Aread(a, H5T_NATIVE_INT64, &v);
  H5Aclose(a);
  return v;
}

std::string StringAttr(hid_t loc, const char* name) {
  const hid_t a = H5Aopen(loc, name, H5P_DEFAULT);
  const hid_t t = H5Aget_type(a);
  std::string v(H5Tget_size(t), '\0');
  H5Aread(a, t, v.data());
  v.resize(std::strlen(v.c_str()));
  H5Tclose(t);
  H5Aclose(a);
  return v;
}

std::vector<hsize_t> ChunkDims(hid_t loc, const char* name, bool* shuffle, bool* deflate) {
  const hid_t d = H5Dopen2(loc, name, H5P_DEFAULT);
  const hid_t p = H5Dget_create_plist(d);
  std::vector<hsize_t> chunk(8);
  const int rank = H5Pget_chunk(p, 8, chunk.data());
  chunk.resize(static_cast<size_t>(std::max(rank, 0)));
  *shuffle = *deflate = false;
  for (int i = 0; i < H5Pget_nfilters(p); ++i) {
    unsigned flags = 0, config = 0;
    size_t nvalues = 0;
    const H5Z_filter_t f = H5Pget_filter2(p, static_cast<unsigned>(i), &flags, &nvalues, nullptr,
                                          0, nullptr, &config);
    *shuffle = *shuffle || f == H5Z_FILTER_SHUFFLE;
    *deflate = *deflate || f == H5Z_FILTER_DEFLATE;
  }
  H5Pclose(p);
  H5Dclose(d);
  return chunk;
}

std::vector<int64_t> ReadOffsets(hid_t loc) {
  const std::vector<hsize_t> dims = Dims(loc, "episode_offset");
  std::vector<int64_t> v(dims[0]);
  const hid_t d = H5Dopen2(loc, "episode_offset", H5P_DEFAULT);
  H5Dread(d, H5T_NATIVE_INT64, H5S_ALL, H5S_ALL, H5P_DEFAULT, v.data());
  H5Dclose(d);
  return v;
}

using Shape = std::vector<hsize_t>;

// ---------------------------------------------------------------------------------------

TEST(H5Output, VersionIsTheLinkedLibrary) {
  const std::string headers = std::to_string(H5_VERS_MAJOR) + "." +
                              std::to_string(H5_VERS_MINOR) + "." +
                              std::to_string(H5_VERS_RELEASE);
  EXPECT_EQ(Hdf5Version(), headers);
}

TEST(H5Output, RoundTripIsExact) {
  TempDir dir;
  const std::string path = dir.File("run.h5");
  const auto records = MakeRecords();
  const auto nested = std::vector<EpisodeRecord>{MakeRecord(0, 2, 2, 3), MakeRecord(1, 9, 2, 3)};
  {
    auto out = H5Output::Create(path, SmallChunks());
    out->WriteProvenance(MakeProvenance());
    auto root = out->BeginSet("/", MakeInfo());
    // A second set, left unfinished: Commit must finish it.
    auto other = out->BeginSet("/calibration/train", MakeInfo(2, 3));
    for (size_t e = 0; e < records.size(); ++e) {
      root->Append(records[e]);
      if (e < nested.size()) other->Append(nested[e]);
    }
    EXPECT_EQ(root->num_episodes(), static_cast<int64_t>(records.size()));
    root->Finish();
    root->Finish();  // idempotent
    out->Commit();
    EXPECT_FALSE(Exists(out->temp_path()));
    EXPECT_THROW(root->Append(records[0]), std::logic_error);
  }
  ASSERT_TRUE(Exists(path));
  // Keeps a copy for checking outside tools against (e.g. the h5py example in
  // docs/file_format.md): ENDOCP_H5_TEST_KEEP=/tmp/run.h5 ./test_h5_output
  if (const char* keep = std::getenv("ENDOCP_H5_TEST_KEEP")) {
    std::filesystem::copy_file(path, keep, std::filesystem::copy_options::overwrite_existing);
  }

  auto reader = EpisodeSetReader::Open(path);
  const EpisodeSetSummary& sum = reader->summary();
  EXPECT_EQ(sum.num_agents, kN);
  EXPECT_EQ(sum.horizon, kH);
  EXPECT_EQ(sum.num_episodes, static_cast<int64_t>(records.size()));
  EXPECT_EQ(sum.num_rows, TotalRows(records));
  EXPECT_EQ(sum.max_episode_rows, 20);
  EXPECT_EQ(sum.format_version, kH5FormatVersion);
  const EpisodeSetInfo want_info = MakeInfo();
  EXPECT_EQ(reader->info().q, want_info.q);
  EXPECT_EQ(reader->info().uses_cp, want_info.uses_cp);
  EXPECT_EQ(reader->info().dt, want_info.dt);
  EXPECT_EQ(reader->info().description, want_info.description);

  EpisodeRecord got;  // unallocated: ReadEpisode sizes it
  for (const auto& want : records) {
    EXPECT_EQ(reader->EpisodeRows(want.episode_index), want.num_rows);
    reader->ReadEpisode(want.episode_index, got);
    ExpectSameRecord(want, got);
  }
  // Out of order too: episodes are independent hyperslabs.
  reader->ReadEpisode(3, got);
  ExpectSameRecord(records[3], got);
  EXPECT_THROW(reader->ReadEpisode(static_cast<int64_t>(records.size()), got), std::out_of_range);
  EXPECT_THROW(reader->ReadEpisode(-1, got), std::out_of_range);

  auto nested_reader = EpisodeSetReader::Open(path, "/calibration/train");
  ASSERT_EQ(nested_reader->summary().num_episodes, 2);
  for (const auto& want : nested) {
    nested_reader->ReadEpisode(want.episode_index, got);
    ExpectSameRecord(want, got);
  }

  const RunProvenance want_p = MakeProvenance();
  const RunProvenance p = ReadRunProvenance(path);
  EXPECT_EQ(p.version, want_p.version);
  EXPECT_EQ(p.git_commit, want_p.git_commit);
  EXPECT_EQ(p.config_text, want_p.config_text);
  EXPECT_EQ(p.library_versions, want_p.library_versions);
  EXPECT_EQ(p.seed, want_p.seed);
}

TEST(H5Output, LayoutMatchesTheSpecification) {
  TempDir dir;
  const std::string path = dir.File("layout.h5");
  const auto records = MakeRecords();
  WriteFile(path, records);
  const auto s = static_cast<hsize_t>(TotalRows(records));
  const auto e = static_cast<hsize_t>(records.size());
  const hsize_t n = kN, h = kH, c = kChunkRows;

  RawFile f(path);
  ASSERT_GE(f.id, 0);
  struct Expect {
    const char* name;
    const char* type;
    Shape shape;
    Shape chunk;
  };
  const Expect expected[] = {
      {"state", "f8", {s, n, 4}, {c, n, 4}},
      {"control", "f8", {s, n, 2}, {c, n, 2}},
      {"prediction", "f8", {s, n, h, 2}, {c, n, h, 2}},
      {"solve_status", "e1", {s, n}, {c, n}},
      {"solve_iterations", "i2", {s, n}, {c, n}},
      {"slack", "f8", {s, n}, {c, n}},
      {"episode_offset", "i8", {e + 1}, {c}},
      {"collided", "i1", {e, n}, {c, n}},
      {"reached_goal", "i1", {e, n}, {c, n}},
      {"success", "i1", {e}, {c}},
      {"nav_time", "f8", {e, n}, {c, n}},
      {"deviation", "f8", {e, n}, {c, n}},
      {"solver_failures", "i4", {e, n}, {c, n}},
      {"solves", "i4", {e, n}, {c, n}},
      {"predictor_failures", "i4", {e, n}, {c, n}},
      {"min_distance", "f8", {e}, {c}},
      {"status", "e1", {e}, {c}},
      {"episode_index", "i8", {e}, {c}},
      {"start", "f8", {e, n, 2}, {c, n, 2}},
      {"goal", "f8", {e, n, 2}, {c, n, 2}},
      {"scores", "f8", {e, n, h}, {c, n, h}},
  };
  for (const Expect& x : expected) {
    SCOPED_TRACE(x.name);
    Shape max_dims;
    EXPECT_EQ(Dims(f.id, x.name, &max_dims), x.shape);
    EXPECT_EQ(max_dims[0], H5S_UNLIMITED);
    EXPECT_EQ(DatasetType(f.id, x.name), x.type);
    bool shuffle = false, deflate = false;
    EXPECT_EQ(ChunkDims(f.id, x.name, &shuffle, &deflate), x.chunk);
    EXPECT_TRUE(shuffle);
    EXPECT_TRUE(deflate);
  }
  EXPECT_EQ(Dims(f.id, "q"), (Shape{n, h}));
  EXPECT_EQ(DatasetType(f.id, "q"), "f8");
  EXPECT_EQ(Dims(f.id, "uses_cp"), (Shape{n}));
  EXPECT_EQ(DatasetType(f.id, "uses_cp"), "i1");
  // Wall time is kept out so files are byte-identical.
  EXPECT_EQ(H5Lexists(f.id, "solve_time", H5P_DEFAULT), 0);
  // Columnar: the root holds exactly the datasets above, q, uses_cp, row_size and the
  // eight dimension scales (no group per episode).
  H5G_info_t info;
  ASSERT_GE(H5Gget_info(f.id, &info), 0);
  EXPECT_EQ(info.nlinks, std::size(expected) + 3 + 8);

  EXPECT_EQ(EnumLabels(f.id, "solve_status"),
            (std::vector<std::string>{"converged", "acceptable", "max_iterations",
                                      "numerical_failure", "invalid_input", "not_solved"}));
  EXPECT_EQ(EnumLabels(f.id, "status"),
            (std::vector<std::string>{"all_at_goal", "collision", "timeout",
                                      "non_finite_state"}));

  std::vector<int64_t> want_offsets = {0};
  for (const auto& r : records) want_offsets.push_back(want_offsets.back() + r.num_rows);
  EXPECT_EQ(ReadOffsets(f.id), want_offsets);

  const RunProvenance p = MakeProvenance();
  EXPECT_EQ(AttrType(f.id, "num_agents"), "i4");
  EXPECT_EQ(IntAttr(f.id, "num_agents"), kN);
  EXPECT_EQ(AttrType(f.id, "horizon"), "i4");
  EXPECT_EQ(IntAttr(f.id, "horizon"), kH);
  EXPECT_EQ(AttrType(f.id, "dt"), "f8");
  EXPECT_EQ(AttrType(f.id, "format_version"), "i4");
  EXPECT_EQ(IntAttr(f.id, "format_version"), kH5FormatVersion);
  EXPECT_EQ(StringAttr(f.id, "description"), MakeInfo().description);
  EXPECT_EQ(StringAttr(f.id, "version"), p.version);
  EXPECT_EQ(StringAttr(f.id, "git_commit"), p.git_commit);
  EXPECT_EQ(StringAttr(f.id, "config"), p.config_text);
  EXPECT_EQ(StringAttr(f.id, "library_versions"), p.library_versions);
  EXPECT_EQ(AttrType(f.id, "seed"), "u8");
  uint64_t seed = 0;
  const hid_t a = H5Aopen(f.id, "seed", H5P_DEFAULT);
  H5Aread(a, H5T_NATIVE_UINT64, &seed);
  H5Aclose(a);
  EXPECT_EQ(seed, p.seed);
}

TEST(H5Output, SameInputGivesByteIdenticalFiles) {
  TempDir dir;
  const auto records = MakeRecords();
  WriteFile(dir.File("a.h5"), records);
  // Object timestamps have one-second resolution: let the clock tick so that any that
  // slipped into the file would differ.
  const auto start = std::chrono::system_clock::to_time_t(std::chrono::system_clock::now());
  while (std::chrono::system_clock::to_time_t(std::chrono::system_clock::now()) == start) {
    std::this_thread::sleep_for(std::chrono::milliseconds(20));
  }
  WriteFile(dir.File("b.h5"), records);
  const std::string a = ReadAll(dir.File("a.h5")), b = ReadAll(dir.File("b.h5"));
  ASSERT_GT(a.size(), 1000u);
  EXPECT_EQ(a.size(), b.size());
  EXPECT_TRUE(a == b) << "files differ";

  // Changing one value must change the file (the comparison above is not vacuous).
  auto changed = records;
  changed[4].slack[0] += 1.0;
  WriteFile(dir.File("c.h5"), changed);
  EXPECT_FALSE(ReadAll(dir.File("c.h5")) == a);
}

// The writer filters chunks itself and stores them with H5Dwrite_chunk; HDF5's own path
// (rows through H5Dwrite and its filters) is the reference. Both, and the staged path with
// the compression on other threads in another order, must hold the same records, for every
// filter setting: chunks that split episodes, episodes over several chunks, partial last
// chunks and episode_offset rewritten on every episode. Direct and staged writes must give
// the same file byte for byte; without deflate, so must HDF5's path (with deflate its zlib
// writes other streams than the writer's libdeflate, engine/chunk_filters.h).
TEST(H5Output, DirectChunkWritesHoldWhatHdf5sFiltersWrite) {
  TempDir dir;
  const auto records = MakeRecords();
  struct Case {
    int chunk_rows, deflate;
    bool checksum;
  };
  for (const Case c : {Case{kChunkRows, 4, true}, Case{kChunkRows, 4, false},
                       Case{kChunkRows, 0, true}, Case{3, 9, true}, Case{1024, 1, true}}) {
    SCOPED_TRACE(::testing::Message() << "chunk_rows " << c.chunk_rows << ", deflate "
                                      << c.deflate << ", checksum " << c.checksum);
    H5Settings s;
    s.chunk_rows = c.chunk_rows;
    s.deflate_level = c.deflate;
    s.checksum = c.checksum;
    H5Settings reference = s;
    reference.direct_chunk_write = false;
    WriteFile(dir.File("hdf5.h5"), records, reference);
    WriteFile(dir.File("direct.h5"), records, s);

    auto out = H5Output::Create(dir.File("staged.h5"), s);
    out->WriteProvenance(MakeProvenance());
    auto writer = out->BeginSet("/", MakeInfo());
    std::vector<std::unique_ptr<EpisodeChunks>> chunks;
    for (const auto& r : records) {
      chunks.push_back(writer->NewChunks());
      ASSERT_NE(chunks.back(), nullptr);
      writer->Stage(r, *chunks.back());
    }
    std::vector<std::thread> encoders;
    for (size_t i = chunks.size(); i-- > 0;) encoders.emplace_back([&, i] { chunks[i]->Encode(); });
    for (auto& t : encoders) t.join();
    for (size_t i = 0; i < records.size(); ++i) writer->AppendStaged(records[i], *chunks[i]);
    writer->Finish();
    out->Commit();

    const std::string direct = ReadAll(dir.File("direct.h5"));
    ASSERT_GT(direct.size(), 1000u);
    EXPECT_TRUE(ReadAll(dir.File("staged.h5")) == direct) << "staged and direct writes differ";
    if (c.deflate == 0) {
      EXPECT_TRUE(ReadAll(dir.File("hdf5.h5")) == direct) << "direct writes differ from HDF5's";
    }
    for (const char* name : {"hdf5.h5", "direct.h5", "staged.h5"}) {
      SCOPED_TRACE(name);
      auto reader = EpisodeSetReader::Open(dir.File(name));
      ASSERT_EQ(reader->summary().num_episodes, static_cast<int64_t>(records.size()));
      EpisodeRecord got;
      for (const auto& want : records) {
        reader->ReadEpisode(want.episode_index, got);
        ExpectSameRecord(want, got);
      }
    }
  }
}

TEST(H5Output, StagedChunksMustBeAppendedInTheirOrder) {
  TempDir dir;
  const auto records = MakeRecords();
  auto out = H5Output::Create(dir.File("x.h5"), SmallChunks());
  auto writer = out->BeginSet("/", MakeInfo());
  auto first = writer->NewChunks(), second = writer->NewChunks();
  writer->Stage(records[0], *first);
  writer->Stage(records[1], *second);
  first->Encode();
  second->Encode();
  EXPECT_THROW(writer->AppendStaged(records[1], *second), std::logic_error);
  EXPECT_THROW(writer->AppendStaged(records[0], *second), std::logic_error);
  writer->AppendStaged(records[0], *first);
  writer->AppendStaged(records[1], *second);
  EXPECT_EQ(writer->num_episodes(), 2);
}

TEST(H5Output, UncommittedOutputLeavesNothing) {
  TempDir dir;
  const std::string path = dir.File("never.h5");
  std::string temp;
  {
    auto out = H5Output::Create(path, SmallChunks());
    temp = out->temp_path();
    EXPECT_EQ(temp.rfind(path + ".tmp-", 0), 0u) << temp;
    EXPECT_TRUE(Exists(temp));
    EXPECT_FALSE(Exists(path));
    out->WriteProvenance(MakeProvenance());
    auto writer = out->BeginSet("/", MakeInfo());
    for (const auto& r : MakeRecords()) writer->Append(r);
    // The writer outlives the output: using it afterwards must fail cleanly.
    out.reset();
    EXPECT_THROW(writer->Append(MakeRecord(10, 3)), std::logic_error);
    EXPECT_THROW(writer->Finish(), std::logic_error);
  }
  EXPECT_FALSE(Exists(path));
  EXPECT_FALSE(Exists(temp));
  EXPECT_TRUE(std::filesystem::is_empty(dir.path()));
}

TEST(H5Output, CommitReplacesAnExistingFile) {
  TempDir dir;
  const std::string path = dir.File("run.h5");
  { std::ofstream(path) << "old contents"; }
  WriteFile(path, MakeRecords());
  EXPECT_EQ(EpisodeSetReader::Open(path)->summary().num_episodes, 10);
}

TEST(H5Output, MissingDirectoryIsReportedWithThePath) {
  TempDir dir;
  const std::string missing = dir.File("no/such/dir/run.h5");
  try {
    H5Output::Create(missing, H5Settings());
    FAIL() << "expected an error";
  } catch (const std::runtime_error& err) {
    EXPECT_THAT(err.what(), HasSubstr("cannot write output '" + missing + "'"));
    EXPECT_THAT(err.what(), HasSubstr("does not exist"));
  }

  const std::string file = dir.File("plain");
  { std::ofstream(file) << "x"; }
  try {
    H5Output::Create(file + "/run.h5", H5Settings());
    FAIL() << "expected an error";
  } catch (const std::runtime_error& err) {
    EXPECT_THAT(err.what(), HasSubstr(file + "/run.h5"));
    EXPECT_THAT(err.what(), HasSubstr("not a directory"));
  }
}

TEST(H5Output, UnwritableDirectoryIsReportedWithThePath) {
  TempDir dir;
  const std::string locked = dir.File("locked");
  ASSERT_EQ(mkdir(locked.c_str(), 0555), 0);
  chmod(locked.c_str(), 0555);
  if (access(locked.c_str(), W_OK) == 0) {
    // Root ignores directory permissions (CI runs as root); /proc refuses new files even
    // to root, so the failure must still name the path.
    try {
      H5Output::Create("/proc/endocp-run.h5", H5Settings());
      FAIL() << "expected an error";
    } catch (const std::runtime_error& err) {
      EXPECT_THAT(err.what(), HasSubstr("/proc/endocp-run.h5"));
    }
    return;
  }
  try {
    H5Output::Create(locked + "/run.h5", H5Settings());
    FAIL() << "expected an error";
  } catch (const std::runtime_error& err) {
    EXPECT_THAT(err.what(), HasSubstr(locked + "/run.h5"));
    EXPECT_THAT(err.what(), HasSubstr("not writable"));
  }
}

TEST(H5Output, RejectsRecordsOutOfOrderOrMisshapen) {
  TempDir dir;
  auto out = H5Output::Create(dir.File("bad.h5"), SmallChunks());
  auto writer = out->BeginSet("/", MakeInfo());
  EXPECT_THROW(writer->Append(MakeRecord(1, 3)), std::invalid_argument);
  EXPECT_THROW(writer->Append(MakeRecord(0, 3, kN + 1, kH)), std::invalid_argument);
  EpisodeRecord empty = MakeRecord(0, 3);
  empty.num_rows = 0;
  EXPECT_THROW(writer->Append(empty), std::invalid_argument);
  writer->Append(MakeRecord(0, 3));  // a rejected record leaves the set usable
  EXPECT_EQ(writer->num_episodes(), 1);
  EXPECT_THROW(out->BeginSet("/", MakeInfo()), std::runtime_error);  // "/" holds a set
  EpisodeSetInfo wrong = MakeInfo();
  wrong.q.pop_back();
  EXPECT_THROW(out->BeginSet("/other", wrong), std::invalid_argument);
}

// ---------------------------------------------------------------------------------------
// Reader validation, on files broken with the raw API.

// Writes a good file, applies `breakit` to it with the raw API and returns Open's message.
template <typename F>
std::string OpenError(const TempDir& dir, const std::string& name, F breakit) {
  const std::string path = dir.File(name);
  WriteFile(path, MakeRecords());
  {
    RawFile f(path, H5F_ACC_RDWR);
    breakit(f.id);
  }
  try {
    EpisodeSetReader::Open(path);
  } catch (const std::runtime_error& err) {
    EXPECT_THAT(err.what(), HasSubstr(path));
    return err.what();
  }
  ADD_FAILURE() << "Open accepted a broken file";
  return "";
}

void Replace(hid_t file, const char* name, hid_t type, const Shape& shape, const void* data) {
  ASSERT_GE(H5Ldelete(file, name, H5P_DEFAULT), 0);
  const hid_t space = H5Screate_simple(static_cast<int>(shape.size()), shape.data(), nullptr);
  const hid_t d = H5Dcreate2(file, name, type, space, H5P_DEFAULT, H5P_DEFAULT, H5P_DEFAULT);
  ASSERT_GE(d, 0);
  if (data != nullptr) H5Dwrite(d, type, H5S_ALL, H5S_ALL, H5P_DEFAULT, data);
  H5Dclose(d);
  H5Sclose(space);
}

TEST(EpisodeSetReader, RejectsMissingDataset) {
  TempDir dir;
  const std::string msg = OpenError(dir, "missing.h5", [](hid_t f) {
    ASSERT_GE(H5Ldelete(f, "slack", H5P_DEFAULT), 0);
  });
  EXPECT_THAT(msg, HasSubstr("dataset '/slack': expected float64"));
  EXPECT_THAT(msg, HasSubstr("found no such dataset"));
}

TEST(EpisodeSetReader, RejectsFilesWithoutPredictorFailures) {
  TempDir dir;
  const std::string msg = OpenError(dir, "no_predictor_failures.h5", [](hid_t f) {
    ASSERT_GE(H5Ldelete(f, "predictor_failures", H5P_DEFAULT), 0);
  });
  EXPECT_THAT(msg, HasSubstr("dataset '/predictor_failures': expected int32"));
  EXPECT_THAT(msg, HasSubstr("found no such dataset"));
  const std::string dtype = OpenError(dir, "predictor_failures_dtype.h5", [](hid_t f) {
    Replace(f, "predictor_failures", H5T_STD_I16LE, {10, kN}, nullptr);
  });
  EXPECT_THAT(dtype, HasSubstr("dataset '/predictor_failures': expected int32 of shape"));
  EXPECT_THAT(dtype, HasSubstr("found int16"));
}

TEST(EpisodeSetReader, RejectsWrongDtype) {
  TempDir dir;
  const auto s = static_cast<hsize_t>(TotalRows(MakeRecords()));
  const std::string msg = OpenError(dir, "dtype.h5", [&](hid_t f) {
    Replace(f, "solve_iterations", H5T_STD_I32LE, {s, kN}, nullptr);
  });
  EXPECT_THAT(msg, HasSubstr("dataset '/solve_iterations': expected int16 of shape"));
  EXPECT_THAT(msg, HasSubstr("found int32"));
}

TEST(EpisodeSetReader, RejectsEnumWithOtherLabels) {
  TempDir dir;
  const std::string msg = OpenError(dir, "enum.h5", [](hid_t f) {
    const hid_t t = H5Tenum_create(H5T_STD_I8LE);
    const char* names[] = {"all_at_goal", "collision", "timeout", "crashed"};
    for (int8_t v = 0; v < 4; ++v) H5Tenum_insert(t, names[v], &v);
    Replace(f, "status", t, {10}, nullptr);
    H5Tclose(t);
  });
  EXPECT_THAT(msg, HasSubstr("dataset '/status': expected enum int8 {all_at_goal=0"));
  EXPECT_THAT(msg, HasSubstr("crashed=3"));
}

TEST(EpisodeSetReader, RejectsWrongShape) {
  TempDir dir;
  const auto s = static_cast<hsize_t>(TotalRows(MakeRecords()));
  const std::string msg = OpenError(dir, "shape.h5", [&](hid_t f) {
    Replace(f, "control", H5T_IEEE_F64LE, {s, kN, 3}, nullptr);
  });
  EXPECT_THAT(msg, HasSubstr("dataset '/control': expected float64 of shape (" +
                             std::to_string(s) + ", 3, 2), found float64 of shape (" +
                             std::to_string(s) + ", 3, 3)"));
}

TEST(EpisodeSetReader, RejectsCorruptOffsets) {
  TempDir dir;
  const auto records = MakeRecords();
  const int64_t s = TotalRows(records);
  std::vector<int64_t> offsets = {0};
  for (const auto& r : records) offsets.push_back(offsets.back() + r.num_rows);
  const hsize_t len = offsets.size();

  auto not_monotone = offsets;
  std::swap(not_monotone[3], not_monotone[4]);
  std::string msg = OpenError(dir, "order.h5", [&](hid_t f) {
    Replace(f, "episode_offset", H5T_STD_I64LE, {len}, not_monotone.data());
  });
  EXPECT_THAT(msg, HasSubstr("dataset '/episode_offset': expected strictly increasing"));
  EXPECT_THAT(msg, HasSubstr("offset[4] = " + std::to_string(not_monotone[4])));

  auto too_far = offsets;
  too_far.back() = s + 5;
  msg = OpenError(dir, "far.h5", [&](hid_t f) {
    Replace(f, "episode_offset", H5T_STD_I64LE, {len}, too_far.data());
  });
  EXPECT_THAT(msg, HasSubstr("dataset '/episode_offset': expected offsets at most S = " +
                             std::to_string(s)));

  auto short_end = offsets;
  short_end.back() = s - 1;
  msg = OpenError(dir, "short.h5", [&](hid_t f) {
    Replace(f, "episode_offset", H5T_STD_I64LE, {len}, short_end.data());
  });
  EXPECT_THAT(msg, HasSubstr("found offset[10] = " + std::to_string(s - 1)));

  // E + 1 offsets must match the per-episode datasets' E.
  msg = OpenError(dir, "count.h5", [&](hid_t f) {
    Replace(f, "episode_offset", H5T_STD_I64LE, {len - 1}, offsets.data());
  });
  EXPECT_THAT(msg, HasSubstr("expected int8 of shape (9, 3)"));
}

TEST(EpisodeSetReader, ReportsMissingFileAndGroup) {
  TempDir dir;
  // A missing file is a bad argument (exit 2 from the commands), named as every command
  // names it.
  try {
    EpisodeSetReader::Open(dir.File("absent.h5"));
    FAIL() << "expected an error";
  } catch (const std::invalid_argument& err) {
    EXPECT_EQ(std::string(err.what()), "'" + dir.File("absent.h5") + "' does not exist");
  }
  const std::string path = dir.File("run.h5");
  WriteFile(path, MakeRecords());
  try {
    EpisodeSetReader::Open(path, "/nope");
    FAIL() << "expected an error";
  } catch (const std::runtime_error& err) {
    EXPECT_THAT(err.what(), HasSubstr(path + ": group '/nope': not found"));
  }
}

// A file whose sets are groups below the root (a run file's layout): reading '/' or a group
// that is not there names the sets, with a calibration set as the example, instead of the
// first attribute '/' lacks.
TEST(EpisodeSetReader, ARootWithoutASetNamesTheSetsBelowIt) {
  TempDir dir;
  const std::string path = dir.File("sets.h5");
  const std::vector<std::string> groups = {"/sets/bcp/tune", "/sets/bcp/test",
                                           "/sets/icp/iter_1/cal", "/sets/icp/iter_1/test"};
  {
    auto out = H5Output::Create(path, SmallChunks());
    out->WriteProvenance(MakeProvenance());
    for (const std::string& g : groups) {
      auto w = out->BeginSet(g, MakeInfo());
      for (const auto& r : MakeRecords()) w->Append(r);
      w->Finish();
    }
    out->Commit();
  }
  for (const std::string& group : {std::string("/"), std::string("/sets/nope")}) {
    SCOPED_TRACE(group);
    try {
      EpisodeSetReader::Open(path, group);
      FAIL() << "expected an error";
    } catch (const std::exception& err) {
      const std::string what = err.what();
      // In name order, as listed: bcp/test, bcp/tune, icp/iter_1/cal, icp/iter_1/test.
      EXPECT_THAT(what, HasSubstr("e.g. --group /sets/icp/iter_1/cal (it holds 4: "
                                  "/sets/bcp/test, /sets/bcp/tune, /sets/icp/iter_1/cal, "
                                  "/sets/icp/iter_1/test)"));
      EXPECT_EQ(dynamic_cast<const SetInputError*>(&err) != nullptr, group == "/") << what;
    }
  }
  for (const std::string& g : groups) EXPECT_NO_THROW(EpisodeSetReader::Open(path, g)) << g;
}

// Memory is bounded by the chunk buffers: many episodes stream through.
TEST(H5Output, ManySmallEpisodes) {
  TempDir dir;
  const std::string path = dir.File("many.h5");
  constexpr int64_t kEpisodes = 20000;
  H5Settings settings;
  settings.chunk_rows = 64;
  int64_t rows = 0;
  {
    auto out = H5Output::Create(path, settings);
    auto writer = out->BeginSet("/", MakeInfo(2, 3));
    EpisodeRecord r = MakeRecord(0, 4, 2, 3);  // one record reused, as workers do
    for (int64_t e = 0; e < kEpisodes; ++e) {
      r.episode_index = e;
      r.num_rows = 1 + static_cast<int>(e % 4);
      r.state[0] = static_cast<double>(e);
      rows += r.num_rows;
      writer->Append(r);
    }
    out->Commit();
  }
  auto reader = EpisodeSetReader::Open(path);
  EXPECT_EQ(reader->summary().num_episodes, kEpisodes);
  EXPECT_EQ(reader->summary().num_rows, rows);
  EXPECT_EQ(reader->summary().max_episode_rows, 4);
  EpisodeRecord got;
  for (int64_t e : {int64_t{0}, int64_t{1}, int64_t{12345}, kEpisodes - 1}) {
    reader->ReadEpisode(e, got);
    EXPECT_EQ(got.episode_index, e);
    EXPECT_EQ(got.num_rows, 1 + static_cast<int>(e % 4));
    EXPECT_EQ(got.state[0], static_cast<double>(e));
  }
  RawFile f(path);
  EXPECT_EQ(Dims(f.id, "state"), (Shape{static_cast<hsize_t>(rows), 2, 4}));
  EXPECT_EQ(Dims(f.id, "episode_offset"), (Shape{kEpisodes + 1}));
  EXPECT_EQ(Dims(f.id, "min_distance"), (Shape{kEpisodes}));
}

TEST(H5Output, EmptySetIsReadable) {
  TempDir dir;
  const std::string path = dir.File("empty.h5");
  {
    auto out = H5Output::Create(path, H5Settings());
    out->BeginSet("/", MakeInfo());
    out->Commit();
  }
  auto reader = EpisodeSetReader::Open(path);
  EXPECT_EQ(reader->summary().num_episodes, 0);
  EXPECT_EQ(reader->summary().num_rows, 0);
}

}  // namespace
}  // namespace endocp
