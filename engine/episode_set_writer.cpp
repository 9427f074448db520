// The episode-set writer: chunk staging (rows into chunk buffers, in episode order), the
// chunks' compression off the writer thread, and the columns' direct chunk writes.
#include "engine/episode_set_writer.h"

#include <hdf5.h>

#include <algorithm>
#include <cstdint>
#include <cstring>
#include <memory>
#include <stdexcept>
#include <string>
#include <utility>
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

// A chunk of one dataset as the stage left it: its rows, padded with zeros to a whole
// chunk (HDF5 pads a partial chunk with the fill value, 0), and what the filters make of it.
struct StagedChunk {
  hsize_t first_row = 0;  // chunk-aligned
  hsize_t rows = 0;       // rows that hold data (fewer than a chunk at the end of the set)
  std::vector<unsigned char> raw;     // (chunk_rows, inner...)
  ByteBuffer stored;  // the filters' output (direct writes only)
};

// The chunks staged for one episode, per column in write order. Slots are reused from
// episode to episode, so their buffers stop growing.
class SetChunks : public EpisodeChunks {
 public:
  SetChunks(const SetCore* owner, const std::vector<ChunkFilters>& filters, bool encode)
      : owner_(owner), filters_(filters), encode_(encode), slots_(filters.size()),
        used_(filters.size(), 0) {}

  void Encode() override {
    if (!encode_) return;  // HDF5 filters them (H5Settings::direct_chunk_write = false)
    // One encoder per thread, not per slot: a deflate compressor holds about 650 KiB at
    // level 4, and only as many slots as threads are compressed at once.
    thread_local ChunkEncoder encoder;
    for (size_t c = 0; c < slots_.size(); ++c) {
      for (size_t i = 0; i < used_[c]; ++i) {
        StagedChunk& chunk = slots_[c][i];
        encoder.Encode(filters_[c], chunk.raw.data(), chunk.raw.size(), chunk.stored);
      }
    }
  }

  void Clear(int64_t episode) {
    std::fill(used_.begin(), used_.end(), 0);
    episode_ = episode;
  }
  StagedChunk& Next(size_t column) {
    std::vector<StagedChunk>& slots = slots_[column];
    if (used_[column] == slots.size()) slots.emplace_back();
    return slots[used_[column]++];
  }
  size_t count(size_t column) const { return used_[column]; }
  const StagedChunk& at(size_t column, size_t i) const { return slots_[column][i]; }
  const SetCore* owner() const { return owner_; }
  int64_t episode() const { return episode_; }

 private:
  const SetCore* owner_;
  std::vector<ChunkFilters> filters_;              // per column
  bool encode_;
  std::vector<std::vector<StagedChunk>> slots_;    // per column
  std::vector<size_t> used_;                       // per column: slots staged this episode
  int64_t episode_ = -1;                           // the episode staged in it
};

// The current chunk of one dataset, filled row by row; a chunk that fills is swapped into
// a slot of the episode's SetChunks, so rows are copied once and nothing is allocated
// once every slot has a buffer of its own.
class ColumnStager {
 public:
  ColumnStager(size_t row_bytes, hsize_t chunk_rows)
      : row_bytes_(row_bytes), chunk_rows_(chunk_rows), buffer_(ChunkBytes(), 0) {}

  // Copies `rows` rows; each chunk that fills moves to `out` (column `column`).
  void Append(const void* data, size_t rows, SetChunks& out, size_t column) {
    const auto* src = static_cast<const unsigned char*>(data);
    while (rows > 0) {
      const size_t take = std::min<size_t>(rows, chunk_rows_ - buffered_);
      std::memcpy(buffer_.data() + buffered_ * row_bytes_, src, take * row_bytes_);
      buffered_ += take;
      src += take * row_bytes_;
      rows -= take;
      if (buffered_ == chunk_rows_) {
        StagedChunk& slot = out.Next(column);
        slot.first_row = first_row_;
        slot.rows = chunk_rows_;
        std::swap(slot.raw, buffer_);
        buffer_.resize(ChunkBytes());  // a fresh slot's empty buffer, the first time only
        first_row_ += chunk_rows_;
        buffered_ = 0;
      }
    }
  }

