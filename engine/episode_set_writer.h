// Internal: the writer of one episode set, which H5Output::BeginSet creates and hands out.
// Include it only from the engine .cpp files that call HDF5: it pulls in <hdf5.h>.
#pragma once

#include <hdf5.h>

#include <atomic>
#include <cstdint>
#include <memory>
#include <string>
#include <utility>
#include <vector>

#include "engine/chunk_filters.h"
#include "engine/episode_record.h"
#include "engine/h5_output.h"
#include "engine/h5_util.h"

namespace endocp::h5_detail {

class Column;        // one extendible dataset: its HDF5 handle and chunk writes
class ColumnStager;  // the rows of one dataset's current chunk, before they are written
class SetChunks;     // the EpisodeChunks of a set

// The state of one episode set. Owned jointly by the output (which must finish it at
// Commit) and by the writer handed to the caller (which may be destroyed first).
//
// Two halves, so that compression can run between them on other threads: the stage
// (Stage: rows into chunk buffers, full chunks moved out) and the write (AppendStaged:
// HDF5 calls only). Stage and AppendStaged may run on different threads at the same
// time; each is called in episode order, one call at a time.
class SetCore {
 public:
  // Creates the set's group with its attributes, q, uses_cp and its empty datasets. Throws
  // std::runtime_error if the group already holds an episode set or HDF5 fails.
  SetCore(hid_t file_id, const std::string& file, const std::string& group,
          const EpisodeSetInfo& info, const H5Settings& settings);
  ~SetCore();

  void Append(const EpisodeRecord& r);  // Stage + Encode + AppendStaged on this thread
  std::unique_ptr<EpisodeChunks> NewChunks() const;
  void Stage(const EpisodeRecord& r, EpisodeChunks& chunks);
  void AppendStaged(const EpisodeRecord& r, EpisodeChunks& chunks);
  void Finish();
  // Releases the handles without writing; later calls through the writer throw.
  void Abandon();

  bool finished() const { return state_.load() == State::kFinished; }
  int64_t num_episodes() const { return num_episodes_; }

 private:
  enum class State { kOpen, kFinished, kFailed, kClosed };

  [[noreturn]] void ThrowNotOpen(const char* op) const;
  void Validate(const EpisodeRecord& r) const;
  SetChunks& Own(EpisodeChunks& chunks, const char* op) const;
  void WriteStaged(const SetChunks& chunks);
  void WriteCoordinates(bool checksum);
  Handle OpenDataset(const char* name) const;
  void DescribeAndAttach();

  std::string file_;
  std::string group_name_;
  int n_;
  int h_;
  int64_t first_index_;  // EpisodeSetInfo::first_episode_index
  bool aci_;             // EpisodeSetInfo::aci: the ACI columns follow row_size
  bool direct_;  // H5Settings::direct_chunk_write
  Handle group_;
  // Columns in write order: kStepSpecs, kEpisodeSpecs, episode_offset, row_size, then
  // kAciSpecs when aci_.
  std::vector<Column> columns_;
  std::vector<ChunkFilters> filters_;  // per column
  // The stage's half.
  std::vector<ColumnStager> stagers_;  // per column
  int64_t staged_episodes_ = 0;
  int64_t staged_rows_ = 0;
  // The write's half.
  int64_t num_episodes_ = 0;
  std::unique_ptr<SetChunks> inline_;  // for Append, the constructor and Finish
  std::atomic<State> state_{State::kOpen};
};

// Attaches the dimension scales of the set in group `group` (named `group_name`) to its
// datasets, in the writer's fixed order; `replace` first deletes the attachments there are
// (DIMENSION_LIST, REFERENCE_LIST): H5Ocopy to another file copies their object
// references unchanged, so they point into the source file.
void AttachSetScales(hid_t group, const std::string& file, const std::string& group_name,
                     bool replace);

class H5SetWriter : public EpisodeSetWriter {
 public:
  explicit H5SetWriter(std::shared_ptr<SetCore> core) : core_(std::move(core)) {}
  void Append(const EpisodeRecord& record) override {
    QuietHdf5();
    core_->Append(record);
  }
  std::unique_ptr<EpisodeChunks> NewChunks() override { return core_->NewChunks(); }
  void Stage(const EpisodeRecord& record, EpisodeChunks& chunks) override {
    core_->Stage(record, chunks);
  }
  void AppendStaged(const EpisodeRecord& record, EpisodeChunks& chunks) override {
    QuietHdf5();
    core_->AppendStaged(record, chunks);
  }
  void Finish() override {
    QuietHdf5();
    core_->Finish();
  }
  int64_t num_episodes() const override { return core_->num_episodes(); }

 private:
  std::shared_ptr<SetCore> core_;
};

}  // namespace endocp::h5_detail
