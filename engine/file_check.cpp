// VerifyFile: one pass over every dataset (the checksums), then the readers' own checks.
#include "engine/file_check.h"

#include <hdf5.h>
#include <sys/stat.h>

#include <algorithm>
#include <cerrno>
#include <cstring>
#include <exception>
#include <memory>
#include <string>
#include <utility>
#include <vector>

#include <fmt/format.h>
#include <fmt/ranges.h>

#include "common/atomic_file.h"
#include "engine/episode_record.h"
#include "engine/episode_set_reader.h"
#include "engine/h5_schema.h"
#include "engine/h5_util.h"
#include "engine/protocol.h"
#include "engine/training_data.h"
#include "predictors/lstm_model.h"

namespace endocp {
namespace {

using h5_detail::Handle;

// Data is read in blocks of whole rows of at most this size (one row if a row is larger).
constexpr size_t kBlockBytes = size_t{64} << 20;
constexpr size_t kMaxRowBytes = size_t{1} << 30;

// What the walk found: the objects the kinds are told apart by.
struct Layout {
  std::string root_format;              // the root's `format` attribute, "" if none
  bool provenance = false;              // the root has the run provenance (`version`)
  std::vector<std::string> set_groups;  // groups holding an episode set (an episode_offset)
  std::vector<std::string> model_groups;  // groups (or "/") holding an LSTM model
};

// A kind of file: how to recognise it from its layout and whether it must carry the run
// provenance. New kinds (the shards of a distributed run) are one more row.
struct KindRule {
  const char* name;
  bool (*matches)(const Layout&);
  bool needs_provenance;
};

bool Only(const std::vector<std::string>& v, const char* name) {
  return v.size() == 1 && v[0] == name;
}

constexpr KindRule kKinds[] = {
    {"run file", [](const Layout& l) { return l.root_format == kRunFileFormat; }, true},
    {"model file", [](const Layout& l) { return l.root_format == kLstmModelFormat; }, false},
    {"train checkpoint",
     [](const Layout& l) { return l.root_format == kTrainCheckpointFormat; }, false},
    {"simulate file",
     [](const Layout& l) { return l.provenance && Only(l.set_groups, "/"); }, true},
    {"checkpoint unit",
     [](const Layout& l) { return !l.provenance && Only(l.set_groups, "/"); }, false},
    {"reproduce unit",
     [](const Layout& l) {
       return !l.provenance && l.root_format.empty() &&
              ((Only(l.set_groups, "/set") && l.model_groups.empty()) ||
               (Only(l.model_groups, "/model") && l.set_groups.empty()));
     },
     false},
};

std::string Parent(const std::string& path) {
  const size_t slash = path.rfind('/');
  return slash == 0 ? "/" : path.substr(0, slash);
}

// The absolute names of every object below the root (links, so each once); false if the
// group structure could not be walked to the end.
bool ObjectNames(hid_t file, std::vector<std::string>* names) {
  return H5Lvisit(
      file, H5_INDEX_NAME, H5_ITER_INC,
      [](hid_t, const char* name, const H5L_info_t*, void* data) -> herr_t {
        static_cast<std::vector<std::string>*>(data)->push_back(std::string("/") + name);
        return 0;
      },
      names) >= 0;
}

std::string FormatAttribute(hid_t obj) {
  if (H5Aexists(obj, "format") <= 0) {
    H5Eclear2(H5E_DEFAULT);
    return "";
  }
  Handle attr(H5Aopen(obj, "format", H5P_DEFAULT), H5Aclose);
  std::string value;
  if (!attr.valid() || !h5::ReadStringAttribute(attr.get(), &value).empty()) {
    H5Eclear2(H5E_DEFAULT);
    return "";
  }
  return value;
}

class Checker {
 public:
  explicit Checker(std::string path) : path_(std::move(path)) {}

