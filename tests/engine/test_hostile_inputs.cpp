// Hostile inputs, one explicit case each, for every file endocp reads: episode sets (as
// `calibrate` and `train` read them), LSTM model files, config files, and paths that are
// not valid UTF-8. A reader must refuse a bad file with a std::runtime_error that names
// the file, the object (dataset, attribute, group) and what it expected, fast and with
// bounded memory, and never crash; a message without those is a test failure.
//
// The bad files come from the fuzz recipes (tests/fuzz/*_recipe.h), which build them with
// the raw HDF5 API, independently of the writers; the valid files from the real writers.
// Every read runs in a forked child (RunIsolated) under a 1 GiB address-space cap and a
// timeout, so a crash or an unbounded allocation fails one test, not the test program.
#include <fcntl.h>
#include <signal.h>
#include <stdlib.h>
#include <sys/resource.h>
#include <sys/stat.h>
#include <sys/wait.h>
#include <unistd.h>

#include <cmath>
#include <cstdio>
#include <cstring>
#include <filesystem>
#include <fstream>
#include <functional>
#include <limits>
#include <string>
#include <vector>

#include <gmock/gmock.h>
#include <gtest/gtest.h>

#include "common/stopwatch.h"
#include "engine/calibration_reduce.h"
#include "engine/episode_record.h"
#include "engine/episode_set_reader.h"
#include "engine/h5_output.h"
#include "engine/training_data.h"
#include "predictors/lstm_model.h"
#include "tests/fuzz/episode_set_recipe.h"
#include "tests/fuzz/model_file_recipe.h"
#include "tests/scratch.h"

