#include "engine/training_data.h"

#include <algorithm>
#include <cmath>
#include <stdexcept>

#include <fmt/format.h>

#include "engine/episode_set_reader.h"
#include "engine/h5_output.h"
#include "engine/repeated_sets.h"
#include "common/hdf5_handle.h"
#include "common/hdf5_storage_check.h"

namespace endocp {

H5TrajectorySource::H5TrajectorySource(const TrainingDataSettings& settings)
    : settings_(settings) {
  if (settings.paths.empty()) throw std::invalid_argument("training data: no file given");
  if (settings.groups.empty()) throw std::invalid_argument("training data: no group given");
  if (settings.episode_begin < 0 ||
      (settings.episode_end >= 0 && settings.episode_end <= settings.episode_begin))
    throw std::invalid_argument(fmt::format("training data: bad episode range [{}, {})",
                                            settings.episode_begin, settings.episode_end));
  if (settings.cache_bytes < 0) throw std::invalid_argument("training data: cache_bytes < 0");
  const std::string& first_path = settings.paths.front();
  for (const std::string& group : settings.groups) {
    int64_t position = 0;  // of the file's first episode in the concatenated set
    for (const std::string& path : settings.paths) {
      Set set;
      set.path = path;
      set.group = group;
      set.reader = EpisodeSetReader::Open(path, group);
      const EpisodeSetSummary& sum = set.reader->summary();
      const double dt = set.reader->info().dt;
      if (sets_.empty()) {
        dt_ = dt;
      } else if (dt != dt_) {
        throw std::runtime_error(fmt::format("{}: group '{}' has dt = {} s, {} group '{}' {} s",
                                             path, group, dt, sets_[0].path, sets_[0].group,
                                             dt_));
      }
      if (sum.num_agents < 1 || sum.num_agents > kMaxPredictedAgents)
        throw std::runtime_error(fmt::format("{}: group '{}': {} agents, the predictor holds "
                                             "1..{}", path, group, sum.num_agents,
                                             kMaxPredictedAgents));
      set.num_agents = sum.num_agents;
      const int64_t begin = std::max<int64_t>(settings.episode_begin - position, 0);
      const int64_t end =
          settings.episode_end < 0
              ? sum.num_episodes
              : std::clamp<int64_t>(settings.episode_end - position, 0, sum.num_episodes);
      const int s = static_cast<int>(sets_.size());
      for (int64_t e = begin; e < end; ++e) {
        // A non_finite_state episode ends on the row whose state is not finite; the rows
        // before it are a valid trajectory.
        const bool cut = set.reader->Status(e) == EpisodeStatus::kNonFiniteState;
        const int rows = set.reader->EpisodeRows(e) - (cut ? 1 : 0);
        if (rows >= 1) index_.push_back({s, rows, e, -1});
      }
      position += sum.num_episodes;
      sets_.push_back(std::move(set));
    }
    // A range past the data is refused, not cut silently to what there is.
    if (settings.episode_end > position) {
      throw std::invalid_argument(fmt::format(
          "{}{}: group '{}' holds {} episodes, fewer than the range [{}, {}) asks for",
          first_path, settings.paths.size() > 1 ? " and the other files" : "", group, position,
          settings.episode_begin, settings.episode_end));
    }
  }
  std::vector<SetInput> inputs;
  for (const Set& set : sets_) inputs.push_back({set.path, set.group, set.reader->summary().num_episodes});
  if (const std::string repeated = RepeatedEpisodesProblem(inputs); !repeated.empty())
    throw RepeatedEpisodes(repeated);
  if (!(std::isfinite(dt_) && dt_ > 0))
    throw std::runtime_error(fmt::format("{}: attribute 'dt': expected a finite Δ > 0 [s], found {}",
                                         first_path, dt_));
  if (index_.empty())
    throw std::invalid_argument(fmt::format("{}{}: no episode in range [{}, {}) of the given groups",
                                            first_path,
                                            settings.paths.size() > 1 ? " and the other files" : "",
                                            settings.episode_begin, settings.episode_end));
}

H5TrajectorySource::~H5TrajectorySource() = default;

int H5TrajectorySource::num_agents(int64_t i) const { return sets_[index_.at(i).set].num_agents; }

std::string H5TrajectorySource::Describe(int64_t i) const {
  const Entry& e = index_.at(i);
  const Set& set = sets_[e.set];
  if (settings_.paths.size() > 1) return fmt::format("{}:{}:{}", set.path, set.group, e.episode);
  return fmt::format("{}:{}", set.group, e.episode);
}

void H5TrajectorySource::Load(int64_t i, Trajectory& out) {
  Entry& e = index_.at(i);
  const int n = sets_[e.set].num_agents;
  const size_t values = static_cast<size_t>(e.rows) * n * 4;
  out.num_agents = n;
  out.num_rows = e.rows;
  out.state.resize(values);
  if (e.cache_slot >= 0) {
    std::copy_n(cache_[e.cache_slot].data(), values, out.state.data());
    return;
  }
  sets_[e.set].reader->ReadEpisode(e.episode, record_);
  ++file_reads_;
  std::copy_n(record_.state.data(), values, out.state.data());
  const auto bytes = static_cast<int64_t>(values * sizeof(double));
  if (cached_bytes_ + bytes <= settings_.cache_bytes) {
    e.cache_slot = static_cast<int64_t>(cache_.size());
    cache_.push_back(out.state);
    cached_bytes_ += bytes;
  }
}

}  // namespace endocp

