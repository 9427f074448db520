#include "engine/checkpoint_writer.h"

#include <stdexcept>
#include <string>
#include <utility>

#include <fmt/format.h>

#include "engine/episode_set_reader.h"

namespace endocp {
std::string CheckpointUnitName(int64_t first) { return fmt::format("episodes.{}", first); }

CheckpointedSetWriter::CheckpointedSetWriter(EpisodeSetWriter& final_writer,
                                             const RunJournal& journal, const EpisodeSetInfo& info,
                                             int64_t chunk, int64_t first,
                                             AggregateMetrics* totals, UnitNamer namer,
                                             H5Settings unit_storage)
    : final_(final_writer), journal_(journal), info_(info), chunk_(chunk), next_index_(first),
      totals_(totals), namer_(std::move(namer)), unit_storage_(unit_storage) {
  if (chunk < 1) throw std::invalid_argument("checkpoint chunk must be >= 1 episode");
  info_.first_episode_index = 0;  // a unit's indices restart at 0
}

CheckpointedSetWriter::~CheckpointedSetWriter() = default;

void CheckpointedSetWriter::Append(const EpisodeRecord& record) {
  final_.Append(record);
  AppendToUnit(record);
}

void CheckpointedSetWriter::AppendStaged(const EpisodeRecord& record, EpisodeChunks& chunks) {
  final_.AppendStaged(record, chunks);
  AppendToUnit(record);
}

void CheckpointedSetWriter::AppendToUnit(const EpisodeRecord& record) {
  if (totals_ != nullptr) totals_->Add(record);
  if (!unit_) {
    unit_ = H5Output::Create(journal_.UnitPath(namer_(next_index_)), unit_storage_);
    unit_set_ = unit_->BeginSet("/", info_);
    unit_count_ = 0;
  }
  // A unit is an episode set of its own, so its episode indices restart at 0.
  EpisodeRecord& copy = scratch_;
  copy = record;
  copy.episode_index = unit_count_;
  unit_set_->Append(copy);
  ++next_index_;
  if (++unit_count_ == chunk_) CommitUnit();  // full: commit it
}

void CheckpointedSetWriter::CommitUnit() {
  if (!unit_) return;
  unit_set_->Finish();
  unit_->Commit();
  unit_set_.reset();
  unit_.reset();
}

void CheckpointedSetWriter::Finish() {
  final_.Finish();
  Close();
}

void CheckpointedSetWriter::Close() {
  unit_set_.reset();
  unit_.reset();  // destroyed uncommitted: its temporary file is removed
}

int64_t ReplayCheckpoints(const RunJournal& journal, const EpisodeSetInfo& info,
                          int64_t max_episodes, EpisodeSetWriter& writer,
                          AggregateMetrics& metrics, std::string* damaged,
                          const UnitNamer& namer) {
  int64_t done = 0;
  EpisodeRecord rec;
  while (done < max_episodes && journal.Has(namer(done))) {
    const std::string path = journal.UnitPath(namer(done));
    // The whole unit is read once before any of it is replayed (the writer cannot take
    // back an append, and a second read costs less than holding a unit in memory): a unit
    // that cannot be read (damaged after its commit) ends the replay, and the run
    // simulates it again.
    std::unique_ptr<EpisodeSetReader> reader;
    try {
      reader = EpisodeSetReader::Open(path, "/");
      for (int64_t e = 0; e < reader->summary().num_episodes; ++e) reader->ReadEpisode(e, rec);
    } catch (const std::exception& e) {
      if (damaged != nullptr) *damaged = e.what();
      break;
    }
    const EpisodeSetSummary& s = reader->summary();
    if (s.num_agents != info.num_agents || s.horizon != info.horizon || s.num_episodes < 1 ||
        done + s.num_episodes > max_episodes) {
      throw std::runtime_error(fmt::format(
          "{}: checkpoint holds {} episodes of N = {}, H = {}; this run expects N = {}, H = {} "
          "and at most {} more episodes",
          path, s.num_episodes, s.num_agents, s.horizon, info.num_agents, info.horizon,
          max_episodes - done));
    }
    for (int64_t e = 0; e < s.num_episodes; ++e) {
      reader->ReadEpisode(e, rec);
      rec.episode_index = info.first_episode_index + done + e;
      writer.Append(rec);
      metrics.Add(rec);
    }
    done += s.num_episodes;
  }
  return done;
}

}  // namespace endocp
