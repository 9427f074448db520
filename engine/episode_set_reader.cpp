// The episode-set reader: Open's validation of a set, its episodes by hyperslab, the provenance.
#include "engine/episode_set_reader.h"

#include <hdf5.h>

#include <algorithm>
#include <cmath>
#include <cstdint>
#include <limits>
#include <memory>
#include <stdexcept>
#include <string>
#include <utility>
#include <vector>

#include <fmt/format.h>

#include "common/atomic_file.h"
#include "common/hdf5_storage_check.h"
#include "engine/episode_record.h"
#include "engine/h5_metadata.h"
#include "engine/h5_schema.h"
#include "engine/h5_util.h"
#include "predictors/lstm_model.h"
#include "solvers/mpc_solver.h"

namespace endocp::h5_detail {
namespace {

// The episode sets below `loc` (named `prefix`): the groups that hold a 'state' link, in
// name order, at most `depth` levels down and at most kMaxListed of them. A link list that
// cannot be read ends the search there, quietly: this only names what a user may give.
constexpr size_t kMaxListed = 64;
void FindSets(hid_t loc, const std::string& prefix, int depth, std::vector<std::string>* out) {
  std::vector<std::string> children;
  H5Literate(
      loc, H5_INDEX_NAME, H5_ITER_INC, nullptr,
      [](hid_t, const char* name, const H5L_info_t* info, void* data) -> herr_t {
        auto* names = static_cast<std::vector<std::string>*>(data);
        if (info->type == H5L_TYPE_HARD) names->push_back(name);
        return names->size() < kMaxListed ? 0 : 1;
      },
      &children);
  H5Eclear2(H5E_DEFAULT);
  for (const std::string& child : children) {
    if (out->size() >= kMaxListed) return;
    Handle g(H5Gopen2(loc, child.c_str(), H5P_DEFAULT), H5Gclose);
    if (!g.valid()) {
      H5Eclear2(H5E_DEFAULT);
      continue;
    }
    const std::string name = (prefix == "/" ? "" : prefix) + "/" + child;
    if (H5Lexists(g.get(), "state", H5P_DEFAULT) > 0) {
      out->push_back(name);
    } else if (depth > 1) {
      FindSets(g.get(), name, depth - 1, out);
    }
    H5Eclear2(H5E_DEFAULT);
  }
}

// "; its episode sets are groups: give one with --group, e.g. --group /sets/icp/iter_1/cal
// (it holds 12: …)" when the file has sets below the root, else "".
std::string SetsHint(hid_t file) {
  std::vector<std::string> sets;
  FindSets(file, "/", 4, &sets);
  if (sets.empty()) return "";
  // The example: a calibration set if there is one, as calibrate is the usual reader.
  std::string example = sets.front();
  for (const std::string& s : sets)
    if (s.size() > 4 && s.compare(s.size() - 4, 4, "/cal") == 0) {
      example = s;
      break;
    }
  std::string list;
  for (size_t i = 0; i < sets.size() && i < 6; ++i) list += (i ? ", " : "") + sets[i];
  if (sets.size() > 6) list += ", …";
  return fmt::format("; its episode sets are groups: give one with --group (Python: group=), "
                     "e.g. --group {} (it holds {}{}: {})",
                     example, sets.size() >= kMaxListed ? "at least " : "", sets.size(),
                     list);
}

// The root's `format` attribute, or "" if it has none (or none that reads as a string).
std::string RootFormat(hid_t root, const std::string& file) {
  if (H5Aexists(root, "format") <= 0) {
    H5Eclear2(H5E_DEFAULT);
    return "";
  }
  try {
    return ReadStringAttribute(root, file, "/", "format");
  } catch (const std::exception&) {
    H5Eclear2(H5E_DEFAULT);
    return "";
  }
}

// Offsets are validated in blocks of this many values so Open's memory does not grow with E.
constexpr hsize_t kOffsetScanBlock = 4096;
// HDF5's default per-dataset chunk cache; a reader dataset whose chunks are larger gets a
// cache of two chunks, so an episode straddling a chunk boundary decompresses each once.
constexpr size_t kDefaultChunkCacheBytes = size_t{1} << 20;

class H5EpisodeSetReader : public EpisodeSetReader {
 public:
  H5EpisodeSetReader(const std::string& path, const std::string& group)
      : file_name_(path), group_name_(NormalizeGroup(group)) {
    RequireInputFile(path);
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
      throw std::runtime_error(fmt::format("{}: {}: not found{}", path, gwhat, SetsHint(file_.get())));
    }
    group_ = Handle(CheckId(H5Gopen2(file_.get(), group_name_.c_str(), H5P_DEFAULT), path,
                            gwhat, "H5Gopen2"),
                    H5Gclose);
    if (group_name_ == "/") RefuseOtherKinds();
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
    if (info_.aci) {
      ReadBlock(aci_[kAciMissed], ep, 1, out.missed.data());
      ReadBlock(aci_[kAciMeanRadius], ep, 1, out.mean_radius.data());
      ReadBlock(aci_[kAciObservedErrors], ep, 1, out.observed_errors.data());
      ReadBlock(aci_[kAciMissedErrors], ep, 1, out.missed_errors.data());
    }
    out.status = CheckedStatus(e, status);
    out.solve_time_s = std::numeric_limits<double>::quiet_NaN();
    if (out.status != EpisodeStatus::kNonFiniteState) CheckFinite(e, first, out);
    CheckScores(e, out);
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