// ---------------------------------------------------------------------------------------
// Training checkpoints

namespace endocp {
namespace {

std::vector<double> ToVector(const Eigen::VectorXd& v) { return {v.data(), v.data() + v.size()}; }

[[noreturn]] void CheckpointError(const std::string& path, const std::string& what) {
  throw std::runtime_error(fmt::format("{}: training checkpoint: {}", path, what));
}

std::vector<double> ReadVector(hid_t file, const std::string& path, const char* name,
                               hsize_t expected) {
  h5::Handle d(H5Dopen2(file, name, H5P_DEFAULT), H5Dclose);
  if (!d.valid()) CheckpointError(path, fmt::format("dataset '{}' is missing", name));
  h5::Handle space(H5Dget_space(d.get()), H5Sclose);
  hsize_t n = 0;
  if (H5Sget_simple_extent_ndims(space.get()) != 1 ||
      H5Sget_simple_extent_dims(space.get(), &n, nullptr) < 0 || n != expected) {
    CheckpointError(path, fmt::format("dataset '{}': expected {} values, found {}", name, expected,
                                      n));
  }
  const std::string storage = h5::StorageProblem(d.get());
  if (!storage.empty()) throw DamagedData(fmt::format("{}: dataset '/{}': {}", path, name, storage));
  std::vector<double> v(n);
  if (n > 0 && H5Dread(d.get(), H5T_NATIVE_DOUBLE, H5S_ALL, H5S_ALL, H5P_DEFAULT, v.data()) < 0)
    CheckpointError(path, fmt::format("dataset '{}' cannot be read as float64", name));
  return v;
}

template <class T>
T ReadAttr(hid_t file, const std::string& path, const char* name, hid_t mem_type) {
  T v{};
  if (H5Aexists(file, name) <= 0) CheckpointError(path, fmt::format("attribute '{}' is missing", name));
  h5::Handle a(H5Aopen(file, name, H5P_DEFAULT), H5Aclose);
  h5::Handle space(a.valid() ? H5Aget_space(a.get()) : H5I_INVALID_HID, H5Sclose);
  h5::Handle type(a.valid() ? H5Aget_type(a.get()) : H5I_INVALID_HID, H5Tclose);
  const H5T_class_t cls = H5Tget_class(mem_type);
  if (!space.valid() || !type.valid() || H5Sget_simple_extent_npoints(space.get()) != 1 ||
      H5Tget_class(type.get()) != cls || H5Aread(a.get(), mem_type, &v) < 0)
    CheckpointError(path, fmt::format("attribute '{}': expected a scalar {}", name,
                                      cls == H5T_FLOAT ? "float" : "integer"));
  return v;
}

Eigen::VectorXd ToEigen(const std::vector<double>& v) {
  return Eigen::Map<const Eigen::VectorXd>(v.data(), static_cast<Eigen::Index>(v.size()));
}

}  // namespace

void SaveTrainCheckpoint(const LstmTrainCheckpoint& c, const std::string& path) {
  std::unique_ptr<H5Output> out = H5Output::Create(path, H5Settings{});
  const auto p = static_cast<int64_t>(c.optimizer.params.size());
  const auto e = static_cast<int64_t>(c.epochs.size());
  out->SetStringAttr("/", "format", kTrainCheckpointFormat);
  out->SetIntAttr("/", "epoch", c.optimizer.epoch);
  out->SetIntAttr("/", "adam_step", c.optimizer.adam_step);
  out->SetIntAttr("/", "best_epoch", c.best_epoch);
  out->SetIntAttr("/", "since_best", c.since_best);
  out->SetDoubleAttr("/", "best_loss", c.best_loss);
  out->WriteDoubles("/params", {p}, ToVector(c.optimizer.params));
  out->WriteDoubles("/adam_m", {p}, ToVector(c.optimizer.adam_m));
  out->WriteDoubles("/adam_v", {p}, ToVector(c.optimizer.adam_v));
  out->WriteDoubles("/best", {p}, ToVector(c.best));
  std::vector<double> train, val, improved, secs, wps;
  for (const LstmEpochReport& r : c.epochs) {
    train.push_back(r.train_loss);
    val.push_back(r.validation_loss);
    improved.push_back(r.improved ? 1.0 : 0.0);
    secs.push_back(r.seconds);
    wps.push_back(r.windows_per_second);
  }
  out->WriteDoubles("/epoch_train_loss", {e}, train);
  out->WriteDoubles("/epoch_validation_loss", {e}, val);
  out->WriteDoubles("/epoch_improved", {e}, improved);
  out->WriteDoubles("/epoch_seconds", {e}, secs);
  out->WriteDoubles("/epoch_windows_per_second", {e}, wps);
  out->Commit();
}

LstmTrainCheckpoint LoadTrainCheckpoint(const std::string& path) {
  h5::QuietHdf5();
  h5::Handle file(H5Fopen(path.c_str(), H5F_ACC_RDONLY, H5P_DEFAULT), H5Fclose);
  if (!file.valid()) CheckpointError(path, "cannot open it as HDF5");
  const hid_t f = file.get();
  LstmTrainCheckpoint c;
  c.optimizer.epoch = static_cast<int>(ReadAttr<int64_t>(f, path, "epoch", H5T_NATIVE_INT64));
  c.optimizer.adam_step = ReadAttr<int64_t>(f, path, "adam_step", H5T_NATIVE_INT64);
  c.best_epoch = static_cast<int>(ReadAttr<int64_t>(f, path, "best_epoch", H5T_NATIVE_INT64));
  c.since_best = static_cast<int>(ReadAttr<int64_t>(f, path, "since_best", H5T_NATIVE_INT64));
  c.best_loss = ReadAttr<double>(f, path, "best_loss", H5T_NATIVE_DOUBLE);
  if (c.optimizer.epoch < 0 || c.optimizer.epoch > 1000000)
    CheckpointError(path, fmt::format("attribute 'epoch' = {} is out of range", c.optimizer.epoch));
  h5::Handle d(H5Dopen2(f, "params", H5P_DEFAULT), H5Dclose);
  if (!d.valid()) CheckpointError(path, "dataset 'params' is missing");
  h5::Handle space(H5Dget_space(d.get()), H5Sclose);
  hsize_t p = 0;
  if (H5Sget_simple_extent_ndims(space.get()) != 1 ||
      H5Sget_simple_extent_dims(space.get(), &p, nullptr) < 0 || p > (hsize_t{1} << 26))
    CheckpointError(path, "dataset 'params' must be one-dimensional and at most 2^26 values");
  c.optimizer.params = ToEigen(ReadVector(f, path, "params", p));
  c.optimizer.adam_m = ToEigen(ReadVector(f, path, "adam_m", p));
  c.optimizer.adam_v = ToEigen(ReadVector(f, path, "adam_v", p));
  c.best = ToEigen(ReadVector(f, path, "best", p));
  const auto e = static_cast<hsize_t>(c.optimizer.epoch);
  const std::vector<double> train = ReadVector(f, path, "epoch_train_loss", e);
  const std::vector<double> val = ReadVector(f, path, "epoch_validation_loss", e);
  const std::vector<double> improved = ReadVector(f, path, "epoch_improved", e);
  const std::vector<double> secs = ReadVector(f, path, "epoch_seconds", e);
  const std::vector<double> wps = ReadVector(f, path, "epoch_windows_per_second", e);
  for (hsize_t i = 0; i < e; ++i) {
    LstmEpochReport r;
    r.epoch = static_cast<int>(i + 1);
    r.train_loss = train[i];
    r.validation_loss = val[i];
    r.improved = improved[i] != 0.0;
    r.seconds = secs[i];
    r.windows_per_second = wps[i];
    c.epochs.push_back(r);
  }
  return c;
}

}  // namespace endocp
