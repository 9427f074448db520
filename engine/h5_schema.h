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

// Dimension names (each a dimension-scale dataset of the set's group, docs/file_format.md
// "Self-description"): the row axis S, the episode axis E, the E + 1 boundaries of
// episode_offset, the agents N, the steps k = 1..H and the component axes.
inline constexpr char kRowDim[] = "row";
inline constexpr char kEpisodeDim[] = "episode";
inline constexpr char kBoundaryDim[] = "episode_boundary";
inline constexpr char kAgentDim[] = "agent";
inline constexpr char kStepDim[] = "step";
inline constexpr char kStateDim[] = "state_component";
inline constexpr char kControlDim[] = "control_component";
inline constexpr char kPositionDim[] = "position_component";

struct DatasetSpec {
  const char* name;
  Kind kind;
  int inner_rank;  // dimensions after the first (row or episode) axis
  int inner[3];
  // UDUNITS string, "1" for a count or a dimensionless value; one per component, joined
  // by ", ", where the components of the last axis differ (DescribeDataset).
  const char* units;
  const char* long_name;  // one line for people
  const char* dims[4];    // dimension names, first axis included
};

enum StepColumn { kState, kControl, kPrediction, kSolveStatusCol, kSolveIterations, kSlack,
                  kNumStepColumns };
inline constexpr DatasetSpec kStepSpecs[] = {
    {"state", Kind::kFloat64, 2, {kDimN, 4}, "m, m, rad, m/s",
     "state (x [m], y [m], heading theta [rad], speed v [m/s]) of agent i at time t",
     {kRowDim, kAgentDim, kStateDim}},
    {"control", Kind::kFloat64, 2, {kDimN, 2}, "rad, m/s2",
     "control (steering angle [rad], acceleration [m/s2]) of agent i applied from t to t + dt; "
     "NaN on an episode's last row",
     {kRowDim, kAgentDim, kControlDim}},
    {"prediction", Kind::kFloat64, 3, {kDimN, kDimH, 2}, "m",
     "predicted position of agent j at time t + k dt, made at time t; NaN on an episode's "
     "last row",
     {kRowDim, kAgentDim, kStepDim, kPositionDim}},
    {"solve_status", Kind::kSolveStatus, 1, {kDimN}, "1",
     "result of agent i's MPC solve at time t", {kRowDim, kAgentDim}},
    {"solve_iterations", Kind::kInt16, 1, {kDimN}, "1",
     "solver iterations of agent i's MPC solve at time t", {kRowDim, kAgentDim}},
    {"slack", Kind::kFloat64, 1, {kDimN}, "m",
     "largest safety-margin shortfall of agent i's applied plan", {kRowDim, kAgentDim}},
};
static_assert(std::size(kStepSpecs) == kNumStepColumns, "one spec per step column");

enum EpisodeColumn { kCollided, kReachedGoal, kSuccess, kNavTime, kDeviation, kSolverFailures,
                     kSolves, kPredictorFailures, kMinDistance, kStatus, kEpisodeIndex, kStart,
                     kGoal, kScores, kNumEpisodeColumns };
