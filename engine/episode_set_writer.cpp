// The episode-set writer: chunk-buffered columns, one set's group, its appends and its finish.
#include "engine/episode_set_writer.h"

#include <hdf5.h>

#include <algorithm>
#include <cstdint>
#include <cstring>
#include <stdexcept>
#include <string>
#include <vector>

#include <fmt/format.h>

#include "engine/episode_record.h"
#include "engine/h5_metadata.h"
#include "engine/h5_output.h"
#include "engine/h5_schema.h"
#include "engine/h5_util.h"

namespace endocp::h5_detail {
namespace {

// Per-episode datasets hold one row per episode, so their chunks hold this many episodes
// at most; episode counts are often small, and chunk_rows may be tiny in tests.
constexpr hsize_t kMaxEpisodeChunk = 1024;

}  // namespace

// One extendible dataset, (rows, inner...). Rows are accumulated in a buffer of one chunk
// and written as a chunk-aligned block when it fills, so each chunk is compressed once
// and memory is one chunk per dataset, whatever the number of episodes.
class Column {
 public:
  Column(hid_t group, const std::string& file, const std::string& full_name,
         const DatasetSpec& spec, int n, int h, hsize_t chunk_rows, const H5Settings& settings)
      : file_(file), what_(DatasetWhat(full_name)), inner_(InnerDims(spec, n, h)),
        chunk_rows_(chunk_rows) {
    row_bytes_ = ElementSize(spec.kind);
    for (hsize_t d : inner_) row_bytes_ *= d;
    buffer_.resize(static_cast<size_t>(chunk_rows_) * row_bytes_);

    std::vector<hsize_t> dims = {0}, max_dims = {H5S_UNLIMITED}, chunk = {chunk_rows_};
    for (hsize_t d : inner_) {
      dims.push_back(d);
      max_dims.push_back(d);
      chunk.push_back(d);
    }
    const int rank = static_cast<int>(dims.size());
    Handle space(CheckId(H5Screate_simple(rank, dims.data(), max_dims.data()), file_, what_,
                         "H5Screate_simple"),
                 H5Sclose);
    Handle dcpl = MakeDcpl(file_, what_);
    CheckOk(H5Pset_chunk(dcpl.get(), rank, chunk.data()), file_, what_, "H5Pset_chunk");
    // Shuffle groups the bytes of each value, which lets deflate find the slowly varying
    // high bytes of doubles; it is cheap even without compression.
    CheckOk(H5Pset_shuffle(dcpl.get()), file_, what_, "H5Pset_shuffle");
    if (settings.deflate_level > 0) {
      CheckOk(H5Pset_deflate(dcpl.get(), static_cast<unsigned>(settings.deflate_level)), file_,
              what_, "H5Pset_deflate");
    }
    // Last in the pipeline, so the checksum covers the bytes as stored.
    if (settings.checksum)
      CheckOk(H5Pset_fletcher32(dcpl.get()), file_, what_, "H5Pset_fletcher32");
    Handle ftype = FileType(spec.kind);
    mem_type_ = MemType(spec.kind);
    if (!ftype.valid() || !mem_type_.valid()) ThrowHdf5(file_, what_, "creating the datatype");
    // No chunk cache: Column writes whole, aligned chunks itself, and HDF5's default cache
    // (1 MiB per dataset) would keep written chunks resident, so memory would grow with E.
    Handle dapl(CheckId(H5Pcreate(H5P_DATASET_ACCESS), file_, what_, "H5Pcreate"), H5Pclose);
    CheckOk(H5Pset_chunk_cache(dapl.get(), 0, 0, H5D_CHUNK_CACHE_W0_DEFAULT), file_, what_,
            "H5Pset_chunk_cache");
    dset_ = Handle(CheckId(H5Dcreate2(group, spec.name, ftype.get(), space.get(), H5P_DEFAULT,
                                      dcpl.get(), dapl.get()),
                           file_, what_, "H5Dcreate2"),
                   H5Dclose);
  }

  // Copies `rows` rows; writes every chunk that fills.
  void Append(const void* data, size_t rows) {
    const auto* src = static_cast<const unsigned char*>(data);
    while (rows > 0) {
      const size_t take = std::min<size_t>(rows, chunk_rows_ - buffered_);
      std::memcpy(buffer_.data() + buffered_ * row_bytes_, src, take * row_bytes_);
      buffered_ += take;
      src += take * row_bytes_;
      rows -= take;
      if (buffered_ == chunk_rows_) Flush();
    }
  }

