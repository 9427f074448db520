// Fuzz target: HDF5 episode sets as `endocp calibrate` and `endocp train` read them.
//
// The first input byte selects the mode (mod 3):
//   0  recipe: the rest is an EpisodeSetRecipe (episode_set_recipe.h), built into a file
//      with the raw HDF5 API: which datasets exist, their dtype, shape, layout and values,
//      the attributes, E up to 10^9 declared, corrupt offsets, truncation, poked bytes;
//   1  raw: the rest is the file itself (libFuzzer mutates real files from the corpus);
//   2  patch: the canonical valid file with edits: a u16 truncation (0 = none), then
//      (u24 position, u8 value) overwrites.
// Then every reader runs on it: EpisodeSetReader::Open + EpisodeRows/ReadEpisode (the
// first 8 episodes and the last, then one past the end), ReadRunProvenance,
// H5TrajectorySource (+ Load), CalibrateFromFile in both score modes. The oracle is
// fuzz_common.h's: errors must be std::exceptions naming the file; plus the invariants
// below and no HDF5 identifier left open.
#include <hdf5.h>

#include <algorithm>
#include <cstdint>
#include <stdexcept>
#include <string>
#include <vector>

#include "engine/calibration_reduce.h"
#include "engine/episode_record.h"
#include "engine/episode_set_reader.h"
#include "engine/training_data.h"
#include "tests/fuzz/episode_set_recipe.h"
#include "tests/fuzz/fuzz_common.h"

namespace {

using namespace endocp;
using namespace endocp::fuzz;

constexpr int64_t kEpisodesRead = 8;  // ReadEpisode on the first 8 and the last episode

void CheckEpisodeSet(const std::string& path, const std::string& group) {
  auto reader = EpisodeSetReader::Open(path, group);
  const EpisodeSetSummary s = reader->summary();
  if (s.num_episodes < 0 || s.num_rows < s.num_episodes || s.num_agents < 1 || s.horizon < 1 ||
      (s.num_episodes > 0 && s.max_episode_rows < 1))
    Finding("EpisodeSetReader::Open accepted an inconsistent summary");
  std::vector<int64_t> episodes;
  for (int64_t e = 0; e < std::min(s.num_episodes, kEpisodesRead); ++e) episodes.push_back(e);
  if (s.num_episodes > kEpisodesRead) episodes.push_back(s.num_episodes - 1);
  EpisodeRecord rec;
  for (int64_t e : episodes) {
    const int rows = reader->EpisodeRows(e);
    reader->ReadEpisode(e, rec);
    if (rows < 1 || rows > s.max_episode_rows || rec.num_rows != rows ||
        rec.num_agents != s.num_agents || rec.horizon != s.horizon)
      Finding("ReadEpisode returned a record that disagrees with the summary");
  }
  reader->ReadEpisode(s.num_episodes, rec);  // must throw std::out_of_range naming the file
  Finding("ReadEpisode(E) did not throw");
}

void CheckTrainingSource(const std::string& path, const std::string& group) {
  TrainingDataSettings t;
  t.paths = {path};
  t.groups = {group};
  t.episode_begin = 0;
  t.episode_end = kEpisodesRead;
  t.cache_bytes = int64_t{1} << 20;
  H5TrajectorySource source(t);
  Trajectory tr;
  for (int64_t i = 0; i < source.size(); ++i) {
    source.Load(i, tr);
    if (tr.num_rows != source.num_rows(i) ||
        tr.state.size() != static_cast<size_t>(tr.num_rows) * tr.num_agents * 4)
      Finding("H5TrajectorySource::Load returned a trajectory of the wrong size");
  }
  if (source.size() > 0) source.Load(0, tr);  // from the cache
}

void RunReaders(const std::string& path, const std::string& group) {
  ExpectCleanOutcome("EpisodeSetReader", path, [&] { CheckEpisodeSet(path, group); });
  ExpectCleanOutcome("ReadRunProvenance", path, [&] { ReadRunProvenance(path); });
  ExpectCleanOutcome("H5TrajectorySource", path, [&] { CheckTrainingSource(path, group); });
  for (ScoreMode mode : {ScoreMode::kPerAgent, ScoreMode::kJoint}) {
    ExpectCleanOutcome("CalibrateFromFile", path, [&] {
      const CalibrationResult r = CalibrateFromFile(path, group, ConformalSettings{}, mode);
      if (r.q.size() != static_cast<size_t>(r.num_agents) * r.horizon)
        Finding("CalibrateFromFile returned q of the wrong size");
    });
  }
  const std::string left = h5b::OpenObjects(true);
  if (!left.empty()) Finding("a reader left HDF5 objects open: " + left);
}

}  // namespace

extern "C" int LLVMFuzzerTestOneInput(const uint8_t* data, size_t size) {
  const Hdf5Input in = MakeHdf5Input(
      "set", data, size,
      [](const std::string& path, const uint8_t* body, size_t n) {
        return BuildEpisodeSet(path, ParseEpisodeSetRecipe(body, n));
      },
      [](const std::string& path) { BuildEpisodeSet(path, EpisodeSetRecipe{}); });
  if (!in.usable) return 0;
  const std::string& path = in.path;
  const std::string& group = in.group;
  RunReaders(path, group);
  return 0;
}
