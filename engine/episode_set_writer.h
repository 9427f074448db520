// Internal: the writer of one episode set, which H5Output::BeginSet creates and hands out.
// Include it only from the engine .cpp files that call HDF5: it pulls in <hdf5.h>.
#pragma once

#include <hdf5.h>

#include <cstdint>
#include <memory>
#include <string>
#include <utility>
#include <vector>

#include "engine/episode_record.h"
#include "engine/h5_output.h"
#include "engine/h5_util.h"

namespace endocp::h5_detail {

class Column;  // one extendible dataset, buffered a chunk at a time (episode_set_writer.cpp)

// The state of one episode set. Owned jointly by the output (which must finish it at
// Commit) and by the writer handed to the caller (which may be destroyed first).
class SetCore {
 public:
  // Creates the set's group with its attributes, q, uses_cp and its empty datasets. Throws
  // std::runtime_error if the group already holds an episode set or HDF5 fails.
  SetCore(hid_t file_id, const std::string& file, const std::string& group,
          const EpisodeSetInfo& info, const H5Settings& settings);
  ~SetCore();

  void Append(const EpisodeRecord& r);
  void Finish();
  // Releases the handles without writing; later calls through the writer throw.
  void Abandon();

  bool finished() const { return state_ == State::kFinished; }
  int64_t num_episodes() const { return num_episodes_; }

 private:
  enum class State { kOpen, kFinished, kFailed, kClosed };

  [[noreturn]] void ThrowNotOpen(const char* op) const;
  void Validate(const EpisodeRecord& r) const;

  std::string file_;
  std::string group_name_;
  int n_;
  int h_;
  Handle group_;
  std::vector<Column> steps_;
  std::vector<Column> episodes_;
  std::vector<Column> offsets_;  // one column; a vector so it can be built in place
  int64_t num_episodes_ = 0;
  int64_t rows_ = 0;
  State state_ = State::kOpen;
};

class H5SetWriter : public EpisodeSetWriter {
 public:
  explicit H5SetWriter(std::shared_ptr<SetCore> core) : core_(std::move(core)) {}
  void Append(const EpisodeRecord& record) override {
    QuietHdf5();
    core_->Append(record);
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