inline constexpr DatasetSpec kEpisodeSpecs[] = {
    {"collided", Kind::kInt8, 1, {kDimN}, "1", "agent i took part in a collision (0/1)",
     {kEpisodeDim, kAgentDim}},
    {"reached_goal", Kind::kInt8, 1, {kDimN}, "1", "agent i entered its goal region (0/1)",
     {kEpisodeDim, kAgentDim}},
    {"success", Kind::kInt8, 0, {}, "1",
     "the ego agent reached its goal and nothing collided (0/1)", {kEpisodeDim}},
    {"nav_time", Kind::kFloat64, 1, {kDimN}, "s",
     "first time agent i was inside its goal region; NaN if never", {kEpisodeDim, kAgentDim}},
    {"deviation", Kind::kFloat64, 1, {kDimN}, "m",
     "mean distance of agent i from its start-goal segment", {kEpisodeDim, kAgentDim}},
    {"solver_failures", Kind::kInt32, 1, {kDimN}, "1",
     "solves of agent i that failed and used the fallback plan", {kEpisodeDim, kAgentDim}},
    {"solves", Kind::kInt32, 1, {kDimN}, "1", "MPC solves agent i attempted",
     {kEpisodeDim, kAgentDim}},
    {"predictor_failures", Kind::kInt32, 1, {kDimN}, "1",
     "steps at which the prediction of agent j was not finite and was replaced",
     {kEpisodeDim, kAgentDim}},
    {"min_distance", Kind::kFloat64, 0, {}, "m",
     "smallest centre-to-centre distance between two agents", {kEpisodeDim}},
    {"status", Kind::kEpisodeStatus, 0, {}, "1", "why the episode ended", {kEpisodeDim}},
    {"episode_index", Kind::kInt64, 0, {}, "1", "the episode's index in its run",
     {kEpisodeDim}},
    {"start", Kind::kFloat64, 2, {kDimN, 2}, "m", "start position of agent i",
     {kEpisodeDim, kAgentDim, kPositionDim}},
    {"goal", Kind::kFloat64, 2, {kDimN, 2}, "m", "goal position of agent i",
     {kEpisodeDim, kAgentDim, kPositionDim}},
    {"scores", Kind::kFloat64, 2, {kDimN, kDimH}, "m",
     "nonconformity score U_jk: largest prediction error of agent j at step k",
     {kEpisodeDim, kAgentDim, kStepDim}},
};
static_assert(std::size(kEpisodeSpecs) == kNumEpisodeColumns, "one spec per episode column");

// The per-episode columns of a set whose radii came from ACI (EpisodeSetInfo::aci), written
// after row_size; other sets have none, so their files do not change.
enum AciColumn { kAciMissed, kAciMeanRadius, kAciObservedErrors, kAciMissedErrors,
                 kNumAciColumns };
inline constexpr DatasetSpec kAciSpecs[] = {
    {"aci_missed", Kind::kInt8, 2, {kDimN, kDimH}, "1",
     "some k-step error of agent j exceeded the ACI radius in use + 1 nm (0/1)",
     {kEpisodeDim, kAgentDim, kStepDim}},
    {"aci_mean_radius", Kind::kFloat64, 2, {kDimN, kDimH}, "m",
     "ACI radius around agent j at step k, averaged over the episode's decisions",
     {kEpisodeDim, kAgentDim, kStepDim}},
    {"aci_observed_errors", Kind::kInt32, 2, {kDimN, kDimH}, "1",
     "decisions whose k-step error of agent j came to be observed",
     {kEpisodeDim, kAgentDim, kStepDim}},
    {"aci_missed_errors", Kind::kInt32, 2, {kDimN, kDimH}, "1",
     "of those, errors above the ACI radius in use + 1 nm",
     {kEpisodeDim, kAgentDim, kStepDim}},
};
static_assert(std::size(kAciSpecs) == kNumAciColumns, "one spec per ACI column");

// Whether the set in `group` (named `group_name` in messages) holds the ACI columns: every
// one of kAciSpecs, or none (EpisodeSetInfo::aci). Throws std::runtime_error if HDF5 fails.
inline bool HasAciColumns(hid_t group, const std::string& file, const std::string& group_name) {
  const htri_t aci = H5Lexists(group, kAciSpecs[0].name, H5P_DEFAULT);
  CheckOk(aci < 0 ? -1 : 0, file, fmt::format("group '{}'", group_name), "H5Lexists");
  return aci > 0;
}

inline constexpr DatasetSpec kOffsetSpec = {
    "episode_offset", Kind::kInt64, 0, {}, "1",
    "first row of each episode, and the total row count S last", {kBoundaryDim}};