  // A model or run file given where an episode set is read: say what the file is and,
  // for a run file, which groups hold its sets, rather than which attribute is missing.
  void RefuseOtherKinds() {
    const std::string format = RootFormat(group_.get(), file_name_);
    if (format == kLstmModelFormat) {
      throw SetInputError(fmt::format(
          "{}: a model file (endocp train wrote it), not an episode set: give a file that "
          "endocp simulate, merge or reproduce wrote (a model goes to --model)",
          file_name_));
    }
    if (format == kRunFileFormat || H5Lexists(group_.get(), "state", H5P_DEFAULT) == 0) {
      H5Eclear2(H5E_DEFAULT);
      const std::string hint = SetsHint(file_.get());
      if (!hint.empty()) {
        throw SetInputError(fmt::format(
            "{}: group '/' holds no episode set{}", file_name_, hint));
      }
    }
    H5Eclear2(H5E_DEFAULT);
  }

  void ReadDescription() {
    const hid_t g = group_.get();
    summary_.format_version = ReadNumberAttribute<int>(g, file_name_, group_name_,
                                                       "format_version", H5T_INTEGER,
                                                       H5T_NATIVE_INT);
    if (summary_.format_version == 1 || summary_.format_version == 2) {
      throw std::runtime_error(fmt::format(
          "{}: attribute 'format_version' of '{}': expected {}, found {} (a file from an older "
          "endocp, {}; simulate it again)",
          file_name_, group_name_, kH5FormatVersion, summary_.format_version,
          summary_.format_version == 1
              ? "without the 'scores' and 'predictor_failures' datasets"
              : "without the self-description: units, dimension scales and 'row_size'"));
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
    // The index is checked before any read: a damaged one reads as zeros, or crashes
    // libhdf5's Fletcher-32 filter (common/hdf5_storage_check.h).
    h5::RequireSoundStorage(probe.get(), file_name_, what);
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
    // A set of ACI radii has every ACI column, the others none (EpisodeSetInfo::aci).
    info_.aci = HasAciColumns(group_.get(), file_name_, group_name_);
    if (info_.aci) {
      for (const DatasetSpec& spec : kAciSpecs) {
        std::vector<hsize_t> expected = {num_episodes};
        for (hsize_t d : InnerDims(spec, n, h)) expected.push_back(d);
        aci_.push_back(OpenChecked(spec.name, spec.kind, expected));
      }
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

  // Stored scores are errors: never NaN, never negative, and finite but in an episode the
  // simulator stopped as non_finite_state (a state that became infinite). Anything else
  // (written with a valid checksum, or edited) is refused rather than handed to a user.
  void CheckScores(int64_t e, const EpisodeRecord& r) const {
    const bool non_finite = r.status == EpisodeStatus::kNonFiniteState;
    const int h = r.horizon;
    for (size_t i = 0; i < r.scores.size(); ++i) {
      const double u = r.scores[i];
      if (u >= 0 && (std::isfinite(u) || non_finite)) continue;
      throw std::runtime_error(fmt::format(
          "{}: dataset '{}': episode {} holds U[{}][{}] = {}, where a score is a distance: "
          "finite and >= 0 (the file was edited or damaged)",
          file_name_, episodes_[kScores].name, e, i / h, i % h + 1, u));
    }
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
  std::vector<Dataset> aci_;  // kAciSpecs' columns when info_.aci, else empty
  EpisodeSetSummary summary_;
  EpisodeSetInfo info_;
};

// The shard attributes of the root: [A, B] and E with 0 <= A < B <= E.
void ReadShardRange(hid_t root, const std::string& path, RunProvenance& p) {
  const std::string what = fmt::format("attribute '{}' of '/'", kShardRangeAttr);
  Handle attr = OpenAttribute(root, path, "/", kShardRangeAttr, "two integers [A, B]");
  Handle type(CheckId(H5Aget_type(attr.get()), path, what, "H5Aget_type"), H5Tclose);
  Handle space(CheckId(H5Aget_space(attr.get()), path, what, "H5Aget_space"), H5Sclose);
  if (H5Tget_class(type.get()) != H5T_INTEGER || H5Sget_simple_extent_ndims(space.get()) != 1 ||
      H5Sget_simple_extent_npoints(space.get()) != 2) {
    throw std::runtime_error(fmt::format("{}: {}: expected two integers [A, B], found {} with {} "
                                         "values", path, what, DescribeType(type.get()),
                                         H5Sget_simple_extent_npoints(space.get())));
  }
  int64_t range[2] = {0, 0};
  CheckOk(H5Aread(attr.get(), H5T_NATIVE_INT64, range), path, what, "H5Aread");
  p.shard_begin = range[0];
  p.shard_end = range[1];
  p.shard_run_episodes = ReadNumberAttribute<int64_t>(root, path, "/", kShardRunEpisodesAttr,
                                                      H5T_INTEGER, H5T_NATIVE_INT64);
  if (!(p.shard_begin >= 0 && p.shard_begin < p.shard_end &&
        p.shard_end <= p.shard_run_episodes)) {
    throw std::runtime_error(fmt::format(
        "{}: {}: expected 0 <= A < B <= {} = E, found [{}, {}]", path, what,
        kShardRunEpisodesAttr, p.shard_begin, p.shard_end));
  }
}

RunProvenance ReadProvenance(const std::string& path) {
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
  // The build attributes came after format_version 2's first files; absent reads as "".
  const auto optional = [&](const char* name) {
    return H5Aexists(root.get(), name) > 0 ? ReadStringAttribute(root.get(), path, "/", name)
                                           : std::string();
  };
  p.compiler = optional("compiler");
  p.compile_flags = optional("compile_flags");
  p.isa = optional("isa");
  const htri_t shard = H5Aexists(root.get(), kShardRangeAttr);
  CheckOk(shard < 0 ? -1 : 0, path, "group '/'", "H5Aexists");
  if (shard > 0) ReadShardRange(root.get(), path, p);
  return p;
}

}  // namespace
}  // namespace endocp::h5_detail

namespace endocp {

RunProvenance ReadRunProvenance(const std::string& path) {
  return h5_detail::ReadProvenance(path);
}

std::unique_ptr<EpisodeSetReader> EpisodeSetReader::Open(const std::string& path,
                                                         const std::string& group) {
  h5_detail::QuietHdf5();
  return std::make_unique<h5_detail::H5EpisodeSetReader>(path, group);
}

}  // namespace endocp
