// HDF5 writer and reader for episode sets; the only file that includes HDF5 headers.
// Layout and conventions: docs/file_format.md.
#include "engine/h5_output.h"
#include "engine/episode_set_reader.h"

#include <hdf5.h>
#include <sys/stat.h>
#include <unistd.h>

#include <algorithm>
#include <cerrno>
#include <cmath>
#include <cstdio>
#include <cstring>
#include <filesystem>
#include <iterator>
#include <limits>
#include <stdexcept>
#include <string>
#include <utility>
#include <vector>

#include <fmt/format.h>

#include "common/atomic_file.h"
#include "common/hdf5_handle.h"
#include "solvers/mpc_solver.h"

namespace endocp {
namespace {

// Per-episode datasets hold one row per episode, so their chunks hold this many episodes
// at most; episode counts are often small, and chunk_rows may be tiny in tests.
constexpr hsize_t kMaxEpisodeChunk = 1024;
// The largest chunk a reader accepts, and the writer's largest chunk_rows: 65536 rows of
// N = 8, H = 30 predictions are 240 MiB.
constexpr size_t kMaxChunkBytes = size_t{256} << 20;
constexpr int kMaxChunkRows = 65536;
// Offsets are validated in blocks of this many values so Open's memory does not grow with E.
constexpr hsize_t kOffsetScanBlock = 4096;
// HDF5's default per-dataset chunk cache; a reader dataset whose chunks are larger gets a
// cache of two chunks, so an episode straddling a chunk boundary decompresses each once.
constexpr size_t kDefaultChunkCacheBytes = size_t{1} << 20;

// ---------------------------------------------------------------------------------------
// Handles and errors

using h5::Handle;
using h5::QuietHdf5;
using h5::TakeHdf5Error;

// `what` names the object, e.g. "dataset '/state'".
[[noreturn]] void ThrowHdf5(const std::string& file, const std::string& what, const char* op) {
  throw std::runtime_error(fmt::format("{}: {}: {} failed: {}", file, what, op, TakeHdf5Error()));
}

hid_t CheckId(hid_t id, const std::string& file, const std::string& what, const char* op) {
  if (id < 0) ThrowHdf5(file, what, op);
  return id;
}

void CheckOk(herr_t rc, const std::string& file, const std::string& what, const char* op) {
  if (rc < 0) ThrowHdf5(file, what, op);
}

std::string DatasetWhat(const std::string& full_name) {
  return fmt::format("dataset '{}'", full_name);
}

// "/" + "state" -> "/state"; "/train" + "state" -> "/train/state".
std::string JoinPath(const std::string& group, const std::string& name) {
  return group == "/" ? "/" + name : group + "/" + name;
}

// ---------------------------------------------------------------------------------------
// Types

struct EnumLabel {
  const char* name;
  int8_t value;
};

constexpr EnumLabel kSolveStatusLabels[] = {
    {"converged", 0},         {"acceptable", 1},    {"max_iterations", 2},
    {"numerical_failure", 3}, {"invalid_input", 4}, {"not_solved", 5},
};
static_assert(std::size(kSolveStatusLabels) == kNumSolveStatus,
              "solve_status labels must cover SolveStatus");
static_assert(static_cast<int>(SolveStatus::kConverged) == 0 &&
                  static_cast<int>(SolveStatus::kAcceptable) == 1 &&
                  static_cast<int>(SolveStatus::kMaxIterations) == 2 &&
                  static_cast<int>(SolveStatus::kNumericalFailure) == 3 &&
                  static_cast<int>(SolveStatus::kInvalidInput) == 4 &&
                  static_cast<int>(SolveStatus::kNotSolved) == 5,
              "solve_status labels must match SolveStatus values");

constexpr EnumLabel kEpisodeStatusLabels[] = {
    {"all_at_goal", 0}, {"collision", 1}, {"timeout", 2}, {"non_finite_state", 3}};
static_assert(std::size(kEpisodeStatusLabels) == kNumEpisodeStatus,
              "status labels must cover EpisodeStatus");
static_assert(static_cast<int>(EpisodeStatus::kAllAtGoal) == 0 &&
                  static_cast<int>(EpisodeStatus::kCollision) == 1 &&
                  static_cast<int>(EpisodeStatus::kTimeout) == 2 &&
                  static_cast<int>(EpisodeStatus::kNonFiniteState) == 3,
              "status labels must match EpisodeStatus values");

enum class Kind { kFloat64, kInt8, kInt16, kInt32, kInt64, kSolveStatus, kEpisodeStatus };

const EnumLabel* Labels(Kind kind, size_t* count) {
  if (kind == Kind::kSolveStatus) {
    *count = std::size(kSolveStatusLabels);
    return kSolveStatusLabels;
  }
  *count = std::size(kEpisodeStatusLabels);
  return kEpisodeStatusLabels;
}

Handle MakeEnum(hid_t base, Kind kind) {
  Handle type(H5Tenum_create(base), H5Tclose);
  if (!type.valid()) return type;
  size_t count = 0;
  const EnumLabel* labels = Labels(kind, &count);
  for (size_t i = 0; i < count; ++i) {
    if (H5Tenum_insert(type.get(), labels[i].name, &labels[i].value) < 0) return Handle();
  }
  return type;
}

// File types are fixed little-endian so files do not depend on the writing machine.
Handle FileType(Kind kind) {
  switch (kind) {
    case Kind::kFloat64: return Handle(H5Tcopy(H5T_IEEE_F64LE), H5Tclose);
    case Kind::kInt8: return Handle(H5Tcopy(H5T_STD_I8LE), H5Tclose);
    case Kind::kInt16: return Handle(H5Tcopy(H5T_STD_I16LE), H5Tclose);
    case Kind::kInt32: return Handle(H5Tcopy(H5T_STD_I32LE), H5Tclose);
    case Kind::kInt64: return Handle(H5Tcopy(H5T_STD_I64LE), H5Tclose);
    case Kind::kSolveStatus:
    case Kind::kEpisodeStatus: return MakeEnum(H5T_STD_I8LE, kind);
  }
  return Handle();
}

Handle MemType(Kind kind) {
  switch (kind) {
    case Kind::kFloat64: return Handle(H5Tcopy(H5T_NATIVE_DOUBLE), H5Tclose);
    case Kind::kInt8: return Handle(H5Tcopy(H5T_NATIVE_INT8), H5Tclose);
    case Kind::kInt16: return Handle(H5Tcopy(H5T_NATIVE_INT16), H5Tclose);
    case Kind::kInt32: return Handle(H5Tcopy(H5T_NATIVE_INT32), H5Tclose);
    case Kind::kInt64: return Handle(H5Tcopy(H5T_NATIVE_INT64), H5Tclose);
    case Kind::kSolveStatus:
    case Kind::kEpisodeStatus: return MakeEnum(H5T_NATIVE_INT8, kind);
  }
  return Handle();
}

size_t ElementSize(Kind kind) {
  switch (kind) {
    case Kind::kFloat64: return 8;
    case Kind::kInt8: return 1;
    case Kind::kInt16: return 2;
    case Kind::kInt32: return 4;
    case Kind::kInt64: return 8;
    case Kind::kSolveStatus:
    case Kind::kEpisodeStatus: return 1;
  }
  return 0;
}

std::string DescribeLabels(const EnumLabel* labels, size_t count) {
  std::string out = "{";
  for (size_t i = 0; i < count; ++i) {
    out += fmt::format("{}{}={}", i == 0 ? "" : ", ", labels[i].name, labels[i].value);
  }
  return out + "}";
}

std::string DescribeKind(Kind kind) {
  switch (kind) {
    case Kind::kFloat64: return "float64";
    case Kind::kInt8: return "int8";
    case Kind::kInt16: return "int16";
    case Kind::kInt32: return "int32";
    case Kind::kInt64: return "int64";
    case Kind::kSolveStatus:
    case Kind::kEpisodeStatus: {
      size_t count = 0;
      const EnumLabel* labels = Labels(kind, &count);
      return "enum int8 " + DescribeLabels(labels, count);
    }
  }
  return "?";
}

std::string DescribeIntegerOrFloat(hid_t type) {
  const H5T_class_t cls = H5Tget_class(type);
  const size_t bits = H5Tget_size(type) * 8;
  if (cls == H5T_FLOAT) return fmt::format("float{}", bits);
  if (cls == H5T_INTEGER) {
    return fmt::format("{}int{}", H5Tget_sign(type) == H5T_SGN_NONE ? "u" : "", bits);
  }
  return "";
}

std::string DescribeType(hid_t type) {
  switch (H5Tget_class(type)) {
    case H5T_FLOAT:
    case H5T_INTEGER: return DescribeIntegerOrFloat(type);
    case H5T_STRING: return "string";
    case H5T_COMPOUND: return "compound";
    case H5T_ARRAY: return "array";
    case H5T_VLEN: return "vlen";
    case H5T_ENUM: {
      Handle base(H5Tget_super(type), H5Tclose);
      std::string out = "enum " + (base.valid() ? DescribeIntegerOrFloat(base.get()) : "?") + " {";
      const int n = H5Tget_nmembers(type);
      for (int i = 0; i < n; ++i) {
        char* name = H5Tget_member_name(type, static_cast<unsigned>(i));
        long long value = 0;
        if (base.valid() && H5Tget_size(base.get()) <= sizeof(value)) {
          // Member values are raw base-type bytes; widen through the base type's size.
          unsigned char raw[sizeof(value)] = {};
          H5Tget_member_value(type, static_cast<unsigned>(i), raw);
          if (H5Tget_size(base.get()) == 1) {
            value = static_cast<int8_t>(raw[0]);
          } else {
            std::memcpy(&value, raw, H5Tget_size(base.get()));
          }
        }
        out += fmt::format("{}{}={}", i == 0 ? "" : ", ", name != nullptr ? name : "?", value);
        H5free_memory(name);
      }
      return out + "}";
    }
    default: return "an unsupported type";
  }
}

bool EnumMatches(hid_t type, Kind kind) {
  if (H5Tget_class(type) != H5T_ENUM) return false;
  Handle base(H5Tget_super(type), H5Tclose);
  if (!base.valid() || H5Tget_class(base.get()) != H5T_INTEGER || H5Tget_size(base.get()) != 1 ||
      H5Tget_sign(base.get()) != H5T_SGN_2) {
    return false;
  }
  size_t count = 0;
  const EnumLabel* labels = Labels(kind, &count);
  if (H5Tget_nmembers(type) != static_cast<int>(count)) return false;
  for (unsigned i = 0; i < count; ++i) {
    char* name = H5Tget_member_name(type, i);
    int8_t value = 0;
    const bool got_value = H5Tget_member_value(type, i, &value) >= 0;
    bool found = false;
    for (size_t j = 0; j < count && name != nullptr && got_value; ++j) {
      found = found || (std::strcmp(labels[j].name, name) == 0 && labels[j].value == value);
    }
    H5free_memory(name);
    if (!found) return false;
  }
  return true;
}

bool TypeMatches(hid_t type, Kind kind) {
  const H5T_class_t cls = H5Tget_class(type);
  switch (kind) {
    case Kind::kFloat64: return cls == H5T_FLOAT && H5Tget_size(type) == 8;
    case Kind::kInt8:
    case Kind::kInt16:
    case Kind::kInt32:
    case Kind::kInt64:
      return cls == H5T_INTEGER && H5Tget_size(type) == ElementSize(kind) &&
             H5Tget_sign(type) == H5T_SGN_2;
    case Kind::kSolveStatus:
    case Kind::kEpisodeStatus: return EnumMatches(type, kind);
  }
  return false;
}

// ---------------------------------------------------------------------------------------
// Dataset table, shared by the writer and the reader so the two cannot drift apart.

constexpr int kDimN = -1;  // number of agents
constexpr int kDimH = -2;  // horizon

struct DatasetSpec {
  const char* name;
  Kind kind;
  int inner_rank;  // dimensions after the first (row or episode) axis
  int inner[3];
};

enum StepColumn { kState, kControl, kPrediction, kSolveStatusCol, kSolveIterations, kSlack,
                  kNumStepColumns };
constexpr DatasetSpec kStepSpecs[] = {
    {"state", Kind::kFloat64, 2, {kDimN, 4}},
    {"control", Kind::kFloat64, 2, {kDimN, 2}},
    {"prediction", Kind::kFloat64, 3, {kDimN, kDimH, 2}},
    {"solve_status", Kind::kSolveStatus, 1, {kDimN}},
    {"solve_iterations", Kind::kInt16, 1, {kDimN}},
    {"slack", Kind::kFloat64, 1, {kDimN}},
};
static_assert(std::size(kStepSpecs) == kNumStepColumns, "one spec per step column");

enum EpisodeColumn { kCollided, kReachedGoal, kSuccess, kNavTime, kDeviation, kSolverFailures,
                     kSolves, kPredictorFailures, kMinDistance, kStatus, kEpisodeIndex, kStart,
                     kGoal, kScores, kNumEpisodeColumns };
constexpr DatasetSpec kEpisodeSpecs[] = {
    {"collided", Kind::kInt8, 1, {kDimN}},
    {"reached_goal", Kind::kInt8, 1, {kDimN}},
    {"success", Kind::kInt8, 0, {}},
    {"nav_time", Kind::kFloat64, 1, {kDimN}},
    {"deviation", Kind::kFloat64, 1, {kDimN}},
    {"solver_failures", Kind::kInt32, 1, {kDimN}},
    {"solves", Kind::kInt32, 1, {kDimN}},
    {"predictor_failures", Kind::kInt32, 1, {kDimN}},
    {"min_distance", Kind::kFloat64, 0, {}},
    {"status", Kind::kEpisodeStatus, 0, {}},
    {"episode_index", Kind::kInt64, 0, {}},
    {"start", Kind::kFloat64, 2, {kDimN, 2}},
    {"goal", Kind::kFloat64, 2, {kDimN, 2}},
    {"scores", Kind::kFloat64, 2, {kDimN, kDimH}},
};
static_assert(std::size(kEpisodeSpecs) == kNumEpisodeColumns, "one spec per episode column");

constexpr DatasetSpec kOffsetSpec = {"episode_offset", Kind::kInt64, 0, {}};

std::vector<hsize_t> InnerDims(const DatasetSpec& spec, int n, int h) {
  std::vector<hsize_t> dims;
  for (int i = 0; i < spec.inner_rank; ++i) {
    const int d = spec.inner[i];
    dims.push_back(static_cast<hsize_t>(d == kDimN ? n : d == kDimH ? h : d));
  }
  return dims;
}

std::string DescribeShape(const std::vector<hsize_t>& dims) {
  std::string out = "(";
  for (size_t i = 0; i < dims.size(); ++i) out += fmt::format("{}{}", i == 0 ? "" : ", ", dims[i]);
  return out + (dims.size() == 1 ? ",)" : ")");
}

// ---------------------------------------------------------------------------------------
// Attributes

void WriteAttribute(hid_t obj, const std::string& file, const std::string& obj_name,
                    const char* name, hid_t file_type, hid_t mem_type, const void* value) {
  const std::string what = fmt::format("attribute '{}' of '{}'", name, obj_name);
  // Replacing keeps "/" writable by both WriteProvenance and BeginSet("/"), which each
  // set format_version.
  const htri_t exists = H5Aexists(obj, name);
  CheckOk(exists < 0 ? -1 : 0, file, what, "H5Aexists");
  if (exists > 0) CheckOk(H5Adelete(obj, name), file, what, "H5Adelete");
  Handle space(CheckId(H5Screate(H5S_SCALAR), file, what, "H5Screate"), H5Sclose);
  Handle attr(CheckId(H5Acreate2(obj, name, file_type, space.get(), H5P_DEFAULT, H5P_DEFAULT),
                      file, what, "H5Acreate2"),
              H5Aclose);
  CheckOk(H5Awrite(attr.get(), mem_type, value), file, what, "H5Awrite");
  CheckOk(attr.Close(), file, what, "H5Aclose");
}

// Strings are fixed-length, so every byte of the file is set by us: variable-length
// strings go to a global heap collection whose unused tail is not guaranteed to be
// initialised, which would break byte-identical files.
void WriteStringAttribute(hid_t obj, const std::string& file, const std::string& obj_name,
                          const char* name, const std::string& value) {
  const std::string what = fmt::format("attribute '{}' of '{}'", name, obj_name);
  Handle type(CheckId(H5Tcopy(H5T_C_S1), file, what, "H5Tcopy"), H5Tclose);
  const size_t size = std::max<size_t>(1, value.size());  // HDF5 rejects size 0
  CheckOk(H5Tset_size(type.get(), size), file, what, "H5Tset_size");
  CheckOk(H5Tset_strpad(type.get(), H5T_STR_NULLPAD), file, what, "H5Tset_strpad");
  CheckOk(H5Tset_cset(type.get(), H5T_CSET_UTF8), file, what, "H5Tset_cset");
  std::string padded = value;
  padded.resize(size, '\0');
  WriteAttribute(obj, file, obj_name, name, type.get(), type.get(), padded.data());
}

void WriteIntAttribute(hid_t obj, const std::string& file, const std::string& obj_name,
                       const char* name, int32_t value) {
  WriteAttribute(obj, file, obj_name, name, H5T_STD_I32LE, H5T_NATIVE_INT32, &value);
}

Handle OpenAttribute(hid_t obj, const std::string& file, const std::string& obj_name,
                     const char* name, const char* expected) {
  const htri_t exists = H5Aexists(obj, name);
  if (exists <= 0) {
    H5Eclear2(H5E_DEFAULT);
    throw std::runtime_error(fmt::format("{}: attribute '{}' of '{}': expected {}, found none",
                                         file, name, obj_name, expected));
  }
  const std::string what = fmt::format("attribute '{}' of '{}'", name, obj_name);
  return Handle(CheckId(H5Aopen(obj, name, H5P_DEFAULT), file, what, "H5Aopen"), H5Aclose);
}

// Reads a scalar integer (any width and sign; HDF5 converts) or float attribute.
template <typename T>
T ReadNumberAttribute(hid_t obj, const std::string& file, const std::string& obj_name,
                      const char* name, H5T_class_t cls, hid_t mem_type) {
  const char* expected = cls == H5T_FLOAT ? "a scalar float" : "a scalar integer";
  Handle attr = OpenAttribute(obj, file, obj_name, name, expected);
  const std::string what = fmt::format("attribute '{}' of '{}'", name, obj_name);
  Handle type(CheckId(H5Aget_type(attr.get()), file, what, "H5Aget_type"), H5Tclose);
  Handle space(CheckId(H5Aget_space(attr.get()), file, what, "H5Aget_space"), H5Sclose);
  if (H5Tget_class(type.get()) != cls || H5Sget_simple_extent_npoints(space.get()) != 1) {
    throw std::runtime_error(fmt::format("{}: {}: expected {}, found {} with {} values", file,
                                         what, expected, DescribeType(type.get()),
                                         H5Sget_simple_extent_npoints(space.get())));
  }
  T value{};
  CheckOk(H5Aread(attr.get(), mem_type, &value), file, what, "H5Aread");
  return value;
}

std::string ReadStringAttribute(hid_t obj, const std::string& file, const std::string& obj_name,
                                const char* name) {
  Handle attr = OpenAttribute(obj, file, obj_name, name, "a string");
  std::string value;
  const std::string problem = h5::ReadStringAttribute(attr.get(), &value);
  if (!problem.empty()) {
    throw std::runtime_error(fmt::format("{}: attribute '{}' of '{}': expected a string, found {}",
                                         file, name, obj_name, problem));
  }
  return value;
}

// ---------------------------------------------------------------------------------------
// Writing

Handle MakeDcpl(const std::string& file, const std::string& what) {
  Handle dcpl(CheckId(H5Pcreate(H5P_DATASET_CREATE), file, what, "H5Pcreate"), H5Pclose);
  // Creation/modification times would make two runs with the same input differ.
  CheckOk(H5Pset_obj_track_times(dcpl.get(), 0), file, what, "H5Pset_obj_track_times");
  return dcpl;
}

// One extendible dataset, (rows, inner...). Rows are accumulated in a buffer of one chunk
// and written as a chunk-aligned block when it fills, so each chunk is compressed once
// and memory is one chunk per dataset, whatever the number of episodes.
class Column {
 public:
  Column(hid_t group, const std::string& file, const std::string& full_name,
         const DatasetSpec& spec, int n, int h, hsize_t chunk_rows, int deflate_level)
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
    if (deflate_level > 0) {
      CheckOk(H5Pset_deflate(dcpl.get(), static_cast<unsigned>(deflate_level)), file_, what_,
              "H5Pset_deflate");
    }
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

// A fixed-size dataset written once (the set description).
void WriteFixedDataset(hid_t group, const std::string& file, const std::string& full_name,
                       const char* name, hid_t file_type, hid_t mem_type,
                       const std::vector<hsize_t>& dims, const void* data) {
  const std::string what = DatasetWhat(full_name);
  Handle space(CheckId(H5Screate_simple(static_cast<int>(dims.size()), dims.data(), nullptr),
                       file, what, "H5Screate_simple"),
               H5Sclose);
  Handle dcpl = MakeDcpl(file, what);
  Handle dset(CheckId(H5Dcreate2(group, name, file_type, space.get(), H5P_DEFAULT, dcpl.get(),
                                 H5P_DEFAULT),
                      file, what, "H5Dcreate2"),
              H5Dclose);
  CheckOk(H5Dwrite(dset.get(), mem_type, H5S_ALL, H5S_ALL, H5P_DEFAULT, data), file, what,
          "H5Dwrite");
  CheckOk(dset.Close(), file, what, "H5Dclose");
}

// Opens group `group_name` ("/" or "/a/b"), creating missing levels. Each level is created
// here rather than through H5Pset_create_intermediate_group, so that every group gets this
// gcpl (no timestamps).
Handle OpenOrCreateGroup(hid_t file_id, const std::string& file, const std::string& group_name,
                         const std::string& what) {
  Handle current(CheckId(H5Gopen2(file_id, "/", H5P_DEFAULT), file, what, "H5Gopen2"), H5Gclose);
  if (group_name == "/") return current;
  Handle gcpl(CheckId(H5Pcreate(H5P_GROUP_CREATE), file, what, "H5Pcreate"), H5Pclose);
  CheckOk(H5Pset_obj_track_times(gcpl.get(), 0), file, what, "H5Pset_obj_track_times");
  size_t pos = 1;
  while (pos < group_name.size()) {
    const size_t slash = std::min(group_name.find('/', pos), group_name.size());
    const std::string part = group_name.substr(pos, slash - pos);
    const htri_t exists = H5Lexists(current.get(), part.c_str(), H5P_DEFAULT);
    CheckOk(exists < 0 ? -1 : 0, file, what, "H5Lexists");
    hid_t next = exists > 0 ? H5Gopen2(current.get(), part.c_str(), H5P_DEFAULT)
                            : H5Gcreate2(current.get(), part.c_str(), H5P_DEFAULT, gcpl.get(),
                                         H5P_DEFAULT);
    current = Handle(CheckId(next, file, what, exists > 0 ? "H5Gopen2" : "H5Gcreate2"),
                     H5Gclose);
    pos = slash + 1;
  }
  return current;
}

// The state of one episode set. Owned jointly by the output (which must finish it at
// Commit) and by the writer handed to the caller (which may be destroyed first).
class SetCore {
 public:
  SetCore(hid_t file_id, const std::string& file, const std::string& group,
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
                      {static_cast<hsize_t>(n_), static_cast<hsize_t>(h_)}, info.q.data());
    WriteFixedDataset(g, file_, JoinPath(group_name_, "uses_cp"), "uses_cp", H5T_STD_I8LE,
                      H5T_NATIVE_INT8, {static_cast<hsize_t>(n_)}, info.uses_cp.data());