// The set description's datasets (written once; not columns).
inline constexpr DatasetSpec kQSpec = {
    "q", Kind::kFloat64, 0, {}, "m", "CP tightening radius for predicted agent j at step k",
    {kAgentDim, kStepDim}};
inline constexpr DatasetSpec kUsesCpSpec = {
    "uses_cp", Kind::kInt8, 0, {}, "1", "agent i plans with the radii q (1) or with q = 0 (0)",
    {kAgentDim}};

// The CF count variable: rows of each episode, episode_offset[e + 1] - episode_offset[e].
inline constexpr DatasetSpec kRowSizeSpec = {
    "row_size", Kind::kInt64, 0, {}, "1", "rows of each episode", {kEpisodeDim}};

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
// A fixed-length, NUL-padded string attribute, tagged as StringCset says.
void WriteStringAttribute(hid_t obj, const std::string& file, const std::string& obj_name,
                          const char* name, const std::string& value);
void WriteIntAttribute(hid_t obj, const std::string& file, const std::string& obj_name,
                       const char* name, int32_t value);

// Whether `s` is valid UTF-8 (no overlong forms, no surrogates, nothing above U+10FFFF).
bool IsUtf8(const std::string& s);
// The character set a string of these bytes is tagged with: UTF-8 only if it is valid
// UTF-8, otherwise ASCII, which HDF5 and h5py take as raw bytes (the bytes stay exact).
H5T_cset_t StringCset(const std::string& s);

// `units` and `long_name` string attributes of dataset `dset` (named `full_name`); units
// of several components ("m, m, rad, m/s") also as the string array `component_units`.
void DescribeDataset(hid_t dset, const std::string& file, const std::string& full_name,
                     const char* units, const char* long_name);

// Makes dataset `dset` the dimension scale named `dim` (H5DSset_scale). A scale without
// data of its own gets netCDF's "not a variable" name instead, and h5netcdf then shows it
// as a dimension only; the dimension name is the dataset's name either way.
void MakeScale(hid_t dset, const std::string& file, const std::string& full_name,
               const char* dim, bool has_data);
// Attaches `scales[i]` to axis i of `dset` (H5DSattach_scale), in axis order.
void AttachScales(hid_t dset, const std::string& file, const std::string& full_name,
                  const std::vector<hid_t>& scales);

// A fixed-length, NUL-padded string type as wide as the longest value (at least 1, its
// `*width`), tagged UTF-8 only if every value is valid UTF-8; and the values packed for it.
Handle FixedStringType(const std::vector<std::string>& values, const std::string& file,
                       const std::string& what, size_t* width);
std::string PackStrings(const std::vector<std::string>& values, size_t width);

// A fixed-length string dataset (values.size()) written once, tagged as FixedStringType
// says, and marked as MarkEncoding says.

void WriteStringDataset(hid_t group, const std::string& file, const std::string& full_name,
                        const char* name, const std::vector<std::string>& values,
                        bool checksum);
// Gives the string dataset `name` of `group` the attribute `_Encoding` = "utf-8" if its
// type is tagged UTF-8, so that xarray decodes its values to str (netCDF's convention).
void MarkEncoding(hid_t group, const std::string& file, const std::string& full_name,
                  const char* name, hid_t string_type);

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

// A fixed-size dataset written once (the set description, run-file arrays): compact when
// small, else one deflated chunk, with the Fletcher-32 filter when `checksum`
// (h5::SetWrittenOnceLayout).
void WriteFixedDataset(hid_t group, const std::string& file, const std::string& full_name,
                       const char* name, hid_t file_type, hid_t mem_type,
                       const std::vector<hsize_t>& dims, const void* data, bool checksum);

// Opens group `group_name` ("/" or "/a/b"), creating missing levels. Each level is created
// here rather than through H5Pset_create_intermediate_group, so that every group gets this
// gcpl (no timestamps).
Handle OpenOrCreateGroup(hid_t file_id, const std::string& file, const std::string& group_name,
                         const std::string& what);

}  // namespace endocp::h5_detail
