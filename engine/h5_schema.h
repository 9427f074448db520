// Internal: the episode-set file schema — HDF5 types, the dataset table, attributes, objects.
// Shared by the writer (episode_set_writer.cpp, h5_output.cpp) and the reader
// (episode_set_reader.cpp), so the two cannot drift apart. Layout: docs/file_format.md.
// Include it only from the engine .cpp files that call HDF5: it pulls in <hdf5.h>.
#pragma once

#include <hdf5.h>

#include <cstddef>
#include <cstdint>
#include <iterator>
#include <string>
#include <vector>

#include <fmt/format.h>

#include "engine/h5_util.h"

namespace endocp::h5_detail {

// The largest chunk a reader accepts, and the writer's largest chunk_rows: 65536 rows of
// N = 8, H = 30 predictions are 240 MiB.
inline constexpr size_t kMaxChunkBytes = size_t{256} << 20;
inline constexpr int kMaxChunkRows = 65536;

// ---------------------------------------------------------------------------------------
// Types

enum class Kind { kFloat64, kInt8, kInt16, kInt32, kInt64, kSolveStatus, kEpisodeStatus };

// File types are fixed little-endian so files do not depend on the writing machine.
Handle FileType(Kind kind);
Handle MemType(Kind kind);
size_t ElementSize(Kind kind);
// "float64", "enum int8 {converged=0, …}": what a dataset of `kind` should hold.
std::string DescribeKind(Kind kind);
// The same words for a type found in a file.
std::string DescribeType(hid_t type);
// Whether a file's type holds `kind` (for enums: the same labels and values).
bool TypeMatches(hid_t type, Kind kind);

// ---------------------------------------------------------------------------------------
// Dataset table

inline constexpr int kDimN = -1;  // number of agents
inline constexpr int kDimH = -2;  // horizon

struct DatasetSpec {
  const char* name;
  Kind kind;
  int inner_rank;  // dimensions after the first (row or episode) axis
  int inner[3];
};

enum StepColumn { kState, kControl, kPrediction, kSolveStatusCol, kSolveIterations, kSlack,
                  kNumStepColumns };
inline constexpr DatasetSpec kStepSpecs[] = {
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
inline constexpr DatasetSpec kEpisodeSpecs[] = {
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

inline constexpr DatasetSpec kOffsetSpec = {"episode_offset", Kind::kInt64, 0, {}};

// Root attributes of a shard (RunProvenance::is_shard): int64 [A, B] and int64 E.
inline constexpr char kShardRangeAttr[] = "episode_range";
inline constexpr char kShardRunEpisodesAttr[] = "run_episodes";

// The dimensions after the first axis, with N = n and H = h.
std::vector<hsize_t> InnerDims(const DatasetSpec& spec, int n, int h);
// "(2, 30)", "(4,)".
std::string DescribeShape(const std::vector<hsize_t>& dims);

// ---------------------------------------------------------------------------------------
// Attributes

// Writes the scalar attribute `name` of `obj` (named `obj_name` in messages), replacing it.
void WriteAttribute(hid_t obj, const std::string& file, const std::string& obj_name,
                    const char* name, hid_t file_type, hid_t mem_type, const void* value);
// A fixed-length, NUL-padded UTF-8 string attribute.
void WriteStringAttribute(hid_t obj, const std::string& file, const std::string& obj_name,
                          const char* name, const std::string& value);
void WriteIntAttribute(hid_t obj, const std::string& file, const std::string& obj_name,
                       const char* name, int32_t value);

// Opens attribute `name`; if it is missing, throws saying `expected` was expected.
Handle OpenAttribute(hid_t obj, const std::string& file, const std::string& obj_name,
                     const char* name, const char* expected);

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
                                const char* name);

// ---------------------------------------------------------------------------------------
// Objects

// File access shared by the writer and the reader.
Handle MakeFapl(const std::string& path, const std::string& what, bool writer);
// Dataset creation without timestamps.
Handle MakeDcpl(const std::string& file, const std::string& what);

// A fixed-size dataset written once (the set description, run-file arrays); `checksum`
// stores it as one chunk with the Fletcher-32 filter (h5::SetWholeDatasetChecksum).
void WriteFixedDataset(hid_t group, const std::string& file, const std::string& full_name,
                       const char* name, hid_t file_type, hid_t mem_type,
                       const std::vector<hsize_t>& dims, const void* data, bool checksum);

// Opens group `group_name` ("/" or "/a/b"), creating missing levels. Each level is created
// here rather than through H5Pset_create_intermediate_group, so that every group gets this
// gcpl (no timestamps).
Handle OpenOrCreateGroup(hid_t file_id, const std::string& file, const std::string& group_name,
                         const std::string& what);

}  // namespace endocp::h5_detail