  FileCheck Run() {
    struct stat st {};
    if (stat(path_.c_str(), &st) != 0) {
      Problem(fmt::format("{}: cannot open: {}", path_, std::strerror(errno)));
      return std::move(result_);
    }
    {
      Handle fapl = h5_detail::MakeFapl(path_, "file", false);
      Handle file(H5Fopen(path_.c_str(), H5F_ACC_RDONLY, fapl.get()), H5Fclose);
      if (!file.valid()) {
        Problem(fmt::format("{}: cannot open as HDF5 (damaged or not an HDF5 file): {}", path_,
                            h5::TakeHdf5Error()));
        return std::move(result_);
      }
      Walk(file.get());
    }
    Classify();
    for (const std::string& g : layout_.set_groups) CheckEpisodeSet(g);
    for (const std::string& g : layout_.model_groups) CheckModel(g);
    return std::move(result_);
  }

 private:
  // Reads every dataset and notes the groups the readers check afterwards.
  void Walk(hid_t file) {
    Handle root(H5Gopen2(file, "/", H5P_DEFAULT), H5Gclose);
    if (!root.valid()) {
      Problem(fmt::format("{}: group '/': cannot open: {}", path_, h5::TakeHdf5Error()));
      return;
    }
    layout_.root_format = FormatAttribute(root.get());
    layout_.provenance = H5Aexists(root.get(), "version") > 0;
    if (layout_.root_format == kLstmModelFormat) layout_.model_groups.push_back("/");
    H5Eclear2(H5E_DEFAULT);
    std::vector<std::string> names;
    if (!ObjectNames(file, &names)) {
      Problem(fmt::format("{}: group structure: cannot be read to the end: {}", path_,
                          h5::TakeHdf5Error()));
    }
    for (const std::string& name : names) {
      Handle obj(H5Oopen(file, name.c_str() + 1, H5P_DEFAULT), H5Oclose);
      if (!obj.valid()) {
        Problem(fmt::format("{}: object '{}': cannot open: {}", path_, name, h5::TakeHdf5Error()));
        continue;
      }
      const H5I_type_t type = H5Iget_type(obj.get());
      if (type == H5I_GROUP) {
        if (FormatAttribute(obj.get()) == kLstmModelFormat) layout_.model_groups.push_back(name);
      } else if (type == H5I_DATASET) {
        ReadDataset(obj.get(), name);
        const size_t slash = name.rfind('/');
        if (name.compare(slash + 1, std::string::npos, "episode_offset") == 0)
          layout_.set_groups.push_back(Parent(name));
      }
    }
  }

  void ReadDataset(hid_t dset, const std::string& name) {
    ++result_.datasets;
    const std::string what = h5_detail::DatasetWhat(name);
    auto fail = [&](const char* op) {
      const std::string detail = h5::TakeHdf5Error();
      Problem(detail == h5::kChecksumMismatch
                  ? fmt::format("{}: {}: {}", path_, what, detail)
                  : fmt::format("{}: {}: {} failed: {}", path_, what, op, detail));
    };
    Handle space(H5Dget_space(dset), H5Sclose);
    Handle ftype(H5Dget_type(dset), H5Tclose);
    Handle dcpl(H5Dget_create_plist(dset), H5Pclose);
    if (!space.valid() || !ftype.valid() || !dcpl.valid()) return fail("reading the header");
    const int rank = H5Sget_simple_extent_ndims(space.get());
    const hssize_t points = H5Sget_simple_extent_npoints(space.get());
    if (rank < 0 || points < 0) return fail("H5Sget_simple_extent_ndims");
    // A dataset with no storage (a set's row, episode and boundary scales) holds no data.
    if (points == 0 || H5Dget_storage_size(dset) == 0) return;
    ++result_.datasets_with_data;
    unsigned flags = 0;
    size_t nelmts = 0;
    if (H5Pget_filter_by_id2(dcpl.get(), H5Z_FILTER_FLETCHER32, &flags, &nelmts, nullptr, 0,
                             nullptr, nullptr) >= 0) {
      ++result_.checksummed;
    }
    H5Eclear2(H5E_DEFAULT);

    // Variable-length data lives in the global heap, outside the chunks (endocp writes none).
    if (H5Tget_class(ftype.get()) == H5T_VLEN || H5Tis_variable_str(ftype.get()) > 0) return;
    H5Eclear2(H5E_DEFAULT);
    // Read with the file's own type: no conversion, every stored byte passes the filters.
    const size_t element = H5Tget_size(ftype.get());
    std::vector<hsize_t> dims(static_cast<size_t>(std::max(rank, 1)), 1);
    if (rank > 0) H5Sget_simple_extent_dims(space.get(), dims.data(), nullptr);
    size_t row_bytes = element;
    for (size_t i = 1; i < dims.size(); ++i) row_bytes *= dims[i];
    if (element == 0 || row_bytes > kMaxRowBytes) {
      Problem(fmt::format("{}: {}: rows of {} bytes (at most {})", path_, what, row_bytes,
                          kMaxRowBytes));
      return;
    }
    const hsize_t block_rows = std::max<hsize_t>(1, kBlockBytes / row_bytes);
    buffer_.resize(static_cast<size_t>(std::min(block_rows, dims[0])) * row_bytes);
    if (rank == 0) {
      if (H5Dread(dset, ftype.get(), H5S_ALL, H5S_ALL, H5P_DEFAULT, buffer_.data()) < 0)
        fail("H5Dread");
      return;
    }
    std::vector<hsize_t> start(dims.size(), 0), count = dims;
    for (hsize_t row = 0; row < dims[0]; row += block_rows) {
      start[0] = row;
      count[0] = std::min(block_rows, dims[0] - row);
      Handle mem(H5Screate_simple(rank, count.data(), nullptr), H5Sclose);
      if (!mem.valid() || H5Sselect_hyperslab(space.get(), H5S_SELECT_SET, start.data(), nullptr,
                                              count.data(), nullptr) < 0 ||
          H5Dread(dset, ftype.get(), mem.get(), space.get(), H5P_DEFAULT, buffer_.data()) < 0) {
        return fail("H5Dread");
      }
    }
  }