  // Copies the partial chunk, zero-padded, to `out` (column `column`) and keeps filling it.
  void CopyPartial(SetChunks& out, size_t column) const {
    if (buffered_ == 0) return;
    StagedChunk& slot = out.Next(column);
    slot.first_row = first_row_;
    slot.rows = buffered_;
    slot.raw.resize(ChunkBytes());
    const size_t used = buffered_ * row_bytes_;
    std::memcpy(slot.raw.data(), buffer_.data(), used);
    std::memset(slot.raw.data() + used, 0, slot.raw.size() - used);
  }

 private:
  size_t ChunkBytes() const { return static_cast<size_t>(chunk_rows_) * row_bytes_; }

  size_t row_bytes_;
  hsize_t chunk_rows_;
  std::vector<unsigned char> buffer_;  // (chunk_rows, inner...); rows past buffered_ are stale
  hsize_t buffered_ = 0;               // rows of the current chunk filled
  hsize_t first_row_ = 0;              // dataset row of the current chunk's first row
};

// One extendible dataset, (rows, inner...), written a chunk at a time: each chunk is
// filtered once, and HDF5 keeps nothing of it (no chunk cache), whatever the number of
// episodes.
class Column {
 public:
  Column(hid_t group, const std::string& file, const std::string& full_name,
         const DatasetSpec& spec, int n, int h, hsize_t chunk_rows, const H5Settings& settings)
      : file_(file), what_(DatasetWhat(full_name)), inner_(InnerDims(spec, n, h)),
        chunk_rows_(chunk_rows) {
    row_bytes_ = ElementSize(spec.kind);
    for (hsize_t d : inner_) row_bytes_ *= d;
    filters_ = ChunkFilters{ElementSize(spec.kind), settings.deflate_level, settings.checksum};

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
    // high bytes of doubles; it is cheap even without compression. ChunkFilters applies
    // the same pipeline for direct writes.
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
    // No chunk cache: chunks are written whole, and HDF5's default cache (1 MiB per
    // dataset) would keep written chunks resident, so memory would grow with E.
    Handle dapl(CheckId(H5Pcreate(H5P_DATASET_ACCESS), file_, what_, "H5Pcreate"), H5Pclose);
    CheckOk(H5Pset_chunk_cache(dapl.get(), 0, 0, H5D_CHUNK_CACHE_W0_DEFAULT), file_, what_,
            "H5Pset_chunk_cache");
    dset_ = Handle(CheckId(H5Dcreate2(group, spec.name, ftype.get(), space.get(), H5P_DEFAULT,
                                      dcpl.get(), dapl.get()),
                           file_, what_, "H5Dcreate2"),
                   H5Dclose);
    offset_.assign(inner_.size() + 1, 0);
  }

  size_t row_bytes() const { return row_bytes_; }
  hsize_t chunk_rows() const { return chunk_rows_; }
  hid_t id() const { return dset_.get(); }
  const ChunkFilters& filters() const { return filters_; }

  // Extends the dataset to the chunk's last row and stores the chunk: its filtered bytes
  // as they are (`direct`), or its rows through H5Dwrite and HDF5's filters.
  void Write(const StagedChunk& chunk, bool direct) {
    std::vector<hsize_t> dims = {chunk.first_row + chunk.rows};
    for (hsize_t d : inner_) dims.push_back(d);
    CheckOk(H5Dset_extent(dset_.get(), dims.data()), file_, what_, "H5Dset_extent");
    if (direct) {
      offset_[0] = chunk.first_row;
      CheckOk(H5Dwrite_chunk(dset_.get(), H5P_DEFAULT, 0, offset_.data(), chunk.stored.size(),
                             chunk.stored.data()),
              file_, what_, "H5Dwrite_chunk");
      return;
    }
    std::vector<hsize_t> start = {chunk.first_row}, count = {chunk.rows};
    for (hsize_t d : inner_) {
      start.push_back(0);
      count.push_back(d);
    }
    const int rank = static_cast<int>(dims.size());
    Handle file_space(CheckId(H5Dget_space(dset_.get()), file_, what_, "H5Dget_space"), H5Sclose);
    CheckOk(H5Sselect_hyperslab(file_space.get(), H5S_SELECT_SET, start.data(), nullptr,
                                count.data(), nullptr),
            file_, what_, "H5Sselect_hyperslab");
    Handle mem_space(CheckId(H5Screate_simple(rank, count.data(), nullptr), file_, what_,
                             "H5Screate_simple"),
                     H5Sclose);
    CheckOk(H5Dwrite(dset_.get(), mem_type_.get(), mem_space.get(), file_space.get(), H5P_DEFAULT,
                     chunk.raw.data()),
            file_, what_, "H5Dwrite");
  }