    const auto chunk_rows = static_cast<hsize_t>(settings.chunk_rows);
    const hsize_t episode_chunk = std::min(kMaxEpisodeChunk, chunk_rows);
    for (const DatasetSpec& spec : kStepSpecs) {
      steps_.emplace_back(g, file_, JoinPath(group_name_, spec.name), spec, n_, h_, chunk_rows,
                          settings.deflate_level);
    }
    for (const DatasetSpec& spec : kEpisodeSpecs) {
      episodes_.emplace_back(g, file_, JoinPath(group_name_, spec.name), spec, n_, h_,
                             episode_chunk, settings.deflate_level);
    }
    offsets_.emplace_back(g, file_, offsets_name, kOffsetSpec, n_, h_, episode_chunk,
                          settings.deflate_level);
    const int64_t zero = 0;
    offsets_[0].Append(&zero, 1);
    offsets_[0].Flush();
  }

  void Append(const EpisodeRecord& r) {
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

  void Finish() {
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

  // Releases the handles without writing; later calls through the writer throw.
  void Abandon() {
    for (Column& c : steps_) c.Abandon();
    for (Column& c : episodes_) c.Abandon();
    for (Column& c : offsets_) c.Abandon();
    group_.Close();
    if (state_ != State::kFinished) state_ = State::kClosed;
  }

  bool finished() const { return state_ == State::kFinished; }
  int64_t num_episodes() const { return num_episodes_; }

 private:
  enum class State { kOpen, kFinished, kFailed, kClosed };

  [[noreturn]] void ThrowNotOpen(const char* op) const {
    const char* why = state_ == State::kFinished ? "the set is already finished"
                      : state_ == State::kFailed ? "an earlier write to the set failed"
                                                 : "the output was committed or destroyed";
    throw std::logic_error(
        fmt::format("{}: episode set '{}': {} called but {}", file_, group_name_, op, why));
  }

  void Validate(const EpisodeRecord& r) const {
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

std::string OutputError(const std::string& path, const std::string& reason) {
  return fmt::format("cannot write output '{}': {}", path, reason);
}

std::string NormalizeGroup(const std::string& group) {
  std::string g = group.empty() || group[0] != '/' ? "/" + group : group;
  while (g.size() > 1 && g.back() == '/') g.pop_back();
  return g;
}

class H5OutputImpl : public H5Output {
 public:
  H5OutputImpl(std::string final_path, std::string temp_path, const H5Settings& settings,
               Handle file)
      : final_path_(std::move(final_path)), temp_path_(std::move(temp_path)),
        settings_(settings), file_(std::move(file)) {}

  ~H5OutputImpl() override {
    if (committed_) return;
    QuietHdf5();
    for (auto& set : sets_) set->Abandon();
    file_.Close();
    unlink(temp_path_.c_str());
  }

  void WriteProvenance(const RunProvenance& p) override {
    QuietHdf5();
    RequireOpen("WriteProvenance");
    const std::string what = "group '/'";
    Handle root(CheckId(H5Gopen2(file_.get(), "/", H5P_DEFAULT), final_path_, what, "H5Gopen2"),
                H5Gclose);
    const hid_t g = root.get();
    WriteStringAttribute(g, final_path_, "/", "version", p.version);
    WriteStringAttribute(g, final_path_, "/", "git_commit", p.git_commit);
    WriteStringAttribute(g, final_path_, "/", "config", p.config_text);
    WriteStringAttribute(g, final_path_, "/", "library_versions", p.library_versions);
    WriteAttribute(g, final_path_, "/", "seed", H5T_STD_U64LE, H5T_NATIVE_UINT64, &p.seed);
    WriteIntAttribute(g, final_path_, "/", "format_version", kH5FormatVersion);
  }

  std::unique_ptr<EpisodeSetWriter> BeginSet(const std::string& group,
                                             const EpisodeSetInfo& info) override {
    QuietHdf5();
    RequireOpen("BeginSet");
    const std::string name = NormalizeGroup(group);
    const auto n = static_cast<size_t>(std::max(info.num_agents, 0));
    const auto h = static_cast<size_t>(std::max(info.horizon, 0));
    if (info.num_agents < 1 || info.horizon < 1 || info.q.size() != n * h ||
        info.uses_cp.size() != n) {
      throw std::invalid_argument(fmt::format(
          "{}: episode set '{}': need N >= 1, H >= 1, q of N*H and uses_cp of N values; got "
          "N = {}, H = {}, {} q values, {} uses_cp values",
          final_path_, name, info.num_agents, info.horizon, info.q.size(), info.uses_cp.size()));
    }
    auto core = std::make_shared<SetCore>(file_.get(), final_path_, name, info, settings_);
    sets_.push_back(core);
    return std::make_unique<H5SetWriter>(std::move(core));
  }

  void WriteDoubles(const std::string& path, const std::vector<int64_t>& dims,
                    const std::vector<double>& values) override {
    WriteArray(path, dims, values.size(), H5T_IEEE_F64LE, H5T_NATIVE_DOUBLE, values.data());
  }
  void WriteInts(const std::string& path, const std::vector<int64_t>& dims,
                 const std::vector<int64_t>& values) override {
    WriteArray(path, dims, values.size(), H5T_STD_I64LE, H5T_NATIVE_INT64, values.data());
  }
  void WriteStrings(const std::string& path, const std::vector<std::string>& values) override {
    size_t width = 1;  // HDF5 rejects size 0
    for (const std::string& v : values) width = std::max(width, v.size());
    std::string packed(values.size() * width, '\0');
    for (size_t i = 0; i < values.size(); ++i) packed.replace(i * width, values[i].size(), values[i]);
    const std::string what = DatasetWhat(path);
    Handle type(CheckId(H5Tcopy(H5T_C_S1), final_path_, what, "H5Tcopy"), H5Tclose);
    CheckOk(H5Tset_size(type.get(), width), final_path_, what, "H5Tset_size");
    CheckOk(H5Tset_strpad(type.get(), H5T_STR_NULLPAD), final_path_, what, "H5Tset_strpad");
    CheckOk(H5Tset_cset(type.get(), H5T_CSET_UTF8), final_path_, what, "H5Tset_cset");
    WriteArray(path, {static_cast<int64_t>(values.size())}, values.size(), type.get(), type.get(),
               packed.data());
  }
  void SetStringAttr(const std::string& group, const std::string& name,
                     const std::string& value) override {
    Handle g = Group(group);
    WriteStringAttribute(g.get(), final_path_, group, name.c_str(), value);
  }
  void SetDoubleAttr(const std::string& group, const std::string& name, double value) override {
    Handle g = Group(group);
    WriteAttribute(g.get(), final_path_, group, name.c_str(), H5T_IEEE_F64LE, H5T_NATIVE_DOUBLE,
                   &value);
  }
  void SetIntAttr(const std::string& group, const std::string& name, int64_t value) override {
    Handle g = Group(group);
    WriteAttribute(g.get(), final_path_, group, name.c_str(), H5T_STD_I64LE, H5T_NATIVE_INT64,
                   &value);
  }
  void SetIntArrayAttr(const std::string& group, const std::string& name,
                       const std::vector<int64_t>& values) override {
    Handle g = Group(group);
    const std::string what = fmt::format("attribute '{}' of '{}'", name, group);
    const htri_t exists = H5Aexists(g.get(), name.c_str());
    CheckOk(exists < 0 ? -1 : 0, final_path_, what, "H5Aexists");
    if (exists > 0) CheckOk(H5Adelete(g.get(), name.c_str()), final_path_, what, "H5Adelete");
    const hsize_t n = values.size();
    Handle space(CheckId(n > 0 ? H5Screate_simple(1, &n, nullptr) : H5Screate(H5S_NULL),
                         final_path_, what, "H5Screate"),
                 H5Sclose);
    Handle attr(CheckId(H5Acreate2(g.get(), name.c_str(), H5T_STD_I64LE, space.get(),
                                   H5P_DEFAULT, H5P_DEFAULT),
                        final_path_, what, "H5Acreate2"),
                H5Aclose);
    if (n > 0)
      CheckOk(H5Awrite(attr.get(), H5T_NATIVE_INT64, values.data()), final_path_, what, "H5Awrite");
    CheckOk(attr.Close(), final_path_, what, "H5Aclose");
  }
  void CopyGroup(const std::string& src_file, const std::string& src_group,
                 const std::string& dst_group) override {
    const std::string full = NormalizeGroup(dst_group);
    const size_t slash = full.rfind('/');
    if (full == "/" || slash == std::string::npos)
      throw std::invalid_argument(fmt::format("{}: cannot copy onto '{}'", final_path_, full));
    Handle parent = Group(slash == 0 ? "/" : full.substr(0, slash));
    const std::string what = fmt::format("copy of '{}:{}' to '{}'", src_file, src_group, full);
    Handle src(CheckId(H5Fopen(src_file.c_str(), H5F_ACC_RDONLY, H5P_DEFAULT), final_path_, what,
                       "H5Fopen"),
               H5Fclose);
    CheckOk(H5Ocopy(src.get(), src_group.c_str(), parent.get(), full.substr(slash + 1).c_str(),
                    H5P_DEFAULT, H5P_DEFAULT),
            final_path_, what, "H5Ocopy");
  }

  void WithGroup(const std::string& path, const std::function<void(int64_t)>& write) override {
    Handle g = Group(path);
    write(static_cast<int64_t>(g.get()));
  }

  void Commit() override {
    QuietHdf5();
    RequireOpen("Commit");
    for (auto& set : sets_) {
      if (!set->finished()) set->Finish();
    }
    const std::string what = fmt::format("file '{}'", temp_path_);
    CheckOk(H5Fflush(file_.get(), H5F_SCOPE_GLOBAL), final_path_, what, "H5Fflush");
    CheckOk(file_.Close(), final_path_, what, "H5Fclose");
    const std::string failure = CommitAtomically(temp_path_, final_path_, &committed_);
    if (!failure.empty()) throw std::runtime_error(OutputError(final_path_, failure));
  }

  const std::string& temp_path() const override { return temp_path_; }

 private:
  Handle Group(const std::string& path) {
    QuietHdf5();
    RequireOpen("writing run content");
    const std::string name = NormalizeGroup(path);
    return OpenOrCreateGroup(file_.get(), final_path_, name, fmt::format("group '{}'", name));
  }

  void WriteArray(const std::string& path, const std::vector<int64_t>& dims, size_t count,
                  hid_t file_type, hid_t mem_type, const void* data) {
    const std::string full = NormalizeGroup(path);
    const size_t slash = full.rfind('/');
    const std::string parent = slash == 0 ? "/" : full.substr(0, slash);
    const std::string leaf = full.substr(slash + 1);
    std::vector<hsize_t> hdims;
    size_t expected = 1;
    for (int64_t d : dims) {
      if (d < 0) throw std::invalid_argument(fmt::format("{}: {}: negative dimension", final_path_, full));
      hdims.push_back(static_cast<hsize_t>(d));
      expected *= static_cast<size_t>(d);
    }
    if (leaf.empty() || expected != count) {
      throw std::invalid_argument(fmt::format("{}: dataset '{}': {} values do not fill {}",
                                              final_path_, full, count, DescribeShape(hdims)));
    }
    Handle g = Group(parent);
    WriteFixedDataset(g.get(), final_path_, full, leaf.c_str(), file_type, mem_type, hdims, data);
  }

  void RequireOpen(const char* op) const {
    if (committed_ || !file_.valid()) {
      throw std::logic_error(
          fmt::format("{}: {} called after Commit or a failed Commit", final_path_, op));
    }
  }

  std::string final_path_;
  std::string temp_path_;
  H5Settings settings_;
  Handle file_;
  std::vector<std::shared_ptr<SetCore>> sets_;
  bool committed_ = false;
};

// File access shared by the writer and the reader.
Handle MakeFapl(const std::string& path, const std::string& what, bool writer) {
  Handle fapl(CheckId(H5Pcreate(H5P_FILE_ACCESS), path, what, "H5Pcreate"), H5Pclose);
  // 1.8-format objects (v2 object headers) are readable by every HDF5 since 1.8 and by
  // h5py 3.x, allow attributes over 64 KiB (a long config) and carry no timestamps once
  // tracking is off; the 1.10 chunk indexes would add nothing a one-pass writer needs.
  CheckOk(H5Pset_libver_bounds(fapl.get(), H5F_LIBVER_V18, H5F_LIBVER_LATEST), path, what,
          "H5Pset_libver_bounds");
  // Closing the file must really close it before fsync and rename, even if a handle
  // leaked somewhere. Readers keep the default: HDF5 refuses to open one file twice with
  // different close degrees, and a tool may well have the file open already.
  if (writer) {
    CheckOk(H5Pset_fclose_degree(fapl.get(), H5F_CLOSE_STRONG), path, what,
            "H5Pset_fclose_degree");
  }
  return fapl;
}

// ---------------------------------------------------------------------------------------
// Reading

class H5EpisodeSetReader : public EpisodeSetReader {
 public:
  H5EpisodeSetReader(const std::string& path, const std::string& group)
      : file_name_(path), group_name_(NormalizeGroup(group)) {
    const std::string fwhat = "file";
    Handle fapl = MakeFapl(path, fwhat, false);
    file_ = Handle(H5Fopen(path.c_str(), H5F_ACC_RDONLY, fapl.get()), H5Fclose);
    if (!file_.valid()) {
      throw std::runtime_error(fmt::format("{}: cannot open: {}", path, TakeHdf5Error()));
    }
    const std::string gwhat = fmt::format("group '{}'", group_name_);
    const htri_t exists =
        group_name_ == "/" ? 1 : H5Lexists(file_.get(), group_name_.c_str(), H5P_DEFAULT);
    if (exists <= 0) {
      H5Eclear2(H5E_DEFAULT);
      throw std::runtime_error(fmt::format("{}: {}: not found", path, gwhat));
    }
    group_ = Handle(CheckId(H5Gopen2(file_.get(), group_name_.c_str(), H5P_DEFAULT), path,
                            gwhat, "H5Gopen2"),
                    H5Gclose);
    ReadDescription();
    OpenDatasets();
    ScanOffsets();
  }

  const EpisodeSetSummary& summary() const override { return summary_; }
  const EpisodeSetInfo& info() const override { return info_; }

  int EpisodeRows(int64_t e) override {
    QuietHdf5();
    int64_t range[2];
    ReadOffsets(e, range);
    return static_cast<int>(range[1] - range[0]);
  }

  EpisodeStatus Status(int64_t e) override {
    QuietHdf5();
    int64_t range[2];
    ReadOffsets(e, range);  // checks e
    int8_t status = 0;
    ReadBlock(episodes_[kStatus], static_cast<hsize_t>(e), 1, &status);
    return CheckedStatus(e, status);
  }

  void ReadEpisode(int64_t e, EpisodeRecord& out) override {
    QuietHdf5();
    int64_t range[2];
    ReadOffsets(e, range);
    const int rows = static_cast<int>(range[1] - range[0]);
    const int n = summary_.num_agents, h = summary_.horizon;
    if (out.num_agents != n || out.horizon != h || out.max_rows < rows ||
        out.state.size() < static_cast<size_t>(rows) * n * 4) {
      out.Allocate(n, h, std::max(rows, summary_.max_episode_rows));
    }
    out.Clear();
    out.num_rows = rows;
    const auto first = static_cast<hsize_t>(range[0]), count = static_cast<hsize_t>(rows);
    ReadBlock(steps_[kState], first, count, out.state.data());
    ReadBlock(steps_[kControl], first, count, out.control.data());
    ReadBlock(steps_[kPrediction], first, count, out.prediction.data());
    ReadBlock(steps_[kSolveStatusCol], first, count, out.solve_status.data());
    ReadBlock(steps_[kSolveIterations], first, count, out.solve_iterations.data());
    ReadBlock(steps_[kSlack], first, count, out.slack.data());
    for (size_t i = 0; i < count * static_cast<size_t>(n); ++i) {
      const int8_t s = out.solve_status[i];
      if (s < 0 || s >= kNumSolveStatus) {
        throw std::runtime_error(fmt::format(
            "{}: dataset '{}': row {} agent {} holds {}, which is not a solve_status label",
            file_name_, steps_[kSolveStatusCol].name, first + i / n, i % n, s));
      }
    }

    const auto ep = static_cast<hsize_t>(e);
    int8_t status = 0;
    ReadBlock(episodes_[kCollided], ep, 1, out.collided.data());
    ReadBlock(episodes_[kReachedGoal], ep, 1, out.reached_goal.data());
    ReadBlock(episodes_[kSuccess], ep, 1, &out.success);
    ReadBlock(episodes_[kNavTime], ep, 1, out.nav_time.data());
    ReadBlock(episodes_[kDeviation], ep, 1, out.deviation.data());
    ReadBlock(episodes_[kSolverFailures], ep, 1, out.solver_failures.data());
    ReadBlock(episodes_[kSolves], ep, 1, out.solves.data());
    ReadBlock(episodes_[kPredictorFailures], ep, 1, out.predictor_failures.data());
    ReadBlock(episodes_[kMinDistance], ep, 1, &out.min_distance);
    ReadBlock(episodes_[kStatus], ep, 1, &status);
    ReadBlock(episodes_[kEpisodeIndex], ep, 1, &out.episode_index);
    ReadBlock(episodes_[kStart], ep, 1, out.start.data());
    ReadBlock(episodes_[kGoal], ep, 1, out.goal.data());
    ReadBlock(episodes_[kScores], ep, 1, out.scores.data());
    out.status = CheckedStatus(e, status);
    out.solve_time_s = std::numeric_limits<double>::quiet_NaN();
    if (out.status != EpisodeStatus::kNonFiniteState) CheckFinite(e, first, out);
  }

 private:
  struct Dataset {
    std::string name;  // full path, for messages
    Handle id;
    Handle mem_type;
    std::vector<hsize_t> inner;
  };

  [[noreturn]] void Mismatch(const std::string& name, const std::string& expected,
                             const std::string& found) const {
    throw std::runtime_error(fmt::format("{}: dataset '{}': expected {}, found {}", file_name_,
                                         name, expected, found));
  }

  void ReadDescription() {
    const hid_t g = group_.get();
    summary_.format_version = ReadNumberAttribute<int>(g, file_name_, group_name_,
                                                       "format_version", H5T_INTEGER,
                                                       H5T_NATIVE_INT);
    if (summary_.format_version == 1) {
      throw std::runtime_error(fmt::format(
          "{}: attribute 'format_version' of '{}': expected {}, found 1 (a file from an older "
          "endocp, without the 'scores' and 'predictor_failures' datasets; simulate it again)",
          file_name_, group_name_, kH5FormatVersion));
    }
    if (summary_.format_version < 1 || summary_.format_version > kH5FormatVersion) {
      throw std::runtime_error(fmt::format(
          "{}: attribute 'format_version' of '{}': expected {}, found {}", file_name_,
          group_name_, kH5FormatVersion, summary_.format_version));
    }
    summary_.num_agents = ReadNumberAttribute<int>(g, file_name_, group_name_, "num_agents",
                                                   H5T_INTEGER, H5T_NATIVE_INT);
    summary_.horizon = ReadNumberAttribute<int>(g, file_name_, group_name_, "horizon",
                                                H5T_INTEGER, H5T_NATIVE_INT);
    // Bounded before anything is sized by them: a file of a few bytes must not be able
    // to ask for gigabytes.
    if (summary_.num_agents < 1 || summary_.num_agents > kMaxAgents) {
      throw std::runtime_error(fmt::format(
          "{}: attribute 'num_agents' of '{}': expected 1..{}, found {}", file_name_,
          group_name_, kMaxAgents, summary_.num_agents));
    }
    if (summary_.horizon < 1 || summary_.horizon > kMaxHorizon) {
      throw std::runtime_error(fmt::format("{}: attribute 'horizon' of '{}': expected 1..{}, found {}",
                                           file_name_, group_name_, kMaxHorizon, summary_.horizon));
    }
    info_.num_agents = summary_.num_agents;
    info_.horizon = summary_.horizon;
    info_.dt = ReadNumberAttribute<double>(g, file_name_, group_name_, "dt", H5T_FLOAT,
                                           H5T_NATIVE_DOUBLE);
    info_.description = ReadStringAttribute(g, file_name_, group_name_, "description");

    const auto n = static_cast<hsize_t>(summary_.num_agents);
    const auto h = static_cast<hsize_t>(summary_.horizon);
    Dataset q = OpenChecked("q", Kind::kFloat64, {n, h});
    Dataset uses_cp = OpenChecked("uses_cp", Kind::kInt8, {n});
    info_.q.resize(n * h);
    info_.uses_cp.resize(n);
    CheckOk(H5Dread(q.id.get(), q.mem_type.get(), H5S_ALL, H5S_ALL, H5P_DEFAULT, info_.q.data()),
            file_name_, DatasetWhat(q.name), "H5Dread");
    CheckOk(H5Dread(uses_cp.id.get(), uses_cp.mem_type.get(), H5S_ALL, H5S_ALL, H5P_DEFAULT,
                    info_.uses_cp.data()),
            file_name_, DatasetWhat(uses_cp.name), "H5Dread");
    for (size_t i = 0; i < info_.q.size(); ++i) {
      if (!(std::isfinite(info_.q[i]) && info_.q[i] >= 0)) {
        Mismatch(q.name, "finite radii >= 0",
                 fmt::format("q[{}][{}] = {}", i / h, i % h, info_.q[i]));
      }
    }
  }

  // Opens `name`, checks its dtype and shape (`any_first`: any extent along axis 0) and
  // returns it with a memory type for reading.
  Dataset OpenChecked(const char* name, Kind kind, std::vector<hsize_t> expected,
                      bool any_first = false) {
    Dataset d;
    d.name = JoinPath(group_name_, name);
    const std::string what = DatasetWhat(d.name);
    std::string expected_text = DescribeKind(kind) + " of shape " + DescribeShape(expected);
    if (any_first) {
      std::string rest;
      for (size_t i = 1; i < expected.size(); ++i) rest += fmt::format(", {}", expected[i]);
      expected_text = fmt::format("{} of shape (any{}{}", DescribeKind(kind), rest,
                                  expected.size() == 1 ? ",)" : ")");
    }
    const htri_t exists = H5Lexists(group_.get(), name, H5P_DEFAULT);
    if (exists <= 0) {
      H5Eclear2(H5E_DEFAULT);
      Mismatch(d.name, expected_text, "no such dataset");
    }
    Handle probe(CheckId(H5Dopen2(group_.get(), name, H5P_DEFAULT), file_name_, what, "H5Dopen2"),
                 H5Dclose);
    Handle type(CheckId(H5Dget_type(probe.get()), file_name_, what, "H5Dget_type"), H5Tclose);
    Handle space(CheckId(H5Dget_space(probe.get()), file_name_, what, "H5Dget_space"), H5Sclose);
    const int rank = H5Sget_simple_extent_ndims(space.get());
    std::vector<hsize_t> dims(static_cast<size_t>(std::max(rank, 0)));
    if (rank > 0) H5Sget_simple_extent_dims(space.get(), dims.data(), nullptr);
    const std::string found_text = DescribeType(type.get()) + " of shape " + DescribeShape(dims);
    bool shape_ok = dims.size() == expected.size();
    for (size_t i = 0; shape_ok && i < dims.size(); ++i) {
      shape_ok = dims[i] == expected[i] || (i == 0 && any_first);
    }
    if (!TypeMatches(type.get(), kind) || !shape_ok) Mismatch(d.name, expected_text, found_text);
    d.inner.assign(dims.begin() + (dims.empty() ? 0 : 1), dims.end());

    // Only storage inside this file: external storage reads raw data from any file the
    // dataset names (a FIFO would hang the reader), and a virtual dataset may map itself
    // (libhdf5 then recurses until the stack overflows).
    Handle dcpl(CheckId(H5Dget_create_plist(probe.get()), file_name_, what, "H5Dget_create_plist"),
                H5Pclose);
    const H5D_layout_t layout = H5Pget_layout(dcpl.get());
    if (layout != H5D_CHUNKED && layout != H5D_CONTIGUOUS && layout != H5D_COMPACT) {
      Mismatch(d.name, "chunked, contiguous or compact storage",
               layout == H5D_VIRTUAL ? "a virtual dataset" : "an unknown storage layout");
    }
    if (H5Pget_external_count(dcpl.get()) != 0) {
      Mismatch(d.name, "storage inside the file", "external storage in another file");
    }
    // Chunks are bounded: libhdf5 allocates a whole chunk to read any part of it.
    size_t chunk_bytes = 0;
    if (layout == H5D_CHUNKED && rank > 0) {
      std::vector<hsize_t> chunk(dims.size());
      if (H5Pget_chunk(dcpl.get(), rank, chunk.data()) != rank) {
        Mismatch(d.name, "a chunk shape of the dataset's rank", "an unreadable chunk shape");
      }
      double bytes = static_cast<double>(H5Tget_size(type.get()));
      for (hsize_t c : chunk) bytes *= static_cast<double>(c);
      if (bytes > static_cast<double>(kMaxChunkBytes)) {
        Mismatch(d.name, fmt::format("chunks of at most {} MiB", kMaxChunkBytes >> 20),
                 fmt::format("chunks of {:.0f} MiB", bytes / (1 << 20)));
      }
      chunk_bytes = static_cast<size_t>(bytes);
    }
    // Give datasets with large chunks a cache of two chunks, so reading episode by episode
    // decompresses each chunk once instead of once per episode.
    if (2 * chunk_bytes > kDefaultChunkCacheBytes) {
      // The cache belongs to the open dataset object, which a second H5Dopen2 shares, so
      // the probe must be closed for the new access list to take effect.
      dcpl.Close();
      CheckOk(probe.Close(), file_name_, what, "H5Dclose");
      Handle dapl(CheckId(H5Pcreate(H5P_DATASET_ACCESS), file_name_, what, "H5Pcreate"),
                  H5Pclose);
      CheckOk(H5Pset_chunk_cache(dapl.get(), H5D_CHUNK_CACHE_NSLOTS_DEFAULT, 2 * chunk_bytes + 1,
                                 H5D_CHUNK_CACHE_W0_DEFAULT),
              file_name_, what, "H5Pset_chunk_cache");
      d.id = Handle(CheckId(H5Dopen2(group_.get(), name, dapl.get()), file_name_, what,
                            "H5Dopen2"),
                    H5Dclose);
    } else {
      d.id = std::move(probe);
    }
    // Enums are read with the file's own type (validated above), so no conversion runs
    // and values outside the labels reach our range check instead of failing inside HDF5.
    d.mem_type = kind == Kind::kSolveStatus || kind == Kind::kEpisodeStatus
                     ? Handle(H5Tcopy(type.get()), H5Tclose)
                     : MemType(kind);
    if (!d.mem_type.valid()) ThrowHdf5(file_name_, what, "H5Tcopy");
    return d;
  }

  void OpenDatasets() {
    const int n = summary_.num_agents, h = summary_.horizon;
    offsets_ = OpenChecked(kOffsetSpec.name, kOffsetSpec.kind, {0}, true);
    hsize_t offsets_len = 0;
    {
      Handle space(H5Dget_space(offsets_.id.get()), H5Sclose);
      H5Sget_simple_extent_dims(space.get(), &offsets_len, nullptr);
    }
    if (offsets_len < 1) Mismatch(offsets_.name, "at least one offset (E + 1 values)", "none");
    const hsize_t num_episodes = offsets_len - 1;

    // The first per-step dataset fixes S; the others must agree with it.
    hsize_t num_rows = 0;
    for (const DatasetSpec& spec : kStepSpecs) {
      std::vector<hsize_t> expected = {num_rows};
      for (hsize_t d : InnerDims(spec, n, h)) expected.push_back(d);
      const bool first = steps_.empty();
      steps_.push_back(OpenChecked(spec.name, spec.kind, expected, first));
      if (first) {
        Handle space(H5Dget_space(steps_.back().id.get()), H5Sclose);
        std::vector<hsize_t> dims(expected.size());
        H5Sget_simple_extent_dims(space.get(), dims.data(), nullptr);
        num_rows = dims[0];
      }
    }
    for (const DatasetSpec& spec : kEpisodeSpecs) {
      std::vector<hsize_t> expected = {num_episodes};
      for (hsize_t d : InnerDims(spec, n, h)) expected.push_back(d);
      episodes_.push_back(OpenChecked(spec.name, spec.kind, expected));
    }
    summary_.num_episodes = static_cast<int64_t>(num_episodes);
    summary_.num_rows = static_cast<int64_t>(num_rows);
  }

  // Checks offset[0] = 0, strictly increasing (every episode has its initial row) and
  // offset[E] = S, reading a block at a time.
  void ScanOffsets() {
    const hsize_t total = static_cast<hsize_t>(summary_.num_episodes) + 1;
    const int64_t s = summary_.num_rows;
    std::vector<int64_t> block;
    int64_t previous = 0;
    int64_t longest = 0;
    for (hsize_t first = 0; first < total; first += kOffsetScanBlock) {
      const hsize_t count = std::min(kOffsetScanBlock, total - first);
      block.resize(count);
      ReadBlock(offsets_, first, count, block.data());
      for (hsize_t i = 0; i < count; ++i) {
        const hsize_t k = first + i;
        const int64_t v = block[i];
        if (k == 0 && v != 0) {
          Mismatch(offsets_.name, "offset[0] = 0", fmt::format("offset[0] = {}", v));
        }
        if (k > 0 && v <= previous) {
          Mismatch(offsets_.name, "strictly increasing offsets",
                   fmt::format("offset[{}] = {} after offset[{}] = {}", k, v, k - 1, previous));
        }
        if (v > s) {
          Mismatch(offsets_.name, fmt::format("offsets at most S = {} (rows of 'state')", s),
                   fmt::format("offset[{}] = {}", k, v));
        }
        if (k > 0) longest = std::max(longest, v - previous);
        previous = v;
      }
    }
    if (previous != s) {
      Mismatch(offsets_.name, fmt::format("offset[E = {}] = S = {}", total - 1, s),
               fmt::format("offset[{}] = {}", total - 1, previous));
    }
    if (longest > kMaxEpisodeSteps + 1) {
      Mismatch(offsets_.name,
               fmt::format("episodes of at most {} rows (the simulator's limit)",
                           kMaxEpisodeSteps + 1),
               fmt::format("an episode of {} rows", longest));
    }
    summary_.max_episode_rows = static_cast<int>(longest);
  }

  EpisodeStatus CheckedStatus(int64_t e, int8_t status) const {
    if (status < 0 || status >= kNumEpisodeStatus) {
      throw std::runtime_error(
          fmt::format("{}: dataset '{}': episode {} holds {}, which is not a status label",
                      file_name_, episodes_[kStatus].name, e, status));
    }
    return static_cast<EpisodeStatus>(status);
  }

  // The simulator writes non-finite numbers only where nothing was decided (the final
  // row's controls and predictions) and in episodes it stopped as non_finite_state. Any
  // other NaN or Inf would silently count as a zero error in the scores, or train the
  // predictor on NaN, so it is refused, naming the dataset, episode and row.
  void CheckFinite(int64_t e, hsize_t first, const EpisodeRecord& r) const {
    const int n = r.num_agents, h = r.horizon;
    auto check = [&](const Dataset& d, const double* data, int rows, int per_row) {
      for (int t = 0; t < rows; ++t) {
        for (int c = 0; c < per_row; ++c) {
          const double v = data[static_cast<size_t>(t) * per_row + c];
          if (std::isfinite(v)) continue;
          throw std::runtime_error(fmt::format(
              "{}: dataset '{}': expected finite values (non-finite ones only on an episode's "
              "final row, or in a non_finite_state episode), found {} at row {} (episode {}, "
              "step {}), element {}",
              file_name_, d.name, v, first + static_cast<hsize_t>(t), e, t, c));
        }
      }
    };
    check(steps_[kState], r.state.data(), r.num_rows, 4 * n);
    check(steps_[kControl], r.control.data(), r.num_rows - 1, 2 * n);
    check(steps_[kPrediction], r.prediction.data(), r.num_rows - 1, 2 * n * h);
  }

  void ReadOffsets(int64_t e, int64_t range[2]) {
    if (e < 0 || e >= summary_.num_episodes) {
      throw std::out_of_range(fmt::format("{}: episode set '{}': episode {} outside [0, {})",
                                          file_name_, group_name_, e, summary_.num_episodes));
    }
    ReadBlock(offsets_, static_cast<hsize_t>(e), 2, range);
    // Validated at Open, but a file changed underneath must not cause overruns.
    if (range[0] < 0 || range[1] <= range[0] || range[1] > summary_.num_rows ||
        range[1] - range[0] > summary_.max_episode_rows) {
      Mismatch(offsets_.name, "the offsets validated when the file was opened",
               fmt::format("offset[{}] = {}, offset[{}] = {}", e, range[0], e + 1, range[1]));
    }
  }

  // Reads rows [first, first + count) of `d` into `out` (contiguous, C order).
  void ReadBlock(const Dataset& d, hsize_t first, hsize_t count, void* out) {
    const std::string what = DatasetWhat(d.name);
    std::vector<hsize_t> start = {first}, counts = {count};
    for (hsize_t x : d.inner) {
      start.push_back(0);
      counts.push_back(x);
    }
    Handle file_space(CheckId(H5Dget_space(d.id.get()), file_name_, what, "H5Dget_space"),
                      H5Sclose);
    CheckOk(H5Sselect_hyperslab(file_space.get(), H5S_SELECT_SET, start.data(), nullptr,
                                counts.data(), nullptr),
            file_name_, what, "H5Sselect_hyperslab");
    Handle mem_space(CheckId(H5Screate_simple(static_cast<int>(counts.size()), counts.data(),
                                              nullptr),
                             file_name_, what, "H5Screate_simple"),
                     H5Sclose);
    CheckOk(H5Dread(d.id.get(), d.mem_type.get(), mem_space.get(), file_space.get(), H5P_DEFAULT,
                    out),
            file_name_, what, "H5Dread");
  }

  std::string file_name_;
  std::string group_name_;
  Handle file_;
  Handle group_;
  Dataset offsets_;
  std::vector<Dataset> steps_;
  std::vector<Dataset> episodes_;
  EpisodeSetSummary summary_;
  EpisodeSetInfo info_;
};

}  // namespace

std::unique_ptr<H5Output> H5Output::Create(const std::string& final_path,
                                           const H5Settings& settings) {
  QuietHdf5();
  if (settings.chunk_rows < 1 || settings.chunk_rows > kMaxChunkRows ||
      settings.deflate_level < 0 || settings.deflate_level > 9) {
    throw std::invalid_argument(fmt::format(
        "{}: H5Settings need chunk_rows 1..65536 and deflate_level 0..9, got {} and {}", final_path,
        settings.chunk_rows, settings.deflate_level));
  }
  if (final_path.empty()) throw std::runtime_error(OutputError(final_path, "empty path"));
  const std::string dir = ParentDirectory(final_path);

  // Checked up front so a bad path fails before any simulation runs, with a plain reason
  // rather than HDF5's error stack.
  struct stat st {};
  if (stat(dir.c_str(), &st) != 0) {
    throw std::runtime_error(OutputError(
        final_path, fmt::format("directory '{}' does not exist ({})", dir, std::strerror(errno))));
  }
  if (!S_ISDIR(st.st_mode)) {
    throw std::runtime_error(OutputError(final_path, fmt::format("'{}' is not a directory", dir)));
  }
  if (access(dir.c_str(), W_OK | X_OK) != 0) {
    throw std::runtime_error(OutputError(
        final_path, fmt::format("directory '{}' is not writable ({})", dir, std::strerror(errno))));
  }
  if (stat(final_path.c_str(), &st) == 0 && S_ISDIR(st.st_mode)) {
    throw std::runtime_error(OutputError(final_path, "it is a directory"));
  }

  const std::string temp_path = TemporaryPathFor(final_path);
  const std::string what = fmt::format("file '{}'", temp_path);
  Handle fcpl(CheckId(H5Pcreate(H5P_FILE_CREATE), final_path, what, "H5Pcreate"), H5Pclose);
  // The file creation list is also the root group's creation list.
  CheckOk(H5Pset_obj_track_times(fcpl.get(), 0), final_path, what, "H5Pset_obj_track_times");
  Handle fapl = MakeFapl(final_path, what, true);
  Handle file(H5Fcreate(temp_path.c_str(), H5F_ACC_TRUNC, fcpl.get(), fapl.get()), H5Fclose);
  if (!file.valid()) {
    throw std::runtime_error(OutputError(
        final_path, fmt::format("cannot create '{}': {}", temp_path, TakeHdf5Error())));
  }
  return std::make_unique<H5OutputImpl>(final_path, temp_path, settings, std::move(file));
}

std::string Hdf5Version() {
  unsigned major = 0, minor = 0, release = 0;
  H5get_libversion(&major, &minor, &release);
  return fmt::format("{}.{}.{}", major, minor, release);
}

RunProvenance ReadRunProvenance(const std::string& path) {
  QuietHdf5();
  Handle fapl = MakeFapl(path, "file", false);
  Handle file(H5Fopen(path.c_str(), H5F_ACC_RDONLY, fapl.get()), H5Fclose);
  if (!file.valid()) {
    throw std::runtime_error(fmt::format("{}: cannot open: {}", path, TakeHdf5Error()));
  }
  Handle root(CheckId(H5Gopen2(file.get(), "/", H5P_DEFAULT), path, "group '/'", "H5Gopen2"),
              H5Gclose);
  RunProvenance p;
  p.version = ReadStringAttribute(root.get(), path, "/", "version");
  p.git_commit = ReadStringAttribute(root.get(), path, "/", "git_commit");
  p.config_text = ReadStringAttribute(root.get(), path, "/", "config");
  p.library_versions = ReadStringAttribute(root.get(), path, "/", "library_versions");
  p.seed = ReadNumberAttribute<uint64_t>(root.get(), path, "/", "seed", H5T_INTEGER,
                                         H5T_NATIVE_UINT64);
  return p;
}

std::unique_ptr<EpisodeSetReader> EpisodeSetReader::Open(const std::string& path,
                                                         const std::string& group) {
  QuietHdf5();
  return std::make_unique<H5EpisodeSetReader>(path, group);
}

}  // namespace endocp