  void Classify() {
    for (const KindRule& k : kKinds) {
      if (!k.matches(layout_)) continue;
      result_.kind = k.name;
      if (k.needs_provenance) Guard([&] { ReadRunProvenance(path_); });
      return;
    }
    Problem(fmt::format("{}: not a file endocp writes (its layout is none of: {})", path_,
                        fmt::join(CheckedFileKinds(), ", ")));
  }

  // The reader validates the set when it opens it and each episode as it reads it; the
  // first bad episode ends the set's check (later ones would repeat the same cause).
  void CheckEpisodeSet(const std::string& group) {
    Guard([&] {
      std::unique_ptr<EpisodeSetReader> reader = EpisodeSetReader::Open(path_, group);
      EpisodeRecord record;
      for (int64_t e = 0; e < reader->summary().num_episodes; ++e) reader->ReadEpisode(e, record);
    });
  }

  // A checksum failure inside the group was reported by the walk already, under the
  // dataset's full name; the model reader would report it again under its own label.
  void CheckModel(const std::string& group) {
    try {
      if (group == "/") {
        LoadLstmModel(path_);
      } else {
        LoadLstmModel(path_, group);
      }
    } catch (const DamagedData& e) {
      const std::string inside = fmt::format("{}: dataset '{}/", path_, group == "/" ? "" : group);
      for (const std::string& p : result_.problems)
        if (p.rfind(inside, 0) == 0 && p.find(h5::kChecksumMismatch) != std::string::npos) return;
      Problem(e.what());
    } catch (const std::exception& e) {
      Problem(e.what());
    }
  }

  template <class F>
  void Guard(F&& check) {
    try {
      check();
    } catch (const std::exception& e) {
      Problem(e.what());
    }
  }

  // A cause found by both the walk and a reader is reported once.
  void Problem(const std::string& line) {
    if (std::find(result_.problems.begin(), result_.problems.end(), line) ==
        result_.problems.end()) {
      result_.problems.push_back(line);
    }
  }

  std::string path_;
  Layout layout_;
  FileCheck result_;
  std::vector<unsigned char> buffer_;  // one block, reused for every dataset
};

}  // namespace

std::vector<std::string> CheckedFileKinds() {
  std::vector<std::string> names;
  for (const KindRule& k : kKinds) names.emplace_back(k.name);
  return names;
}

FileCheck VerifyFile(const std::string& path) {
  h5_detail::QuietHdf5();
  return Checker(path).Run();
}

}  // namespace endocp
