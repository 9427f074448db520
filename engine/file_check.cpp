// VerifyFile: one pass over every dataset (the checksums), then the readers' own checks.
#include "engine/file_check.h"

#include <hdf5.h>
#include <hdf5_hl.h>
#include <sys/stat.h>

#include <algorithm>
#include <cerrno>
#include <cstring>
#include <exception>
#include <map>
#include <set>
#include <memory>
#include <string>
#include <utility>
#include <vector>

#include <fmt/format.h>
#include <fmt/ranges.h>

#include "common/atomic_file.h"
#include "common/hdf5_storage_check.h"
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

// An object below the root: its absolute name and, when its header could not be read the
// first time it was opened, why (libhdf5 1.10 opens a header that failed its checksum the
// second time it is asked, from what its cache kept of the first attempt, so only the
// first answer counts).
struct ObjectName {
  std::string name;
  std::string open_error;
};

// Every object below group `group` (named `prefix`), depth first in name order as H5Lvisit
// gives them, but one group at a time: an object whose header cannot be read is still
// listed, with why, where H5Lvisit would stop at it. False if a group's own link list
// cannot be read to the end.
bool ObjectNames(hid_t group, const std::string& prefix, std::vector<ObjectName>* names) {
  std::vector<std::string> children;
  const herr_t rc = H5Literate(
      group, H5_INDEX_NAME, H5_ITER_INC, nullptr,
      [](hid_t, const char* name, const H5L_info_t*, void* data) -> herr_t {
        static_cast<std::vector<std::string>*>(data)->push_back(name);
        return 0;
      },
      &children);
  bool complete = rc >= 0;
  H5Eclear2(H5E_DEFAULT);
  for (const std::string& child : children) {
    const std::string name = prefix + "/" + child;
    Handle obj(H5Oopen(group, child.c_str(), H5P_DEFAULT), H5Oclose);
    names->push_back({name, obj.valid() ? "" : h5::TakeHdf5Error()});
    if (obj.valid() && H5Iget_type(obj.get()) == H5I_GROUP)
      complete = ObjectNames(obj.get(), name, names) && complete;
    H5Eclear2(H5E_DEFAULT);
  }
  return complete;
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
      OverlapProblem();
      // The dimension lists are read through the global heap, which is checked first,
      // without libhdf5: a damaged one would make libhdf5 read past its buffers.
      const std::string heap = HeapProblem(static_cast<uint64_t>(st.st_size));
      if (!heap.empty()) {
        Problem(fmt::format("{}: {}", path_, heap));
      } else {
        for (const std::string& name : scaled_) {
          Handle dset(H5Dopen2(file.get(), name.c_str(), H5P_DEFAULT), H5Dclose);
          if (dset.valid()) CheckScales(dset.get(), name);
        }
      }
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
    ReadAttributes(root.get(), "/");
    if (layout_.root_format == kLstmModelFormat) layout_.model_groups.push_back("/");
    H5Eclear2(H5E_DEFAULT);
    std::vector<ObjectName> names;
    if (!ObjectNames(root.get(), "", &names)) {
      Problem(fmt::format("{}: group structure: cannot be read to the end: {}", path_,
                          h5::TakeHdf5Error()));
    }
    for (const auto& [name, open_error] : names) {
      if (!open_error.empty()) {
        Problem(fmt::format("{}: object '{}': cannot open: {}", path_, name, open_error));
        continue;
      }
      Handle obj(H5Oopen(file, name.c_str() + 1, H5P_DEFAULT), H5Oclose);
      if (!obj.valid()) {
        Problem(fmt::format("{}: object '{}': cannot open: {}", path_, name, h5::TakeHdf5Error()));
        continue;
      }
      const H5I_type_t type = H5Iget_type(obj.get());
      ReadAttributes(obj.get(), name);
      if (type == H5I_GROUP) {
        if (FormatAttribute(obj.get()) == kLstmModelFormat) layout_.model_groups.push_back(name);
      } else if (type == H5I_DATASET) {
        ReadDataset(obj.get(), name);
        if (H5Aexists(obj.get(), "DIMENSION_LIST") > 0) scaled_.push_back(name);
        if (H5Aexists(obj.get(), "REFERENCE_LIST") > 0) ReadReferenceList(obj.get(), name);
        H5Eclear2(H5E_DEFAULT);
        const size_t slash = name.rfind('/');
        if (name.compare(slash + 1, std::string::npos, "episode_offset") == 0)
          layout_.set_groups.push_back(Parent(name));
      }
    }
  }

  // Reads the value of every attribute of `obj` (the dimension lists, references into the
  // global heap, are checked by CheckScales): a damaged one is a problem, not an OK.
  void ReadAttributes(hid_t obj, const std::string& name) {
    struct Visit {
      Checker* self;
      const std::string* object;
    } visit{this, &name};
    const herr_t rc = H5Aiterate2(
        obj, H5_INDEX_NAME, H5_ITER_INC, nullptr,
        [](hid_t loc, const char* attr, const H5A_info_t*, void* data) -> herr_t {
          auto* v = static_cast<Visit*>(data);
          v->self->ReadAttribute(loc, attr, *v->object);
          return 0;
        },
        &visit);
    if (rc < 0) {
      Problem(fmt::format("{}: attributes of '{}': cannot be listed: {}", path_, name,
                          h5::TakeHdf5Error()));
    }
  }

  void ReadAttribute(hid_t loc, const char* attr, const std::string& object) {
    if (std::strcmp(attr, "DIMENSION_LIST") == 0) return;
    const auto fail = [&](const char* op) {
      Problem(fmt::format("{}: attribute '{}' of '{}': {} failed: {}", path_, attr, object, op,
                          h5::TakeHdf5Error()));
    };
    Handle a(H5Aopen(loc, attr, H5P_DEFAULT), H5Aclose);
    if (!a.valid()) return fail("H5Aopen");
    Handle type(H5Aget_type(a.get()), H5Tclose);
    Handle space(H5Aget_space(a.get()), H5Sclose);
    if (!type.valid() || !space.valid()) return fail("reading its header");
    const hssize_t points = H5Sget_simple_extent_npoints(space.get());
    const size_t size = H5Tget_size(type.get());
    if (points < 0 || size == 0) return fail("H5Sget_simple_extent_npoints");
    if (static_cast<double>(points) * static_cast<double>(size) > double(h5::kMaxStringAttributeBytes)) {
      Problem(fmt::format("{}: attribute '{}' of '{}': {} values of {} bytes (at most {} bytes)",
                          path_, attr, object, points, size, h5::kMaxStringAttributeBytes));
      return;
    }
    if (H5Tis_variable_str(type.get()) > 0) {
      Handle mem(H5Tcopy(H5T_C_S1), H5Tclose);
      H5Tset_size(mem.get(), H5T_VARIABLE);
      std::vector<char*> values(static_cast<size_t>(points), nullptr);
      if (H5Aread(a.get(), mem.get(), values.data()) < 0) return fail("H5Aread");
      H5Dvlen_reclaim(mem.get(), space.get(), H5P_DEFAULT, values.data());
      return;
    }
    const H5T_class_t cls = H5Tget_class(type.get());
    if (cls == H5T_VLEN || cls == H5T_REFERENCE) return;  // REFERENCE_LIST: fixed-size refs
    buffer_.resize(static_cast<size_t>(points) * size);
    if (H5Aread(a.get(), type.get(), buffer_.data()) < 0) return fail("H5Aread");
  }

  // No two datasets' stored data share a byte: an index entry moved onto another
  // dataset's chunk would read that chunk's values, checksum and all.
  void OverlapProblem() {
    std::vector<h5::StoredExtent> all = extents_;
    std::sort(all.begin(), all.end(), [](const h5::StoredExtent& a, const h5::StoredExtent& b) {
      return a.first < b.first;
    });
    for (size_t i = 1; i < all.size(); ++i) {
      if (all[i - 1].first + all[i - 1].size > all[i].first) {
        Problem(fmt::format("{}: the stored data of two datasets overlap at byte {} (a damaged "
                            "chunk index; the file is damaged)", path_, all[i].first));
        return;
      }
    }
  }

  // A scale's REFERENCE_LIST (in its object header, so checksummed, and of fixed size):
  // the (dataset, axis) pairs it is attached to, each of whose dimension list in the global
  // heap must then hold the scale's address.
  void ReadReferenceList(hid_t scale, const std::string& name) {
    struct Entry {
      hobj_ref_t dataset;
      int dimension;
    };
    const auto fail = [&](const char* op) {
      Problem(fmt::format("{}: attribute 'REFERENCE_LIST' of '{}': {} failed: {}", path_, name,
                          op, h5::TakeHdf5Error()));
    };
    H5O_info_t info{};
    if (H5Oget_info2(scale, &info, H5O_INFO_BASIC) < 0) return fail("H5Oget_info2");
    Handle a(H5Aopen(scale, "REFERENCE_LIST", H5P_DEFAULT), H5Aclose);
    Handle space(a.valid() ? H5Aget_space(a.get()) : H5I_INVALID_HID, H5Sclose);
    const hssize_t n = space.valid() ? H5Sget_simple_extent_npoints(space.get()) : -1;
    if (n < 0 || n > (1 << 20)) return fail("H5Aget_space");
    Handle mem(H5Tcreate(H5T_COMPOUND, sizeof(Entry)), H5Tclose);
    H5Tinsert(mem.get(), "dataset", HOFFSET(Entry, dataset), H5T_STD_REF_OBJ);
    H5Tinsert(mem.get(), "dimension", HOFFSET(Entry, dimension), H5T_NATIVE_INT);
    std::vector<Entry> entries(static_cast<size_t>(n));
    if (H5Aread(a.get(), mem.get(), entries.data()) < 0) return fail("H5Aread");
    for (const Entry& e : entries)
      attachments_[{static_cast<uint64_t>(e.dataset), e.dimension}].push_back(info.addr);
  }

  // The global heap read without libhdf5 (common/hdf5_storage_check.h), so that libhdf5
  // reads it only once it is known to be sound. endocp keeps nothing there but dimension
  // lists, one scale per axis, and never deletes from it (libhdf5 leaves the lists that an
  // attachment replaced in place), so:
  //   - every collection is well formed, its objects numbered 1, 2, 3, … in order;
  //   - every object is one reference (8 bytes; a replaced list's reference may name an
  //     object of the unit file it was copied from, so only the live lists are known);
  //   - every (dataset, axis) that a scale's REFERENCE_LIST names has its list there.
  std::string HeapProblem(uint64_t file_size) {
    std::vector<h5::HeapObject> objects;
    std::string problem = h5::ReadGlobalHeap(path_, file_size, extents_, &objects);
    if (!problem.empty()) return problem;
    std::multiset<uint64_t> found;
    uint64_t collection = 0;
    unsigned next = 1;
    for (const h5::HeapObject& o : objects) {
      if (o.collection != collection) {
        collection = o.collection;
        next = 1;
      }
      const auto bad = [&](const std::string& what) {
        return fmt::format("damaged global heap collection at byte {}: object {} {} (the file "
                           "is damaged)", o.collection, o.index, what);
      };
      if (o.index != next++) return bad(fmt::format("where object {} belongs", next - 1));
      if (o.data.size() != 8) return bad(fmt::format("holds {} bytes, not one reference", o.data.size()));
      uint64_t ref = 0;
      for (int b = 7; b >= 0; --b) ref = (ref << 8) | o.data[static_cast<size_t>(b)];
      found.insert(ref);
    }
    std::multiset<uint64_t> expected;
    for (const auto& [key, list] : attachments_) {
      if (list.size() != 1) {
        return fmt::format("dataset at byte {}: axis {} has {} dimension scales, where endocp "
                           "attaches one (the file is damaged)", key.first, key.second, list.size());
      }
      expected.insert(list[0]);
    }
    if (!std::includes(found.begin(), found.end(), expected.begin(), expected.end())) {
      return fmt::format("the global heap lacks dimension lists that the dimension scales list "
                         "back ({} lists for {} attachments; the file is damaged)", found.size(),
                         expected.size());
    }
    return "";
  }

  // Every dimension scale attached to `dset` exists and lists `dset` back: the dimension
  // lists live in the global heap, which has no checksum.
  void CheckScales(hid_t dset, const std::string& name) {
    if (H5Aexists(dset, "DIMENSION_LIST") <= 0) {
      H5Eclear2(H5E_DEFAULT);
      return;
    }
    Handle space(H5Dget_space(dset), H5Sclose);
    const int rank = space.valid() ? H5Sget_simple_extent_ndims(space.get()) : -1;
    for (int d = 0; d < rank; ++d) {
      const int n = H5DSget_num_scales(dset, static_cast<unsigned>(d));
      if (n < 0) {
        Problem(fmt::format("{}: {}: the dimension list of axis {} cannot be read: {}", path_,
                            h5_detail::DatasetWhat(name), d, h5::TakeHdf5Error()));
        return;
      }
      struct Seen {
        int attached = 0;
        int detached = 0;
      } seen;
      int idx = 0;
      const herr_t rc = H5DSiterate_scales(
          dset, static_cast<unsigned>(d), &idx,
          [](hid_t did, unsigned dim, hid_t scale, void* data) -> herr_t {
            auto* s = static_cast<Seen*>(data);
            if (H5DSis_scale(scale) > 0 && H5DSis_attached(did, scale, dim) > 0) {
              ++s->attached;
            } else {
              ++s->detached;
            }
            return 0;
          },
          &seen);
      if (rc < 0 || seen.attached + seen.detached != n) {
        Problem(fmt::format("{}: {}: a dimension scale of axis {} cannot be opened: {}", path_,
                            h5_detail::DatasetWhat(name), d, h5::TakeHdf5Error()));
        return;
      }
      if (seen.detached > 0) {
        Problem(fmt::format("{}: {}: axis {} lists a dimension scale that does not list it "
                            "back (a damaged dimension list)", path_, h5_detail::DatasetWhat(name), d));
      }
    }
    H5Eclear2(H5E_DEFAULT);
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
    // The chunk index before any read: a damaged one reads as zeros without an error, or
    // crashes libhdf5's checksum filter (common/hdf5_storage_check.h).
    const std::string storage = h5::StorageProblem(dset, &extents_);
    if (!storage.empty()) {
      Problem(fmt::format("{}: {}: {}", path_, what, storage));
      return;
    }
    // A dataset with no storage (a set's row, episode and boundary scales) holds no data.
    if (points == 0 || H5Dget_storage_size(dset) == 0) return;
    // A compact dataset's values are inside its object header, under the header's checksum:
    // read, but not counted among the datasets whose chunks the Fletcher-32 filter covers.
    const bool compact = H5Pget_layout(dcpl.get()) == H5D_COMPACT;
    if (!compact) ++result_.datasets_with_data;
    unsigned flags = 0;
    size_t nelmts = 0;
    if (!compact && H5Pget_filter_by_id2(dcpl.get(), H5Z_FILTER_FLETCHER32, &flags, &nelmts,
                                         nullptr, 0, nullptr, nullptr) >= 0) {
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
  std::vector<h5::StoredExtent> extents_;  // every dataset's stored data, for the heap scan
  std::vector<std::string> scaled_;        // the datasets with a dimension list
  // (dataset address, axis) -> the addresses of the scales that list it (REFERENCE_LIST)
  std::map<std::pair<uint64_t, int>, std::vector<uint64_t>> attachments_;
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