  // Writes the buffered rows (a partial chunk at the end of a set).
  void Flush() {
    if (buffered_ == 0) return;
    std::vector<hsize_t> dims = {written_ + buffered_}, start = {written_}, count = {buffered_};
    for (hsize_t d : inner_) {
      dims.push_back(d);
      start.push_back(0);
      count.push_back(d);
    }
    const int rank = static_cast<int>(dims.size());
    CheckOk(H5Dset_extent(dset_.get(), dims.data()), file_, what_, "H5Dset_extent");
    Handle file_space(CheckId(H5Dget_space(dset_.get()), file_, what_, "H5Dget_space"), H5Sclose);
    CheckOk(H5Sselect_hyperslab(file_space.get(), H5S_SELECT_SET, start.data(), nullptr,
                                count.data(), nullptr),
            file_, what_, "H5Sselect_hyperslab");
    Handle mem_space(CheckId(H5Screate_simple(rank, count.data(), nullptr), file_, what_,
                             "H5Screate_simple"),
                     H5Sclose);
    CheckOk(H5Dwrite(dset_.get(), mem_type_.get(), mem_space.get(), file_space.get(), H5P_DEFAULT,
                     buffer_.data()),
            file_, what_, "H5Dwrite");
    written_ += buffered_;
    buffered_ = 0;
  }

  void Close() {
    CheckOk(dset_.Close(), file_, what_, "H5Dclose");
    mem_type_.Close();
    buffer_.clear();
    buffer_.shrink_to_fit();
  }

  // Drops the handles without writing (an abandoned output).
  void Abandon() {
    dset_.Close();
    mem_type_.Close();
  }