namespace endocp {
namespace {

using ::testing::HasSubstr;
using fuzz::DatasetVariant;
using fuzz::EpisodeSetRecipe;
using fuzz::ModelRecipe;

// Every file of these tests lives in a directory whose name is not valid UTF-8.
class TempDir : public test::NonUtf8TempDir {
 public:
  TempDir() : NonUtf8TempDir("endocp_hostile") {}
};

constexpr bool kAsan = endocp::fuzz::kAsanBuild;

// The all-zero recipe: N = 2, H = 3, E = 2 episodes of 1 and 2 rows, so S = 3.
constexpr int kN = 2, kH = 3, kE = 2, kS = 3;
// A refusal must come fast: within max(1 s, 100 × a valid read of the same small file in
// this process). The ratio keeps the bound meaningful under ASan and on a loaded machine,
// where every read is slower alike; a reader that walks a declared billion episodes or
// rows still takes orders of magnitude longer.
constexpr double kSecondsLimit = 1.0;
constexpr double kTimeRatio = 100.0;
constexpr long kRssGrowthLimitMb = 200;
double TimeLimit();


// ---------------------------------------------------------------------------------------
// Running a reader in a child process

struct Outcome {
  enum Kind { kReturned, kRuntimeError, kInvalidArgument, kOtherException, kBadAlloc, kCrashed };
  Kind kind = kCrashed;
  std::string message;      // what(), or the signal that ended the child
  double seconds = 0;       // wall time of the read
  long rss_growth_mb = 0;   // peak resident memory of the read beyond the child's start
};

std::string Describe(const Outcome& o) {
  static const char* kinds[] = {"returned normally", "threw std::runtime_error",
                                "threw std::invalid_argument", "threw another exception",
                                "threw std::bad_alloc (unbounded)", "crashed"};
  return std::string(kinds[o.kind]) + ": " + o.message;
}

long MaxRssMb() {
  rusage u{};
  getrusage(RUSAGE_SELF, &u);
  return u.ru_maxrss / 1024;
}

size_t VirtualBytes() {
  std::ifstream statm("/proc/self/statm");
  size_t pages = 0;
  statm >> pages;
  return pages * static_cast<size_t>(sysconf(_SC_PAGESIZE));
}

// Runs `read` in a forked child whose address space may grow by at most 1 GiB (outside
// ASan builds, whose shadow memory needs more), with a 30 s alarm.
Outcome RunIsolated(const std::function<void()>& read) {
  int fds[2];
  if (pipe(fds) != 0) return {Outcome::kCrashed, "pipe failed"};
  std::fflush(nullptr);
  const pid_t pid = fork();
  if (pid == 0) {
    close(fds[0]);
    if (!kAsan) {
      rlimit cap{};
      getrlimit(RLIMIT_AS, &cap);
      cap.rlim_cur = VirtualBytes() + (size_t{1} << 30);
      setrlimit(RLIMIT_AS, &cap);
    }
    alarm(30);
    Outcome o;
    const long rss0 = MaxRssMb();
    const Stopwatch clock;
    try {
      read();
      o.kind = Outcome::kReturned;
    } catch (const std::bad_alloc& e) {
      o.kind = Outcome::kBadAlloc;
      o.message = e.what();
    } catch (const std::runtime_error& e) {
      o.kind = Outcome::kRuntimeError;
      o.message = e.what();
    } catch (const std::invalid_argument& e) {
      o.kind = Outcome::kInvalidArgument;
      o.message = e.what();
    } catch (const std::exception& e) {
      o.kind = Outcome::kOtherException;
      o.message = e.what();
    }
    o.seconds = clock.Seconds();
    o.rss_growth_mb = MaxRssMb() - rss0;
    const std::string report = std::to_string(static_cast<int>(o.kind)) + "\n" +
                               std::to_string(o.seconds) + "\n" +
                               std::to_string(o.rss_growth_mb) + "\n" + o.message;
    ssize_t ignored = write(fds[1], report.data(), report.size());
    (void)ignored;
    _exit(0);
  }
  close(fds[1]);
  std::string report;
  char buf[4096];
  ssize_t got;
  while ((got = ::read(fds[0], buf, sizeof(buf))) > 0) report.append(buf, static_cast<size_t>(got));
  close(fds[0]);
  int status = 0;
  waitpid(pid, &status, 0);
  Outcome o;
  if (WIFSIGNALED(status) || report.empty()) {
    o.kind = Outcome::kCrashed;
    o.message = WIFSIGNALED(status) ? std::string("signal ") + strsignal(WTERMSIG(status))
                                    : "no report from the child";
    return o;
  }
  size_t a = report.find('\n'), b = report.find('\n', a + 1), c = report.find('\n', b + 1);
  o.kind = static_cast<Outcome::Kind>(std::stoi(report.substr(0, a)));
  o.seconds = std::stod(report.substr(a + 1, b - a - 1));
  o.rss_growth_mb = std::stol(report.substr(b + 1, c - b - 1));
  o.message = report.substr(c + 1);
  return o;
}

// Expects a refusal whose message holds every one of `parts`, within the time and memory
// limits. A bad file is std::runtime_error (std::invalid_argument is for bad arguments, and
// `endocp` reports the two differently: "failed", exit 1, against "error", exit 2).
void ExpectRefused(const Outcome& o, const std::vector<std::string>& parts) {
  EXPECT_EQ(o.kind, Outcome::kRuntimeError) << Describe(o);
  for (const std::string& p : parts) EXPECT_THAT(o.message, HasSubstr(p));
  EXPECT_LT(o.seconds, TimeLimit()) << Describe(o);
  EXPECT_LT(o.rss_growth_mb, kRssGrowthLimitMb) << Describe(o);
}

void ExpectRead(const Outcome& o) {
  EXPECT_EQ(o.kind, Outcome::kReturned) << Describe(o);
  EXPECT_LT(o.rss_growth_mb, kRssGrowthLimitMb) << Describe(o);
}

// ---------------------------------------------------------------------------------------
// The readers, as `calibrate` and `train` use them

void ReadAllEpisodes(const std::string& path, const std::string& group = "/") {
  auto reader = EpisodeSetReader::Open(path, group);
  EpisodeRecord rec;
  for (int64_t e = 0; e < reader->summary().num_episodes; ++e) reader->ReadEpisode(e, rec);
}

void Calibrate(const std::string& path, const std::string& group = "/") {
  CalibrateFromFile(path, group, ConformalSettings{}, ScoreMode::kPerAgent);
}

void LoadTrainingData(const std::string& path, const std::string& group = "/") {
  TrainingDataSettings s;
  s.paths = {path};
  s.groups = {group};
  H5TrajectorySource source(s);
  Trajectory tr;
  for (int64_t i = 0; i < source.size(); ++i) source.Load(i, tr);
}

// Every reader of an episode set, each isolated.
struct SetOutcomes {
  Outcome open, calibrate, train;
};
SetOutcomes ReadSet(const std::string& path, const std::string& group = "/") {
  return {RunIsolated([&] { ReadAllEpisodes(path, group); }),
          RunIsolated([&] { Calibrate(path, group); }),
          RunIsolated([&] { LoadTrainingData(path, group); })};
}
void ExpectSetRefused(const SetOutcomes& o, const std::vector<std::string>& parts) {
  {
    SCOPED_TRACE("EpisodeSetReader");
    ExpectRefused(o.open, parts);
  }
  {
    SCOPED_TRACE("CalibrateFromFile");
    ExpectRefused(o.calibrate, parts);
  }
  {
    SCOPED_TRACE("H5TrajectorySource");
    ExpectRefused(o.train, parts);
  }
}

std::string Build(const TempDir& dir, const std::string& name, const EpisodeSetRecipe& r) {
  const std::string path = dir.File(name);
  fuzz::BuildEpisodeSet(path, r);
  return path;
}

std::string Dataset(const std::string& name) { return "dataset '/" + name + "'"; }

// The calibration run of the time limit: the median of five isolated calibrations of the
// valid recipe file, measured once per process.
double TimeLimit() {
  static const double limit = [] {
    TempDir dir;
    const std::string path = Build(dir, "reference.h5", EpisodeSetRecipe{});
    std::vector<double> seconds;
    for (int i = 0; i < 5; ++i) seconds.push_back(RunIsolated([&] { Calibrate(path); }).seconds);
    std::sort(seconds.begin(), seconds.end());
    const double l = std::max(kSecondsLimit, kTimeRatio * seconds[2]);
    std::printf("hostile-input time limit: %.3f s (valid read %.4f s)\n", l, seconds[2]);
    return l;
  }();
  return limit;
}

// ---------------------------------------------------------------------------------------
// Episode sets

TEST(HostileEpisodeSet, ValidRecipeIsReadByEveryReader) {
  TempDir dir;
  const std::string path = Build(dir, "valid.h5", EpisodeSetRecipe{});
  const SetOutcomes o = ReadSet(path);
  ExpectRead(o.open);
  ExpectRead(o.calibrate);
  ExpectRead(o.train);
  ExpectRead(RunIsolated([&] { ReadRunProvenance(path); }));
  auto reader = EpisodeSetReader::Open(path);
  EXPECT_EQ(reader->summary().num_agents, kN);
  EXPECT_EQ(reader->summary().horizon, kH);
  EXPECT_EQ(reader->summary().num_episodes, kE);
  EXPECT_EQ(reader->summary().num_rows, kS);
}

TEST(HostileEpisodeSet, TruncatedFile) {
  TempDir dir;
  for (uint16_t keep : {uint16_t{0x0100}, uint16_t{0x8000}, uint16_t{0xFF00}}) {
    EpisodeSetRecipe r;
    r.truncate = keep;
    const std::string path = Build(dir, "truncated-" + std::to_string(keep) + ".h5", r);
    SCOPED_TRACE(path);
    ExpectSetRefused(ReadSet(path), {path, "cannot open", "truncated"});
  }
}

TEST(HostileEpisodeSet, EmptyFileAndNotHdf5) {
  TempDir dir;
  const std::string empty = dir.File("empty.h5");
  std::ofstream(empty).close();
  ExpectSetRefused(ReadSet(empty), {empty, "cannot open", "signature"});
  const std::string text = dir.File("text.h5");
  std::ofstream(text) << "not an HDF5 file\n";
  ExpectSetRefused(ReadSet(text), {text, "cannot open", "signature"});
  ExpectRefused(RunIsolated([&] { ReadRunProvenance(text); }), {text, "cannot open"});
}

TEST(HostileEpisodeSet, MissingDataset) {
  TempDir dir;
  for (int d : {fuzz::kDsSlack, fuzz::kDsScores, fuzz::kDsEpisodeOffset, fuzz::kDsQ}) {
    EpisodeSetRecipe r;
    r.datasets[d].presence = 1;
    const std::string name = fuzz::kEpisodeSetDatasetNames[d];
    const std::string path = Build(dir, "missing-" + name + ".h5", r);
    SCOPED_TRACE(name);
    ExpectSetRefused(ReadSet(path), {path, Dataset(name), "expected", "no such dataset"});
  }
}

TEST(HostileEpisodeSet, WrongDtypes) {
  TempDir dir;
  struct Case {
    int dataset;
    uint8_t type;
    const char* expected;
    const char* found;
  };
  const Case cases[] = {
      {fuzz::kDsState, 1, "expected float64", "found float32"},
      {fuzz::kDsSolveIterations, 2, "expected int16", "found float64"},
      {fuzz::kDsEpisodeOffset, 1, "expected int64", "found uint64"},
      {fuzz::kDsStatus, 2, "expected enum int8 {all_at_goal=0", "crashed=3"},
      {fuzz::kDsSolveStatus, 1, "expected enum int8 {converged=0", "found int8"},
      {fuzz::kDsPrediction, 4, "expected float64", "found string"},
      {fuzz::kDsControl, 5, "expected float64", "found compound"},
  };
  for (const Case& c : cases) {
    EpisodeSetRecipe r;
    r.datasets[c.dataset].type = c.type;
    const std::string name = fuzz::kEpisodeSetDatasetNames[c.dataset];
    const std::string path = Build(dir, "dtype-" + name + ".h5", r);
    SCOPED_TRACE(name);
    ExpectSetRefused(ReadSet(path), {path, Dataset(name), c.expected, c.found});
  }
}

TEST(HostileEpisodeSet, WrongShapes) {
  TempDir dir;
  struct Case {
    int dataset;
    uint8_t shape;
    std::string expected, found;
  };
  const std::string s = std::to_string(kS), e = std::to_string(kE);
  const Case cases[] = {
      {fuzz::kDsPrediction, 3, "expected float64 of shape (" + s + ", 2, 3, 2)",
       "found float64 of shape (" + s + ", 2, 3, 3)"},
      {fuzz::kDsControl, 1, "expected float64 of shape (" + s + ", 2, 2)",
       "found float64 of shape (" + s + ", 2, 2, 2)"},
      {fuzz::kDsScores, 4, "expected float64 of shape (" + e + ", 2, 3)",
       "found float64 of shape (" + std::to_string(kE + 1) + ", 2, 3)"},
      {fuzz::kDsQ, 2, "expected float64 of shape (2, 3)", "found float64 of shape (2,)"},
      {fuzz::kDsStatus, 7, "expected enum int8", "of shape ()"},
  };
  for (const Case& c : cases) {
    EpisodeSetRecipe r;
    r.datasets[c.dataset].shape = c.shape;
    const std::string name = fuzz::kEpisodeSetDatasetNames[c.dataset];
    const std::string path = Build(dir, "shape-" + name + ".h5", r);
    SCOPED_TRACE(name);
    ExpectSetRefused(ReadSet(path), {path, Dataset(name), c.expected, c.found});
  }
}

TEST(HostileEpisodeSet, OtherFormatVersions) {
  TempDir dir;
  for (uint8_t v : {uint8_t{1}, uint8_t{2}, uint8_t{3}}) {  // 1, one newer than ours, 0
    EpisodeSetRecipe r;
    r.version = v;
    const std::string path = Build(dir, "version-" + std::to_string(v) + ".h5", r);
    SCOPED_TRACE(path);
    ExpectSetRefused(ReadSet(path), {path, "attribute 'format_version'", "expected"});
  }
}

// Each older version is refused with what it lacks (the reader's message, docs/file_format.md).
TEST(HostileEpisodeSet, OlderFormatVersionsSayWhatTheyLack) {
  TempDir dir;
  const std::pair<int, const char*> older[] = {
      {1, "without the 'scores' and 'predictor_failures' datasets"},
      {2, "without the self-description: units, dimension scales and 'row_size'"}};
  for (const auto& [version, lacks] : older) {
    const std::string path = Build(dir, "old-" + std::to_string(version) + ".h5",
                                   EpisodeSetRecipe{});
    {
      const hid_t file = H5Fopen(path.c_str(), H5F_ACC_RDWR, H5P_DEFAULT);
      ASSERT_GE(file, 0);
      const hid_t attr = H5Aopen(file, "format_version", H5P_DEFAULT);
      ASSERT_GE(attr, 0);
      const int32_t v = version;
      ASSERT_GE(H5Awrite(attr, H5T_NATIVE_INT32, &v), 0);
      H5Aclose(attr);
      H5Fclose(file);
    }
    SCOPED_TRACE(path);
    ExpectSetRefused(ReadSet(path), {path, "attribute 'format_version'",
                                     "expected 3, found " + std::to_string(version), lacks});
  }
}

TEST(HostileEpisodeSet, CorruptOffsets) {
  TempDir dir;
  struct Case {
    uint8_t mode;
    const char* expected;
  };
  const Case cases[] = {{1, "expected offset[0] = 0"},
                        {2, "expected strictly increasing offsets"},
                        {4, "expected offsets at most S"},
                        {6, "expected offsets at most S"},
                        {7, "expected strictly increasing offsets"}};
  for (const Case& c : cases) {
    EpisodeSetRecipe r;
    r.episodes = 3;  // 5 episodes
    r.offsets = c.mode;
    const std::string path = Build(dir, "offsets-" + std::to_string(c.mode) + ".h5", r);
    SCOPED_TRACE(c.expected);
    ExpectSetRefused(ReadSet(path), {path, Dataset("episode_offset"), c.expected});
  }
}

// E = 10^9 in every extent, with nothing or only a prefix of the offsets written: Open must
// notice within the first block of offsets, not scan or allocate 8 GB.
TEST(HostileEpisodeSet, BillionEpisodesDeclaredFailFastWithBoundedMemory) {
  TempDir dir;
  for (uint8_t layout : {uint8_t{0}, uint8_t{2}, uint8_t{3}, uint8_t{5}, uint8_t{13}}) {
    EpisodeSetRecipe r;
    r.episodes = 4;  // E = 10^9
    for (DatasetVariant& d : r.datasets) d.layout = layout;
    const std::string path = Build(dir, "e1e9-layout" + std::to_string(layout) + ".h5", r);
    SCOPED_TRACE("layout " + std::to_string(layout));
    // Refused by the shape checks ("expected ...") or, where the extents are consistent, by
    // the chunk index check: the stored chunks are far fewer than the extent implies.
    const SetOutcomes o = ReadSet(path);
    ExpectSetRefused(o, {path, "dataset '"});
  }
}

// Two offsets, [0, 10^9, ...], and extents of 10^9 rows with no chunk written: a valid-looking
// file of a few kilobytes whose first episode has 10^9 rows. Reading it must fail fast
// instead of allocating the record for it (10^9 x (N x 4 + N x 2 + N x H x 2 + ...) doubles).
TEST(HostileEpisodeSet, BillionRowEpisodeFailsFastWithBoundedMemory) {
  TempDir dir;
  EpisodeSetRecipe r;
  r.rows = 61;
  const std::string path = Build(dir, "episode-1e9-rows.h5", r);
  const SetOutcomes o = ReadSet(path);
  ExpectSetRefused(o, {path, "episode"});
}

// num_agents and horizon that make (N, H) absurd: the reader must check them (and the shape
// of 'q') before sizing anything by them.
TEST(HostileEpisodeSet, AbsurdAgentCountOrHorizonFailFastWithBoundedMemory) {
  TempDir dir;
  struct Case {
    const char* name;
    uint8_t agents, horizon, agents_attr;
  };
  const Case cases[] = {{"n-int-max", 9, 0, 0},        // N = 2^31 - 1
                        {"n-2e20", 8, 0, 0},           // N = 2^20
                        {"n-4096-h-1e5", 7, 7, 0},     // N x H = 4 x 10^8
                        {"h-int-max", 0, 6, 0},        // H = 2^31 - 1
                        {"n-int64-2e40", 0, 0, 8}};    // num_agents stored as int64 2^40
  for (const Case& c : cases) {
    EpisodeSetRecipe r;
    r.agents = c.agents;
    r.horizon = c.horizon;
    r.set_attr[fuzz::kAttrNumAgents] = c.agents_attr;
    const std::string path = Build(dir, std::string(c.name) + ".h5", r);
    SCOPED_TRACE(c.name);
    ExpectSetRefused(ReadSet(path), {path});
  }
}

// The string attributes: arrays of strings, variable-length arrays and a type that claims
// 4 GiB per string must be refused by name, never read into a buffer sized for one.
TEST(HostileEpisodeSet, MalformedStringAttributes) {
  TempDir dir;
  for (uint8_t variant : {uint8_t{3}, uint8_t{5}, uint8_t{15}}) {
    EpisodeSetRecipe r;
    r.set_attr[fuzz::kAttrDescription] = variant;
    const std::string path = Build(dir, "description-" + std::to_string(variant) + ".h5", r);
    SCOPED_TRACE("StringAttr variant " + std::to_string(variant));
    ExpectSetRefused(ReadSet(path), {path, "attribute 'description'", "expected"});
  }
  for (uint8_t variant : {uint8_t{3}, uint8_t{5}, uint8_t{15}}) {
    EpisodeSetRecipe r;
    r.root_attr[fuzz::kRootConfig] = variant;
    const std::string path = Build(dir, "config-" + std::to_string(variant) + ".h5", r);
    SCOPED_TRACE("provenance StringAttr variant " + std::to_string(variant));
    ExpectRefused(RunIsolated([&] { ReadRunProvenance(path); }),
                  {path, "attribute 'config'", "expected"});
  }
}

// h5py writes string attributes as variable-length UTF-8 (f.attrs["description"] = "x"), and
// the reader says it accepts variable-length strings "so files edited by other tools still
// read": a set whose description was edited with h5py must still read.
TEST(HostileEpisodeSet, VariableLengthUtf8StringAttributesAreRead) {
  TempDir dir;
  EpisodeSetRecipe r;
  r.set_attr[fuzz::kAttrDescription] = 4;  // scalar variable-length UTF-8 string
  r.root_attr[fuzz::kRootConfig] = 4;
  const std::string path = Build(dir, "vlen-utf8.h5", r);
  const SetOutcomes o = ReadSet(path);
  ExpectRead(o.open);
  ExpectRead(o.calibrate);
  ExpectRead(o.train);
  ExpectRead(RunIsolated([&] { ReadRunProvenance(path); }));
}

// NaN contents. The final row's control and prediction are NaN by design and an episode
// that ended with status non_finite_state may hold non-finite states; a NaN state in an
// episode that ended otherwise is corrupt data, and calibrating or training on it must say
// so instead of producing radii or weights from it.
TEST(HostileEpisodeSet, NanStatesAreReportedByCalibrateAndTrain) {
  TempDir dir;
  EpisodeSetRecipe r;
  r.datasets[fuzz::kDsState].values = 1;   // every state NaN
  r.datasets[fuzz::kDsStatus].values = 4;  // every episode ended all_at_goal
  const std::string path = Build(dir, "nan-state.h5", r);
  {
    SCOPED_TRACE("CalibrateFromFile");
    ExpectRefused(RunIsolated([&] { Calibrate(path); }), {path, "state"});
  }
  {
    SCOPED_TRACE("H5TrajectorySource");
    ExpectRefused(RunIsolated([&] { LoadTrainingData(path); }), {path, "state"});
  }
}

TEST(HostileEpisodeSet, InfinitePredictionsAreReportedByCalibrate) {
  TempDir dir;
  EpisodeSetRecipe r;
  r.episodes = 5;  // 40 episodes, so some have rows beyond the first
  r.datasets[fuzz::kDsPrediction].values = 2;  // every prediction +Inf
  const std::string path = Build(dir, "inf-prediction.h5", r);
  ExpectRefused(RunIsolated([&] { Calibrate(path); }), {path, "prediction", "non-finite"});
}

TEST(HostileEpisodeSet, NonFiniteDtIsRefusedByTrain) {
  TempDir dir;
  for (uint8_t dt : {uint8_t{1}, uint8_t{2}, uint8_t{4}}) {  // NaN, 0, +Inf
    EpisodeSetRecipe r;
    r.dt = dt;
    const std::string path = Build(dir, "dt-" + std::to_string(dt) + ".h5", r);
    ExpectRefused(RunIsolated([&] { LoadTrainingData(path); }), {path, "dt"});
  }
}

TEST(HostileEpisodeSet, NonUtf8GroupAndDatasetNames) {
  TempDir dir;
  EpisodeSetRecipe r;
  r.group = 2;                          // the set lives in "/\xff\xfe"
  r.extras = 1 | 2;                     // plus a dataset and an attribute with such names
  const std::string path = Build(dir, "group.h5", r);
  const SetOutcomes ok = ReadSet(path, "/\xff\xfe");
  ExpectRead(ok.open);
  ExpectRead(ok.calibrate);
  ExpectRead(ok.train);

  r.datasets[fuzz::kDsGoal].presence = 1;
  const std::string broken = Build(dir, "group-missing-goal.h5", r);
  ExpectSetRefused(ReadSet(broken, "/\xff\xfe"), {broken, "dataset '/\xff\xfe/goal'", "no such dataset"});
}

TEST(HostileEpisodeSet, GroupsThatAreNotThere) {
  TempDir dir;
  struct Case {
    uint8_t group;
    const char* expected;
  };
  const Case cases[] = {{4, "group '/absent': not found"},
                        {5, "group '/state'"},
                        {8, "group '/ext'"},
                        {10, "group '/loop'"},
                        {11, "group '/calibration/absent/deeper': not found"}};
  for (const Case& c : cases) {
    EpisodeSetRecipe r;
    r.group = c.group;
    const std::string path = Build(dir, "group-" + std::to_string(c.group) + ".h5", r);
    const std::string read = fuzz::Group(c.group).read;
    SCOPED_TRACE(read);
    ExpectSetRefused(ReadSet(path, read), {path, c.expected});
  }
}

// libhdf5 1.10.8 recurses without end reading a virtual dataset whose source is itself,
// and reads raw data from other files for external storage: the reader should accept only
// the layouts endocp writes (chunked, contiguous, compact) and say which dataset is not.
TEST(HostileEpisodeSet, VirtualAndExternalStorageAreRefused) {
  TempDir dir;
  for (uint8_t layout : {uint8_t{10}, uint8_t{11}}) {  // external file, self-referencing VDS
    EpisodeSetRecipe r;
    r.datasets[fuzz::kDsState].layout = layout;
    const std::string path = Build(dir, "layout-" + std::to_string(layout) + ".h5", r);
    SCOPED_TRACE(layout == 10 ? "external storage" : "virtual dataset");
    ExpectSetRefused(ReadSet(path), {path, Dataset("state")});
  }
}

// A chunk declared 4 GiB whose deflate stream inflates to 64 KiB: libhdf5 1.10.8 reads the
// missing bytes from beyond its buffer (SIGSEGV once a read passes 64 KiB). endocp never
// writes chunks above a few MiB, so the reader can refuse absurd chunk sizes up front.
TEST(HostileEpisodeSet, AbsurdChunkSizesAreRefused) {
  TempDir dir;
  EpisodeSetRecipe r;
  r.episodes = 5;  // 40 episodes of 300 rows: 768 000 bytes of 'state'
  r.rows = 63;
  r.datasets[fuzz::kDsState].layout = 13;
  const std::string path = Build(dir, "giant-chunk.h5", r);
  ExpectSetRefused(ReadSet(path), {path, Dataset("state"), "chunk"});
}

// ---------------------------------------------------------------------------------------
// Model files

std::string BuildModel(const TempDir& dir, const std::string& name, const ModelRecipe& r) {
  const std::string path = dir.File(name);
  fuzz::BuildModelFile(path, r);
  return path;
}

TEST(HostileModelFile, ValidRecipeLoads) {
  TempDir dir;
  const std::string path = BuildModel(dir, "valid.h5", ModelRecipe{});
  ExpectRead(RunIsolated([&] { LoadLstmModel(path); }));
  const auto model = LoadLstmModel(path);
  EXPECT_EQ(model->num_layers(), 2);
  EXPECT_EQ(model->hidden(), 4);
  EXPECT_EQ(model->config().neighbours, 1);
}

TEST(HostileModelFile, TruncatedEmptyAndNotHdf5) {
  TempDir dir;
  ModelRecipe r;
  r.truncate = 0x8000;
  const std::string truncated = BuildModel(dir, "truncated.h5", r);
  ExpectRefused(RunIsolated([&] { LoadLstmModel(truncated); }), {truncated, "file", "truncated"});
  const std::string empty = dir.File("empty.h5");
  std::ofstream(empty).close();
  ExpectRefused(RunIsolated([&] { LoadLstmModel(empty); }), {empty, "not an HDF5 file"});
  const std::string text = dir.File("text.h5");
  std::ofstream(text) << "not a model\n";
  ExpectRefused(RunIsolated([&] { LoadLstmModel(text); }), {text, "not an HDF5 file"});
}

// Dataset slots of ModelRecipe::datasets.
constexpr int kInputStd = 1, kW0Input = 4, kW1Recurrent = 4 + 3 + 1, kOutWeight = 16;

TEST(HostileModelFile, MissingWrongShapeWrongDtypeAndNanDatasets) {
  TempDir dir;
  struct Case {
    const char* name;
    int dataset;
    DatasetVariant variant;
    std::vector<std::string> parts;
  };
  const Case cases[] = {
      {"missing", kW1Recurrent, {1, 0, 0, 0, 0}, {"dataset '/lstm/layer_1/w_recurrent'", "missing"}},
      {"shape", kW0Input, {0, 0, 3, 0, 0}, {"dataset '/lstm/layer_0/w_input'", "expected shape (16, 9), found (16, 10)"}},
      {"rows-1e9", kW0Input, {0, 0, 6, 2, 0}, {"dataset '/lstm/layer_0/w_input'", "expected shape (16, 9), found (1000000000, 9)"}},
      {"dtype", kOutWeight, {0, 2, 0, 0, 0}, {"dataset '/output/weight'", "floating-point"}},
      {"group", kOutWeight, {2, 0, 0, 0, 0}, {"'/output/weight'"}},
      {"nan", kOutWeight, {0, 0, 0, 0, 3}, {"dataset '/output/weight'", "non-finite value nan"}},
      {"std-negative", kInputStd, {0, 0, 0, 0, 6}, {"dataset '/normalization/input_std'", "not > 0"}},
  };
  for (const Case& c : cases) {
    ModelRecipe r;
    r.datasets[c.dataset] = c.variant;
    const std::string path = BuildModel(dir, std::string(c.name) + ".h5", r);
    SCOPED_TRACE(c.name);
    std::vector<std::string> parts = c.parts;
    parts.push_back(path);
    ExpectRefused(RunIsolated([&] { LoadLstmModel(path); }), parts);
  }
}

TEST(HostileModelFile, AbsurdConfigurationsFailFast) {
  TempDir dir;
  struct Case {
    const char* name;
    uint8_t layers, hidden, neighbours;
    const char* expected;
  };
  const Case cases[] = {{"layers-int-max", 6, 0, 0, "num_layers"},
                        {"layers-2e40", 7, 0, 0, "num_layers"},
                        {"hidden-2e20", 0, 6, 0, "hidden"},
                        {"hidden-int-max", 0, 7, 0, "hidden"},
                        {"neighbours-int-max", 0, 0, 5, "neighbours"}};
  for (const Case& c : cases) {
    ModelRecipe r;
    r.layers = c.layers;
    r.hidden = c.hidden;
    r.neighbours = c.neighbours;
    const std::string path = BuildModel(dir, std::string(c.name) + ".h5", r);
    SCOPED_TRACE(c.name);
    ExpectRefused(RunIsolated([&] { LoadLstmModel(path); }), {path, c.expected});
  }
}

TEST(HostileModelFile, MalformedAttributes) {
  TempDir dir;
  struct Case {
    int attr;
    uint8_t variant;
    std::vector<std::string> parts;
  };
  const Case cases[] = {
      {fuzz::kMFormat, 3, {"attribute 'format'", "3 strings (expected one)"}},  // array of 3
      {fuzz::kMFormat, 5, {"attribute 'format'", "2 strings (expected one)"}},  // vlen array
      {fuzz::kMFormat, 15, {"attribute 'format'"}},                   // 4 GiB string type
      {fuzz::kMNumLayers, 2, {"attribute 'num_layers'", "integer"}},
      {fuzz::kMDt, 8, {"dt"}},                                         // NaN
      {fuzz::kMFeatureLayout, 6, {"attribute 'feature_layout'", "expected"}},  // not UTF-8
  };
  for (const Case& c : cases) {
    ModelRecipe r;
    r.attr[c.attr] = c.variant;
    const std::string path =
        BuildModel(dir, "attr" + std::to_string(c.attr) + "-" + std::to_string(c.variant) + ".h5", r);
    SCOPED_TRACE(path);
    std::vector<std::string> parts = c.parts;
    parts.push_back(path);
    ExpectRefused(RunIsolated([&] { LoadLstmModel(path); }), parts);
  }
}

TEST(HostileModelFile, NonUtf8GroupNames) {
  TempDir dir;
  ModelRecipe r;
  r.location = 2;  // the model lives in "/\xff\xfe/m"
  const std::string path = BuildModel(dir, "group.h5", r);
  ExpectRead(RunIsolated([&] { LoadLstmModel(path, "/\xff\xfe/m"); }));
  r.datasets[kOutWeight].presence = 1;
  const std::string broken = BuildModel(dir, "group-missing.h5", r);
  ExpectRefused(RunIsolated([&] { LoadLstmModel(broken, "/\xff\xfe/m"); }),
                {broken + ":/\xff\xfe/m", "dataset '/output/weight'", "missing"});
  ExpectRefused(RunIsolated([&] { LoadLstmModel(path, "/\xff\xfe/absent"); }),
                {path, "group '/\xff\xfe/absent'", "missing"});
}

// ---------------------------------------------------------------------------------------
// Paths that are not valid UTF-8, with the real writers

TEST(HostilePaths, EveryReaderReadsFilesAtNonUtf8Paths) {
  TempDir dir;  // its own name holds \xff\xfe
  const std::string set = dir.File("run-\xc3\x28-\xff.h5");
  {
    EpisodeSetInfo info;
    info.num_agents = 2;
    info.horizon = 3;
    info.q.assign(6, 0.1);
    info.uses_cp = {1, 0};
    info.description = "hostile paths";
    auto out = H5Output::Create(set, H5Settings{});
    out->WriteProvenance(RunProvenance{"0.1.0", "test", "[simulate]\n", "hdf5", 5, "", "", ""});
    auto writer = out->BeginSet("/", info);
    for (int e = 0; e < 3; ++e) {
      EpisodeRecord rec;
      rec.Allocate(2, 3, 4);
      rec.episode_index = e;
      rec.num_rows = 2 + e;
      for (size_t i = 0; i < rec.state.size(); ++i) rec.state[i] = 0.1 * static_cast<double>(i);
      writer->Append(rec);
    }
    out->Commit();
  }
  const SetOutcomes o = ReadSet(set);
  ExpectRead(o.open);
  ExpectRead(o.calibrate);
  ExpectRead(o.train);
  EXPECT_EQ(ReadRunProvenance(set).seed, 5u);
  EXPECT_EQ(EpisodeSetReader::Open(set)->summary().num_episodes, 3);

  const std::string model = dir.File("model-\xff\xfe.h5");
  LstmConfig c;
  c.num_layers = 1;
  c.hidden = 2;
  c.neighbours = 0;
  SaveLstmModel(LstmModel(c), model);
  EXPECT_EQ(LoadLstmModel(model)->hidden(), 2);
}

TEST(HostilePaths, ErrorsNameNonUtf8PathsByteForByte) {
  TempDir dir;
  const std::string missing = dir.File("absent-\xff\xfe.h5");
  const std::vector<std::string> parts = {missing};
  // A file that is not there is a bad argument (InputFileError, exit 2 from the commands),
  // named byte for byte like every other.
  const auto expect_missing = [&](const Outcome& o) {
    EXPECT_EQ(o.kind, Outcome::kInvalidArgument) << Describe(o);
    EXPECT_EQ(o.message, "'" + missing + "' does not exist") << Describe(o);
  };
  expect_missing(RunIsolated([&] { EpisodeSetReader::Open(missing); }));
  ExpectRefused(RunIsolated([&] { ReadRunProvenance(missing); }), parts);
  expect_missing(RunIsolated([&] { Calibrate(missing); }));
  expect_missing(RunIsolated([&] { LoadTrainingData(missing); }));
  expect_missing(RunIsolated([&] { LoadLstmModel(missing); }));
  expect_missing(RunIsolated([&] { LoadLstmModel(missing, "/predictors/bcp"); }));
}

}  // namespace
}  // namespace endocp