  void Close() {
    CheckOk(dset_.Close(), file_, what_, "H5Dclose");
    mem_type_.Close();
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
  ChunkFilters filters_;
  std::vector<hsize_t> offset_;  // (rank) a chunk's first element, for H5Dwrite_chunk
  Handle dset_;
  Handle mem_type_;
};

namespace {

constexpr size_t kFirstEpisodeColumn = kNumStepColumns;
constexpr size_t kOffsetColumn = kNumStepColumns + kNumEpisodeColumns;
constexpr size_t kRowSizeColumn = kOffsetColumn + 1;
constexpr size_t kFirstAciColumn = kRowSizeColumn + 1;  // only in sets with EpisodeSetInfo::aci

// The dimension scales of a set, in creation order. The first three have no data of their
// own and are made at Finish, when S and E are known; the others hold their coordinates.
struct ScaleSpec {
  const char* dim;
  const char* units;
  const char* long_name;
};
constexpr ScaleSpec kScaleSpecs[] = {
    {kRowDim, "1", "row: the state of every agent at one time of one episode"},
    {kEpisodeDim, "1", "episode"},
    {kBoundaryDim, "1", "episode boundary: the E + 1 ends of the episodes' row ranges"},
    {kAgentDim, "1", "agent index i (0 is the ego agent)"},
    {kStepDim, "1", "prediction step k: time t + k dt"},
    {kStateDim, "1", "state component"},
    {kControlDim, "1", "control component"},
    {kPositionDim, "1", "position component"},
};
constexpr size_t kNumDatalessScales = 3;

const std::vector<std::string> kStateLabels = {"x", "y", "theta", "v"};
const std::vector<std::string> kControlLabels = {"steering", "acceleration"};
const std::vector<std::string> kPositionLabels = {"x", "y"};

// The CF discrete-sampling-geometry description of a set: contiguous ragged arrays of
// trajectories (CF 1.8, section 9.3.3).
constexpr char kConventions[] = "CF-1.8";
constexpr char kFeatureType[] = "trajectory";

// Every dataset of a set that has axes to describe: the columns in column order, then the
// description's q and uses_cp.
constexpr const DatasetSpec* kSetSpecs[] = {
    &kStepSpecs[0],    &kStepSpecs[1],    &kStepSpecs[2],     &kStepSpecs[3],
    &kStepSpecs[4],    &kStepSpecs[5],    &kEpisodeSpecs[0],  &kEpisodeSpecs[1],
    &kEpisodeSpecs[2], &kEpisodeSpecs[3], &kEpisodeSpecs[4],  &kEpisodeSpecs[5],
    &kEpisodeSpecs[6], &kEpisodeSpecs[7], &kEpisodeSpecs[8],  &kEpisodeSpecs[9],
    &kEpisodeSpecs[10], &kEpisodeSpecs[11], &kEpisodeSpecs[12], &kEpisodeSpecs[13],
    &kOffsetSpec,      &kRowSizeSpec,     &kQSpec,            &kUsesCpSpec,
};
static_assert(std::size(kSetSpecs) == kRowSizeColumn + 3, "every column, then q and uses_cp");

// The spec of column c: kSetSpecs' up to row_size, then the ACI columns.
const DatasetSpec& ColumnSpec(size_t c) {
  return c < kFirstAciColumn ? *kSetSpecs[c] : kAciSpecs[c - kFirstAciColumn];
}

}  // namespace

SetCore::SetCore(hid_t file_id, const std::string& file, const std::string& group,
                 const EpisodeSetInfo& info, const H5Settings& settings)
    : file_(file), group_name_(group), n_(info.num_agents), h_(info.horizon),
      first_index_(info.first_episode_index), aci_(info.aci),
      direct_(settings.direct_chunk_write) {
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
  WriteStringAttribute(g, file_, group_name_, "Conventions", kConventions);
  WriteStringAttribute(g, file_, group_name_, "featureType", kFeatureType);

  WriteFixedDataset(g, file_, JoinPath(group_name_, kQSpec.name), kQSpec.name, H5T_IEEE_F64LE,
                    H5T_NATIVE_DOUBLE,
                    {static_cast<hsize_t>(n_), static_cast<hsize_t>(h_)}, info.q.data(),
                    settings.checksum);
  WriteFixedDataset(g, file_, JoinPath(group_name_, kUsesCpSpec.name), kUsesCpSpec.name,
                    H5T_STD_I8LE,
                    H5T_NATIVE_INT8, {static_cast<hsize_t>(n_)}, info.uses_cp.data(),
                    settings.checksum);

  const auto chunk_rows = static_cast<hsize_t>(settings.chunk_rows);
  const hsize_t episode_chunk = std::min(kMaxEpisodeChunk, chunk_rows);
  for (const DatasetSpec& spec : kStepSpecs) {
    columns_.emplace_back(g, file_, JoinPath(group_name_, spec.name), spec, n_, h_, chunk_rows,
                          settings);
  }
  for (const DatasetSpec& spec : kEpisodeSpecs) {
    columns_.emplace_back(g, file_, JoinPath(group_name_, spec.name), spec, n_, h_,
                          episode_chunk, settings);
  }
  columns_.emplace_back(g, file_, offsets_name, kOffsetSpec, n_, h_, episode_chunk, settings);
  columns_.emplace_back(g, file_, JoinPath(group_name_, kRowSizeSpec.name), kRowSizeSpec, n_, h_,
                        episode_chunk, settings);
  if (aci_) {
    for (const DatasetSpec& spec : kAciSpecs) {
      columns_.emplace_back(g, file_, JoinPath(group_name_, spec.name), spec, n_, h_,
                            episode_chunk, settings);
    }
  }
  WriteCoordinates(settings.checksum);
  for (const Column& c : columns_) {
    stagers_.emplace_back(c.row_bytes(), c.chunk_rows());
    filters_.push_back(c.filters());
  }
  inline_ = std::make_unique<SetChunks>(this, filters_, direct_);
  // episode_offset starts with the 0 before the first episode.
  const int64_t zero = 0;
  inline_->Clear(-1);
  stagers_[kOffsetColumn].Append(&zero, 1, *inline_, kOffsetColumn);
  stagers_[kOffsetColumn].CopyPartial(*inline_, kOffsetColumn);
  inline_->Encode();
  WriteStaged(*inline_);
}

SetCore::~SetCore() = default;

std::unique_ptr<EpisodeChunks> SetCore::NewChunks() const {
  return std::make_unique<SetChunks>(this, filters_, direct_);
}

void SetCore::Append(const EpisodeRecord& r) {
  if (state_.load() != State::kOpen) ThrowNotOpen("Append");
  Stage(r, *inline_);
  inline_->Encode();
  AppendStaged(r, *inline_);
}

SetChunks& SetCore::Own(EpisodeChunks& chunks, const char* op) const {
  auto* own = dynamic_cast<SetChunks*>(&chunks);
  if (own == nullptr || own->owner() != this) {
    throw std::logic_error(fmt::format("{}: episode set '{}': {} given chunks of another set",
                                       file_, group_name_, op));
  }
  return *own;
}

void SetCore::Stage(const EpisodeRecord& r, EpisodeChunks& chunks) {
  // A failed write does not stop the stage: the batch's writer reports that failure, and
  // records already in flight are staged and dropped.
  const State state = state_.load();
  if (state == State::kFinished || state == State::kClosed) ThrowNotOpen("Stage");
  SetChunks& out = Own(chunks, "Stage");
  Validate(r);
  out.Clear(r.episode_index);
  const auto rows = static_cast<size_t>(r.num_rows);
  auto step = [&](size_t column, const void* data) {
    stagers_[column].Append(data, rows, out, column);
  };
  step(kState, r.state.data());
  step(kControl, r.control.data());
  step(kPrediction, r.prediction.data());
  step(kSolveStatusCol, r.solve_status.data());
  step(kSolveIterations, r.solve_iterations.data());
  step(kSlack, r.slack.data());

  const int8_t status = static_cast<int8_t>(r.status);
  const int64_t index = r.episode_index;
  auto episode = [&](size_t column, const void* data) {
    stagers_[kFirstEpisodeColumn + column].Append(data, 1, out, kFirstEpisodeColumn + column);
  };
  episode(kCollided, r.collided.data());
  episode(kReachedGoal, r.reached_goal.data());
  episode(kSuccess, &r.success);
  episode(kNavTime, r.nav_time.data());
  episode(kDeviation, r.deviation.data());
  episode(kSolverFailures, r.solver_failures.data());
  episode(kSolves, r.solves.data());
  episode(kPredictorFailures, r.predictor_failures.data());
  episode(kMinDistance, &r.min_distance);
  episode(kStatus, &status);
  episode(kEpisodeIndex, &index);
  episode(kStart, r.start.data());
  episode(kGoal, r.goal.data());
  episode(kScores, r.scores.data());

  // episode_offset is written on every episode (its partial chunk again and again), so
  // that it always describes exactly the episodes appended so far.
  const int64_t end = staged_rows_ + r.num_rows;
  ColumnStager& offsets = stagers_[kOffsetColumn];
  offsets.Append(&end, 1, out, kOffsetColumn);
  if (out.count(kOffsetColumn) == 0) offsets.CopyPartial(out, kOffsetColumn);
  const int64_t row_size = r.num_rows;
  stagers_[kRowSizeColumn].Append(&row_size, 1, out, kRowSizeColumn);
  if (aci_) {
    auto aci = [&](size_t column, const void* data) {
      stagers_[kFirstAciColumn + column].Append(data, 1, out, kFirstAciColumn + column);
    };
    aci(kAciMissed, r.missed.data());
    aci(kAciMeanRadius, r.mean_radius.data());
    aci(kAciObservedErrors, r.observed_errors.data());
    aci(kAciMissedErrors, r.missed_errors.data());
  }
  staged_rows_ = end;
  ++staged_episodes_;
}

void SetCore::AppendStaged(const EpisodeRecord& r, EpisodeChunks& chunks) {
  if (state_.load() != State::kOpen) ThrowNotOpen("Append");
  const SetChunks& staged = Own(chunks, "AppendStaged");
  if (staged.episode() != r.episode_index || r.episode_index != first_index_ + num_episodes_) {
    throw std::logic_error(fmt::format(
        "{}: episode set '{}': AppendStaged of episode {} with chunks staged for episode {}; "
        "expected episode {}",
        file_, group_name_, r.episode_index, staged.episode(), first_index_ + num_episodes_));
  }
  try {
    WriteStaged(staged);
    ++num_episodes_;
  } catch (...) {
    state_.store(State::kFailed);
    throw;
  }
}

// In column order, and each column's chunks in row order: the order of the file space
// allocations, which makes the file's bytes.
void SetCore::WriteStaged(const SetChunks& chunks) {
  for (size_t c = 0; c < columns_.size(); ++c) {
    for (size_t i = 0; i < chunks.count(c); ++i) columns_[c].Write(chunks.at(c, i), direct_);
  }
}

// The coordinates of the axes whose length the set's description fixes: agents, steps and
// the component labels, each a dimension scale.
void SetCore::WriteCoordinates(bool checksum) {
  const hid_t g = group_.get();
  std::vector<int32_t> agents(static_cast<size_t>(n_)), steps(static_cast<size_t>(h_));
  for (int i = 0; i < n_; ++i) agents[static_cast<size_t>(i)] = i;
  for (int k = 0; k < h_; ++k) steps[static_cast<size_t>(k)] = k + 1;
  WriteFixedDataset(g, file_, JoinPath(group_name_, kAgentDim), kAgentDim, H5T_STD_I32LE,
                    H5T_NATIVE_INT32, {agents.size()}, agents.data(), checksum);
  WriteFixedDataset(g, file_, JoinPath(group_name_, kStepDim), kStepDim, H5T_STD_I32LE,
                    H5T_NATIVE_INT32, {steps.size()}, steps.data(), checksum);
  WriteStringDataset(g, file_, JoinPath(group_name_, kStateDim), kStateDim, kStateLabels,
                     checksum);
  WriteStringDataset(g, file_, JoinPath(group_name_, kControlDim), kControlDim, kControlLabels,
                     checksum);
  WriteStringDataset(g, file_, JoinPath(group_name_, kPositionDim), kPositionDim,
                     kPositionLabels, checksum);
}

Handle SetCore::OpenDataset(const char* name) const {
  const std::string full = JoinPath(group_name_, name);
  return Handle(CheckId(H5Dopen2(group_.get(), name, H5P_DEFAULT), file_, DatasetWhat(full),
                        "H5Dopen2"),
                H5Dclose);
}

// At Finish, in one fixed order (the scales' REFERENCE_LIST holds the order of attachment):
// the row, episode and boundary scales, every scale's attributes, then each dataset's
// units, long_name and scales in column order, then q and uses_cp.
void SetCore::DescribeAndAttach() {
  const hid_t g = group_.get();
  const hsize_t lengths[kNumDatalessScales] = {static_cast<hsize_t>(staged_rows_),
                                               static_cast<hsize_t>(num_episodes_),
                                               static_cast<hsize_t>(num_episodes_ + 1)};
  std::vector<Handle> scales;
  for (size_t i = 0; i < std::size(kScaleSpecs); ++i) {
    const ScaleSpec& spec = kScaleSpecs[i];
    const std::string full = JoinPath(group_name_, spec.dim);
    const std::string what = DatasetWhat(full);
    if (i < kNumDatalessScales) {
      // No data is ever written to it, so no storage is allocated (contiguous, late).
      Handle space(CheckId(H5Screate_simple(1, &lengths[i], nullptr), file_, what,
                           "H5Screate_simple"),
                   H5Sclose);
      Handle dcpl = MakeDcpl(file_, what);
      scales.emplace_back(CheckId(H5Dcreate2(g, spec.dim, H5T_IEEE_F32LE, space.get(),
                                             H5P_DEFAULT, dcpl.get(), H5P_DEFAULT),
                                  file_, what, "H5Dcreate2"),
                          H5Dclose);
    } else {
      scales.push_back(OpenDataset(spec.dim));
    }
    MakeScale(scales.back().get(), file_, full, spec.dim, i >= kNumDatalessScales);
    DescribeDataset(scales.back().get(), file_, full, spec.units, spec.long_name);
  }
  for (size_t c = 0; c < columns_.size(); ++c) {
    const DatasetSpec& spec = ColumnSpec(c);
    DescribeDataset(columns_[c].id(), file_, JoinPath(group_name_, spec.name), spec.units,
                    spec.long_name);
  }
  // CF: the instance variable names each trajectory; the count variable names its rows.
  const std::string index_name = JoinPath(group_name_, kEpisodeSpecs[kEpisodeIndex].name);
  WriteStringAttribute(columns_[kFirstEpisodeColumn + kEpisodeIndex].id(), file_, index_name,
                       "cf_role", "trajectory_id");
  WriteStringAttribute(columns_[kRowSizeColumn].id(), file_,
                       JoinPath(group_name_, kRowSizeSpec.name), "sample_dimension", kRowDim);
  for (const DatasetSpec* spec : {&kQSpec, &kUsesCpSpec}) {
    DescribeDataset(OpenDataset(spec->name).get(), file_, JoinPath(group_name_, spec->name),
                    spec->units, spec->long_name);
  }
  for (Handle& scale : scales) {
    CheckOk(scale.Close(), file_, fmt::format("group '{}'", group_name_), "H5Dclose");
  }
  AttachSetScales(g, file_, group_name_, false);
}

void AttachSetScales(hid_t group, const std::string& file, const std::string& group_name,
                     bool replace) {
  auto open = [&](const char* name) {
    return Handle(CheckId(H5Dopen2(group, name, H5P_DEFAULT), file,
                          DatasetWhat(JoinPath(group_name, name)), "H5Dopen2"),
                  H5Dclose);
  };
  auto drop = [&](hid_t obj, const char* name, const char* attr) {
    const std::string what =
        fmt::format("attribute '{}' of '{}'", attr, JoinPath(group_name, name));
    const htri_t exists = H5Aexists(obj, attr);
    CheckOk(exists < 0 ? -1 : 0, file, what, "H5Aexists");
    if (exists > 0) CheckOk(H5Adelete(obj, attr), file, what, "H5Adelete");
  };
  std::vector<Handle> scales;
  for (const ScaleSpec& spec : kScaleSpecs) {
    scales.push_back(open(spec.dim));
    if (replace) drop(scales.back().get(), spec.dim, "REFERENCE_LIST");
  }
  auto attach = [&](const DatasetSpec& spec) {
    Handle dset = open(spec.name);
    if (replace) drop(dset.get(), spec.name, "DIMENSION_LIST");
    std::vector<hid_t> ids;
    for (int a = 0; a < 4 && spec.dims[a] != nullptr; ++a) {
      for (size_t i = 0; i < std::size(kScaleSpecs); ++i) {
        if (std::strcmp(kScaleSpecs[i].dim, spec.dims[a]) == 0) ids.push_back(scales[i].get());
      }
    }
    AttachScales(dset.get(), file, JoinPath(group_name, spec.name), ids);
    CheckOk(dset.Close(), file, DatasetWhat(JoinPath(group_name, spec.name)), "H5Dclose");
  };
  for (const DatasetSpec* spec : kSetSpecs) attach(*spec);
  // An ACI set's columns come last (SetCore's column order).
  if (HasAciColumns(group, file, group_name)) {
    for (const DatasetSpec& spec : kAciSpecs) attach(spec);
  }
  for (size_t i = 0; i < scales.size(); ++i) {
    CheckOk(scales[i].Close(), file, DatasetWhat(JoinPath(group_name, kScaleSpecs[i].dim)),
            "H5Dclose");
  }
}

void SetCore::Finish() {
  const State state = state_.load();
  if (state == State::kFinished) return;
  if (state != State::kOpen) ThrowNotOpen("Finish");
  try {
    // The partial last chunks (episode_offset is written already).
    inline_->Clear(-1);
    for (size_t c = 0; c < columns_.size(); ++c) {
      if (c != kOffsetColumn) stagers_[c].CopyPartial(*inline_, c);
    }
    inline_->Encode();
    WriteStaged(*inline_);
    DescribeAndAttach();
    for (Column& c : columns_) c.Close();
    CheckOk(group_.Close(), file_, fmt::format("group '{}'", group_name_), "H5Gclose");
  } catch (...) {
    state_.store(State::kFailed);
    throw;
  }
  inline_.reset();
  stagers_.clear();
  state_.store(State::kFinished);
}

void SetCore::Abandon() {
  for (Column& c : columns_) c.Abandon();
  group_.Close();
  if (state_.load() != State::kFinished) state_.store(State::kClosed);
}

void SetCore::ThrowNotOpen(const char* op) const {
  const State state = state_.load();
  const char* why = state == State::kFinished ? "the set is already finished"
                    : state == State::kFailed ? "an earlier write to the set failed"
                                               : "the output was committed or destroyed";
  throw std::logic_error(
      fmt::format("{}: episode set '{}': {} called but {}", file_, group_name_, op, why));
}

void SetCore::Validate(const EpisodeRecord& r) const {
  auto fail = [&](const std::string& why) {
    throw std::invalid_argument(fmt::format("{}: episode set '{}': episode {}: {}", file_,
                                            group_name_, r.episode_index, why));
  };
  if (r.episode_index != first_index_ + staged_episodes_) {
    fail(fmt::format("expected episode_index {} (episodes must arrive in order)",
                     first_index_ + staged_episodes_));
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
      r.scores.size() >= n * static_cast<size_t>(h_) &&
      (!aci_ || (r.missed.size() >= n * static_cast<size_t>(h_) &&
                 r.mean_radius.size() >= n * static_cast<size_t>(h_) &&
                 r.observed_errors.size() >= n * static_cast<size_t>(h_) &&
                 r.missed_errors.size() >= n * static_cast<size_t>(h_)));
  if (!sizes_ok) fail("record buffers are smaller than num_rows needs (call Allocate)");
}

}  // namespace endocp::h5_detail