 private:
  std::string file_;
  std::string what_;
  std::vector<hsize_t> inner_;
  hsize_t chunk_rows_;
  size_t row_bytes_ = 0;
  std::vector<unsigned char> buffer_;
  hsize_t buffered_ = 0;
  hsize_t written_ = 0;
  Handle dset_;
  Handle mem_type_;
};

SetCore::SetCore(hid_t file_id, const std::string& file, const std::string& group,
                 const EpisodeSetInfo& info, const H5Settings& settings)
    : file_(file), group_name_(group), n_(info.num_agents), h_(info.horizon) {
  const std::string gwhat = fmt::format("group '{}'", group_name_);
  group_ = OpenOrCreateGroup(file_id, file_, group_name_, gwhat);
  const hid_t g = group_.get();
  const std::string offsets_name = JoinPath(group_name_, kOffsetSpec.name);
  const htri_t taken = H5Lexists(g, kOffsetSpec.name, H5P_DEFAULT);
  CheckOk(taken < 0 ? -1 : 0, file_, gwhat, "H5Lexists");
  if (taken > 0) {
    throw std::runtime_error(
        fmt::format("{}: {}: already holds an episode set", file_, gwhat));
  }

  WriteIntAttribute(g, file_, group_name_, "num_agents", n_);
  WriteIntAttribute(g, file_, group_name_, "horizon", h_);
  WriteAttribute(g, file_, group_name_, "dt", H5T_IEEE_F64LE, H5T_NATIVE_DOUBLE, &info.dt);
  WriteStringAttribute(g, file_, group_name_, "description", info.description);
  WriteIntAttribute(g, file_, group_name_, "format_version", kH5FormatVersion);

  WriteFixedDataset(g, file_, JoinPath(group_name_, "q"), "q", H5T_IEEE_F64LE,
                    H5T_NATIVE_DOUBLE,
                    {static_cast<hsize_t>(n_), static_cast<hsize_t>(h_)}, info.q.data(),
                    settings.checksum);
  WriteFixedDataset(g, file_, JoinPath(group_name_, "uses_cp"), "uses_cp", H5T_STD_I8LE,
                    H5T_NATIVE_INT8, {static_cast<hsize_t>(n_)}, info.uses_cp.data(),
                    settings.checksum);

  const auto chunk_rows = static_cast<hsize_t>(settings.chunk_rows);
  const hsize_t episode_chunk = std::min(kMaxEpisodeChunk, chunk_rows);
  for (const DatasetSpec& spec : kStepSpecs) {
    steps_.emplace_back(g, file_, JoinPath(group_name_, spec.name), spec, n_, h_, chunk_rows,
                        settings);
  }
  for (const DatasetSpec& spec : kEpisodeSpecs) {
    episodes_.emplace_back(g, file_, JoinPath(group_name_, spec.name), spec, n_, h_,
                           episode_chunk, settings);
  }
  offsets_.emplace_back(g, file_, offsets_name, kOffsetSpec, n_, h_, episode_chunk,
                        settings);
  const int64_t zero = 0;
  offsets_[0].Append(&zero, 1);
  offsets_[0].Flush();
}

SetCore::~SetCore() = default;

void SetCore::Append(const EpisodeRecord& r) {
  if (state_ != State::kOpen) ThrowNotOpen("Append");
  Validate(r);
  try {
    const auto rows = static_cast<size_t>(r.num_rows);
    steps_[kState].Append(r.state.data(), rows);
    steps_[kControl].Append(r.control.data(), rows);
    steps_[kPrediction].Append(r.prediction.data(), rows);
    steps_[kSolveStatusCol].Append(r.solve_status.data(), rows);
    steps_[kSolveIterations].Append(r.solve_iterations.data(), rows);
    steps_[kSlack].Append(r.slack.data(), rows);

    const int8_t status = static_cast<int8_t>(r.status);
    const int64_t index = r.episode_index;
    episodes_[kCollided].Append(r.collided.data(), 1);
    episodes_[kReachedGoal].Append(r.reached_goal.data(), 1);
    episodes_[kSuccess].Append(&r.success, 1);
    episodes_[kNavTime].Append(r.nav_time.data(), 1);
    episodes_[kDeviation].Append(r.deviation.data(), 1);
    episodes_[kSolverFailures].Append(r.solver_failures.data(), 1);
    episodes_[kSolves].Append(r.solves.data(), 1);
    episodes_[kPredictorFailures].Append(r.predictor_failures.data(), 1);
    episodes_[kMinDistance].Append(&r.min_distance, 1);
    episodes_[kStatus].Append(&status, 1);
    episodes_[kEpisodeIndex].Append(&index, 1);
    episodes_[kStart].Append(r.start.data(), 1);
    episodes_[kGoal].Append(r.goal.data(), 1);
    episodes_[kScores].Append(r.scores.data(), 1);

    // The offsets are written on every Append (not buffered) so that episode_offset
    // always describes exactly the episodes appended so far.
    const int64_t end = rows_ + r.num_rows;
    offsets_[0].Append(&end, 1);
    offsets_[0].Flush();
    rows_ = end;
    ++num_episodes_;
  } catch (...) {
    state_ = State::kFailed;
    throw;
  }
}

void SetCore::Finish() {
  if (state_ == State::kFinished) return;
  if (state_ != State::kOpen) ThrowNotOpen("Finish");
  try {
    for (Column& c : steps_) c.Flush();
    for (Column& c : episodes_) c.Flush();
    for (Column& c : steps_) c.Close();
    for (Column& c : episodes_) c.Close();
    offsets_[0].Close();
    CheckOk(group_.Close(), file_, fmt::format("group '{}'", group_name_), "H5Gclose");
  } catch (...) {
    state_ = State::kFailed;
    throw;
  }
  state_ = State::kFinished;
}

void SetCore::Abandon() {
  for (Column& c : steps_) c.Abandon();
  for (Column& c : episodes_) c.Abandon();
  for (Column& c : offsets_) c.Abandon();
  group_.Close();
  if (state_ != State::kFinished) state_ = State::kClosed;
}

void SetCore::ThrowNotOpen(const char* op) const {
  const char* why = state_ == State::kFinished ? "the set is already finished"
                    : state_ == State::kFailed ? "an earlier write to the set failed"
                                               : "the output was committed or destroyed";
  throw std::logic_error(
      fmt::format("{}: episode set '{}': {} called but {}", file_, group_name_, op, why));
}

void SetCore::Validate(const EpisodeRecord& r) const {
  auto fail = [&](const std::string& why) {
    throw std::invalid_argument(fmt::format("{}: episode set '{}': episode {}: {}", file_,
                                            group_name_, r.episode_index, why));
  };
  if (r.episode_index != num_episodes_) {
    fail(fmt::format("expected episode_index {} (episodes must arrive in order)",
                     num_episodes_));
  }
  if (r.num_agents != n_ || r.horizon != h_) {
    fail(fmt::format("record has N = {}, H = {}; the set has N = {}, H = {}", r.num_agents,
                     r.horizon, n_, h_));
  }
  if (r.num_rows < 1 || r.num_rows > r.max_rows) {
    fail(fmt::format("num_rows = {} outside [1, max_rows = {}]", r.num_rows, r.max_rows));
  }
  const auto rows = static_cast<size_t>(r.num_rows), n = static_cast<size_t>(n_);
  const bool sizes_ok =
      r.state.size() >= rows * n * 4 && r.control.size() >= rows * n * 2 &&
      r.prediction.size() >= rows * n * static_cast<size_t>(h_) * 2 &&
      r.solve_status.size() >= rows * n && r.solve_iterations.size() >= rows * n &&
      r.slack.size() >= rows * n && r.start.size() >= n * 2 && r.goal.size() >= n * 2 &&
      r.collided.size() >= n && r.reached_goal.size() >= n && r.nav_time.size() >= n &&
      r.deviation.size() >= n && r.solver_failures.size() >= n && r.solves.size() >= n &&
      r.predictor_failures.size() >= n &&
      r.scores.size() >= n * static_cast<size_t>(h_);
  if (!sizes_ok) fail("record buffers are smaller than num_rows needs (call Allocate)");
}

}  // namespace endocp::h5_detail
