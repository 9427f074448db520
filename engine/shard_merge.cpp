#include "engine/shard_merge.h"

#include <algorithm>
#include <filesystem>
#include <memory>
#include <set>
#include <sstream>
#include <system_error>

#include <fmt/format.h>
#include <oneapi/tbb/info.h>
#include <oneapi/tbb/parallel_pipeline.h>
#include <oneapi/tbb/task_arena.h>

#include "common/tsan_annotations.h"
#include "engine/episode_set_reader.h"
#include "engine/h5_schema.h"
#include "engine/h5_util.h"

namespace endocp {
namespace {

using h5_detail::CheckId;
using h5_detail::CheckOk;
using h5_detail::Handle;

// The first line where two texts differ, quoted from both, for a message.
std::string FirstDifference(const std::string& a, const std::string& b) {
  std::istringstream sa(a), sb(b);
  std::string la, lb;
  for (int line = 1;; ++line) {
    const bool ha = static_cast<bool>(std::getline(sa, la));
    const bool hb = static_cast<bool>(std::getline(sb, lb));
    if (!ha && !hb) return "the same text";
    if (!ha || !hb || la != lb) {
      return fmt::format("line {}: '{}' against '{}'", line, ha ? la : "(end)",
                         hb ? lb : "(end)");
    }
  }
}

// What differs between two shards' runs, or "" when they are shards of one run.
std::string RunDifference(const RunProvenance& a, const RunProvenance& b) {
  if (a.config_text != b.config_text)
    return "the configuration differs at " + FirstDifference(a.config_text, b.config_text);
  if (a.seed != b.seed) return fmt::format("the seed differs: {} against {}", a.seed, b.seed);
  if (a.shard_run_episodes != b.shard_run_episodes)
    return fmt::format("the run length differs: {} against {} episodes", a.shard_run_episodes,
                       b.shard_run_episodes);
  if (a.version != b.version || a.git_commit != b.git_commit || a.compiler != b.compiler ||
      a.compile_flags != b.compile_flags || a.isa != b.isa)
    return fmt::format("the endocp build differs: {} ({}) against {} ({})", a.version,
                       a.git_commit, b.version, b.git_commit);
  if (a.library_versions != b.library_versions)
    return fmt::format("the libraries differ: '{}' against '{}'", a.library_versions,
                       b.library_versions);
  return "";
}

std::string SetDifference(const EpisodeSetInfo& a, const EpisodeSetInfo& b) {
  if (a.num_agents != b.num_agents || a.horizon != b.horizon)
    return fmt::format("the episode sets differ: N = {}, H = {} against N = {}, H = {}",
                       a.num_agents, a.horizon, b.num_agents, b.horizon);
  if (a.dt != b.dt) return fmt::format("the episode sets' dt differs: {} against {}", a.dt, b.dt);
  if (a.q != b.q) return "the episode sets' radii q differ";
  if (a.uses_cp != b.uses_cp) return "the episode sets' uses_cp differ";
  if (a.description != b.description)
    return fmt::format("the episode sets' descriptions differ: '{}' against '{}'", a.description,
                       b.description);
  return "";
}

std::string StorageDifference(const H5Settings& a, const H5Settings& b) {
  if (a.chunk_rows != b.chunk_rows)
    return fmt::format("the chunk rows differ: {} against {}", a.chunk_rows, b.chunk_rows);
  if (a.deflate_level != b.deflate_level)
    return fmt::format("the deflate levels differ: {} against {}", a.deflate_level,
                       b.deflate_level);
  if (a.checksum != b.checksum)
    return fmt::format("the checksums differ: {} against {}", a.checksum ? "on" : "off",
                       b.checksum ? "on" : "off");
  return "";
}

std::string Range(const ShardInput& s) { return fmt::format("[{}, {})", s.begin, s.end); }

struct Shard {
  ShardInput input;
  RunProvenance provenance;
  EpisodeSetInfo info;
  H5Settings storage;
};

Shard ReadShard(const std::string& path) {
  Shard s;
  s.input.path = path;
  s.provenance = ReadRunProvenance(path);
  const std::unique_ptr<EpisodeSetReader> reader = EpisodeSetReader::Open(path, "/");
  s.info = reader->info();
  s.storage = ReadSetStorage(path, "/");
  const int64_t stored = reader->summary().num_episodes;
  if (s.provenance.is_shard()) {
    s.input.begin = s.provenance.shard_begin;
    s.input.end = s.provenance.shard_end;
  } else {  // a whole run: the shard [0, E) of itself
    s.input.begin = 0;
    s.input.end = stored;
    s.provenance.shard_run_episodes = stored;
  }
  if (s.input.end - s.input.begin != stored) {
    throw std::runtime_error(fmt::format(
        "{}: the shard's range {} names {} episodes, its episode set holds {}", path,
        Range(s.input), s.input.end - s.input.begin, stored));
  }
  return s;
}

}  // namespace

H5Settings ReadSetStorage(const std::string& path, const std::string& group) {
  using namespace h5_detail;
  QuietHdf5();
  Handle fapl = MakeFapl(path, "file", false);
  Handle file(H5Fopen(path.c_str(), H5F_ACC_RDONLY, fapl.get()), H5Fclose);
  if (!file.valid()) {
    throw std::runtime_error(fmt::format("{}: cannot open: {}", path, TakeHdf5Error()));
  }
  const std::string name = JoinPath(NormalizeGroup(group), kStepSpecs[kState].name);
  const std::string what = DatasetWhat(name);
  Handle dset(CheckId(H5Dopen2(file.get(), name.c_str(), H5P_DEFAULT), path, what, "H5Dopen2"),
              H5Dclose);
  Handle dcpl(CheckId(H5Dget_create_plist(dset.get()), path, what, "H5Dget_create_plist"),
              H5Pclose);
  H5Settings s;
  hsize_t chunk[4] = {0, 0, 0, 0};
  if (H5Pget_layout(dcpl.get()) != H5D_CHUNKED || H5Pget_chunk(dcpl.get(), 4, chunk) < 1) {
    H5Eclear2(H5E_DEFAULT);
    throw std::runtime_error(fmt::format("{}: {}: expected a chunked dataset", path, what));
  }
  s.chunk_rows = static_cast<int>(chunk[0]);
  s.deflate_level = 0;
  s.checksum = false;
  const int filters = H5Pget_nfilters(dcpl.get());
  CheckOk(filters < 0 ? -1 : 0, path, what, "H5Pget_nfilters");
  for (int i = 0; i < filters; ++i) {
    unsigned flags = 0, config = 0, cd[8] = {};
    size_t cd_count = 8;
    const H5Z_filter_t id =
        H5Pget_filter2(dcpl.get(), static_cast<unsigned>(i), &flags, &cd_count, cd, 0, nullptr,
                       &config);
    CheckOk(id < 0 ? -1 : 0, path, what, "H5Pget_filter2");
    if (id == H5Z_FILTER_DEFLATE && cd_count >= 1) s.deflate_level = static_cast<int>(cd[0]);
    if (id == H5Z_FILTER_FLETCHER32) s.checksum = true;
  }
  return s;
}

ShardMergePlan PlanShardMerge(const std::vector<std::string>& paths) {
  if (paths.empty()) throw ShardSetError("no shards given");
  std::vector<Shard> shards;
  std::set<std::string> seen;
  for (const std::string& path : paths) {
    if (!seen.insert(path).second)
      throw ShardSetError(fmt::format("{} is given twice", path));
    shards.push_back(ReadShard(path));
  }
  const Shard& first = shards.front();
  for (const Shard& s : shards) {
    std::string d = RunDifference(first.provenance, s.provenance);
    if (d.empty()) d = SetDifference(first.info, s.info);
    if (d.empty()) d = StorageDifference(first.storage, s.storage);
    if (!d.empty()) {
      throw ShardSetError(fmt::format("{} and {} are not shards of one run: {}",
                                      first.input.path, s.input.path, d));
    }
  }
  std::stable_sort(shards.begin(), shards.end(), [](const Shard& a, const Shard& b) {
    return a.input.begin < b.input.begin;
  });
  const int64_t episodes = first.provenance.shard_run_episodes;
  int64_t covered = 0;
  const Shard* previous = nullptr;
  for (const Shard& s : shards) {
    if (s.input.begin > covered) {
      throw ShardSetError(
          previous == nullptr
              ? fmt::format("episodes [0, {}) are in no shard: the first shard, {}, starts at "
                            "{}", s.input.begin, s.input.path, s.input.begin)
              : fmt::format("episodes [{}, {}) are in no shard: a gap between {} {} and {} {}",
                            covered, s.input.begin, previous->input.path, Range(previous->input),
                            s.input.path, Range(s.input)));
    }
    if (s.input.begin < covered) {
      throw ShardSetError(fmt::format("{} {} and {} {} overlap in episodes [{}, {})",
                                      previous->input.path, Range(previous->input), s.input.path,
                                      Range(s.input), s.input.begin,
                                      std::min(covered, s.input.end)));
    }
    covered = s.input.end;
    previous = &s;
  }
  if (covered != episodes) {
    throw ShardSetError(fmt::format(
        "episodes [{}, {}) are in no shard: the run has {} episodes and the last shard, {} {}, "
        "ends at {}", covered, episodes, episodes, previous->input.path, Range(previous->input),
        covered));
  }

  ShardMergePlan plan;
  for (const Shard& s : shards) plan.shards.push_back(s.input);
  plan.provenance = first.provenance;
  plan.provenance.shard_begin = plan.provenance.shard_end = plan.provenance.shard_run_episodes = -1;
  plan.info = first.info;
  plan.info.first_episode_index = 0;
  plan.storage = first.storage;
  plan.episodes = episodes;
  return plan;
}

ShardMergeResult MergeShards(const ShardMergePlan& plan, const std::string& out,
                             const MergeProgress& progress, const std::atomic<bool>* cancel,
                             int threads) {
  for (const ShardInput& s : plan.shards) {
    std::error_code ec;
    if (std::filesystem::equivalent(s.path, out, ec))
      throw std::invalid_argument(fmt::format("--out {} is one of the shards", out));
  }
  if (threads < 0) throw std::invalid_argument("merge: threads must be >= 0");
  std::unique_ptr<H5Output> output = H5Output::Create(out, plan.storage);
  output->WriteProvenance(plan.provenance);
  std::unique_ptr<EpisodeSetWriter> writer = output->BeginSet("/", plan.info);
  ShardMergeResult result = StreamEpisodes(plan, *writer, progress, cancel, threads);
  if (result.cancelled) return result;  // `output` is destroyed uncommitted: nothing is left
  writer->Finish();
  output->Commit();
  return result;
}

ShardMergeResult StreamEpisodes(const ShardMergePlan& plan, EpisodeSetWriter& writer_ref,
                                const MergeProgress& progress, const std::atomic<bool>* cancel,
                                int threads) {
  if (threads < 0) throw std::invalid_argument("merge: threads must be >= 0");
  if (threads == 0) threads = tbb::info::default_concurrency();
  ShardMergeResult result;
  EpisodeSetWriter* writer = &writer_ref;

  // read + stage (in order) -> compress (parallel) -> store (in order). Only about one
  // episode in 13 completes a chunk (1024 rows) and carries its compression, so the
  // pipeline holds 16 episodes per thread for two of them to overlap. Item k uses slot
  // k mod live: the last stage is in order, so item k has left the pipeline before item
  // k + live enters it.
  struct Slot {
    EpisodeRecord record;
    std::unique_ptr<EpisodeChunks> chunks;
  };
  const int live = 16 * threads;
  std::vector<Slot> slots(static_cast<size_t>(live));
  for (Slot& slot : slots) slot.chunks = writer->NewChunks();
  size_t shard = 0;
  std::unique_ptr<EpisodeSetReader> reader;
  int64_t next = 0, in_shard = 0;
  // TSan marks (common/tsan_annotations.h): libtbb's hand-offs are invisible to TSan, so
  // each stage receives the state set up before the pipeline, its serial state and its
  // item, and hands them on.
  [[maybe_unused]] int setup = 0, done = 0;
  auto read = [&](tbb::flow_control& fc) -> Slot* {
    ENDOCP_RECEIVE(&setup);
    ENDOCP_RECEIVE(&next);
    if (next == plan.episodes || (cancel != nullptr && cancel->load())) {
      fc.stop();
      ENDOCP_HAND_OFF(&next);
      ENDOCP_HAND_OFF(&done);
      return nullptr;
    }
    const ShardInput& s = plan.shards[shard];
    if (!reader) reader = EpisodeSetReader::Open(s.path, "/");
    Slot& slot = slots[static_cast<size_t>(next % live)];
    reader->ReadEpisode(in_shard, slot.record);
    const int64_t expected = (s.stored_first >= 0 ? s.stored_first : s.begin) + in_shard;
    if (slot.record.episode_index != expected) {
      throw std::runtime_error(fmt::format(
          "{}: dataset 'episode_index': episode {} of the shard {} holds index {}, expected {}",
          s.path, in_shard, Range(s), slot.record.episode_index, expected));
    }
    slot.record.episode_index = plan.info.first_episode_index + next;
    if (slot.chunks) writer->Stage(slot.record, *slot.chunks);
    ++next;
    if (++in_shard == s.end - s.begin) {
      reader.reset();
      ++shard;
      in_shard = 0;
    }
    ENDOCP_HAND_OFF(&next);
    ENDOCP_HAND_OFF(&slot);
    ENDOCP_HAND_OFF(&done);
    return &slot;
  };
  auto encode = [&](Slot* slot) {
    ENDOCP_RECEIVE(&setup);
    ENDOCP_RECEIVE(slot);
    if (slot->chunks) slot->chunks->Encode();
    ENDOCP_HAND_OFF(slot);
    ENDOCP_HAND_OFF(&done);
    return slot;
  };
  int64_t written = 0;
  auto store = [&](Slot* slot) {
    ENDOCP_RECEIVE(&setup);
    ENDOCP_RECEIVE(slot);
    ENDOCP_RECEIVE(&written);
    if (slot->chunks) {
      writer->AppendStaged(slot->record, *slot->chunks);
    } else {
      writer->Append(slot->record);
    }
    result.metrics.Add(slot->record);
    ++written;
    if (progress) progress(written, plan.episodes);
    ENDOCP_HAND_OFF(&written);
    ENDOCP_HAND_OFF(slot);
    ENDOCP_HAND_OFF(&done);
  };
  tbb::task_arena arena(threads);
  ENDOCP_HAND_OFF(&setup);
  arena.execute([&] {
    using tbb::filter_mode;
    tbb::parallel_pipeline(
        static_cast<size_t>(live),
        tbb::make_filter<void, Slot*>(filter_mode::serial_in_order, TbbBody(read)) &
            tbb::make_filter<Slot*, Slot*>(filter_mode::parallel, TbbBody(encode)) &
            tbb::make_filter<Slot*, void>(filter_mode::serial_in_order, TbbBody(store)));
  });
  ENDOCP_RECEIVE(&done);
  result.cancelled = written < plan.episodes;
  return result;
}

}  // namespace endocp
