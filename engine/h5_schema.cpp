// The episode-set schema: HDF5 types and enum labels, dataset shapes, attributes, objects.
#include "engine/h5_schema.h"

#include <hdf5.h>
#include <hdf5_hl.h>

#include <algorithm>
#include <cstring>
#include <iterator>
#include <stdexcept>
#include <string>
#include <vector>

#include <fmt/format.h>

#include "common/hdf5_handle.h"
#include "common/hdf5_write_driver.h"
#include "engine/episode_record.h"
#include "engine/h5_util.h"
#include "solvers/mpc_solver.h"

namespace endocp::h5_detail {
namespace {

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

std::string DescribeLabels(const EnumLabel* labels, size_t count) {
  std::string out = "{";
  for (size_t i = 0; i < count; ++i) {
    out += fmt::format("{}{}={}", i == 0 ? "" : ", ", labels[i].name, labels[i].value);
  }
  return out + "}";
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

}  // namespace

// ---------------------------------------------------------------------------------------
// Types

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
// Dataset table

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
  CheckOk(H5Tset_cset(type.get(), StringCset(value)), file, what, "H5Tset_cset");
  std::string padded = value;
  padded.resize(size, '\0');
  WriteAttribute(obj, file, obj_name, name, type.get(), type.get(), padded.data());
}

void WriteIntAttribute(hid_t obj, const std::string& file, const std::string& obj_name,
                       const char* name, int32_t value) {
  WriteAttribute(obj, file, obj_name, name, H5T_STD_I32LE, H5T_NATIVE_INT32, &value);
}

bool IsUtf8(const std::string& s) {
  const auto* p = reinterpret_cast<const unsigned char*>(s.data());
  const size_t n = s.size();
  size_t i = 0;
  while (i < n) {
    const unsigned char c = p[i];
    size_t len = 0;
    uint32_t cp = 0;
    if (c < 0x80) {
      ++i;
      continue;
    } else if ((c & 0xE0) == 0xC0) {
      len = 2, cp = c & 0x1F;
    } else if ((c & 0xF0) == 0xE0) {
      len = 3, cp = c & 0x0F;
    } else if ((c & 0xF8) == 0xF0) {
      len = 4, cp = c & 0x07;
    } else {
      return false;
    }
    if (i + len > n) return false;
    for (size_t j = 1; j < len; ++j) {
      if ((p[i + j] & 0xC0) != 0x80) return false;
      cp = (cp << 6) | (p[i + j] & 0x3F);
    }
    constexpr uint32_t kMinOfLength[] = {0, 0, 0x80, 0x800, 0x10000};
    if (cp < kMinOfLength[len] || cp > 0x10FFFF || (cp >= 0xD800 && cp <= 0xDFFF)) return false;
    i += len;
  }
  return true;
}

H5T_cset_t StringCset(const std::string& s) { return IsUtf8(s) ? H5T_CSET_UTF8 : H5T_CSET_ASCII; }

Handle FixedStringType(const std::vector<std::string>& values, const std::string& file,
                       const std::string& what, size_t* width) {
  *width = 1;  // HDF5 rejects size 0
  bool utf8 = true;
  for (const std::string& v : values) {
    *width = std::max(*width, v.size());
    utf8 = utf8 && IsUtf8(v);
  }
  Handle type(CheckId(H5Tcopy(H5T_C_S1), file, what, "H5Tcopy"), H5Tclose);
  CheckOk(H5Tset_size(type.get(), *width), file, what, "H5Tset_size");
  CheckOk(H5Tset_strpad(type.get(), H5T_STR_NULLPAD), file, what, "H5Tset_strpad");
  CheckOk(H5Tset_cset(type.get(), utf8 ? H5T_CSET_UTF8 : H5T_CSET_ASCII), file, what,
          "H5Tset_cset");
  return type;
}

std::string PackStrings(const std::vector<std::string>& values, size_t width) {
  std::string packed(values.size() * width, '\0');
  for (size_t i = 0; i < values.size(); ++i) packed.replace(i * width, values[i].size(), values[i]);
  return packed;
}

namespace {

std::vector<std::string> Split(const std::string& s, const std::string& sep) {
  std::vector<std::string> parts;
  size_t begin = 0;
  for (size_t at = s.find(sep); at != std::string::npos; at = s.find(sep, begin)) {
    parts.push_back(s.substr(begin, at - begin));
    begin = at + sep.size();
  }
  parts.push_back(s.substr(begin));
  return parts;
}

void WriteStringArrayAttribute(hid_t obj, const std::string& file, const std::string& obj_name,
                               const char* name, const std::vector<std::string>& values) {
  const std::string what = fmt::format("attribute '{}' of '{}'", name, obj_name);
  size_t width = 0;
  Handle type = FixedStringType(values, file, what, &width);
  const hsize_t count = values.size();
  Handle space(CheckId(H5Screate_simple(1, &count, nullptr), file, what, "H5Screate_simple"),
               H5Sclose);
  Handle attr(CheckId(H5Acreate2(obj, name, type.get(), space.get(), H5P_DEFAULT, H5P_DEFAULT),
                      file, what, "H5Acreate2"),
              H5Aclose);
  const std::string packed = PackStrings(values, width);
  CheckOk(H5Awrite(attr.get(), type.get(), packed.data()), file, what, "H5Awrite");
  CheckOk(attr.Close(), file, what, "H5Aclose");
}

// netCDF-4's NAME of a dimension that has no coordinate variable; h5netcdf and netCDF-C
// look for this text.
constexpr char kNotAVariable[] = "This is a netCDF dimension but not a netCDF variable.";

}  // namespace

void DescribeDataset(hid_t dset, const std::string& file, const std::string& full_name,
                     const char* units, const char* long_name) {
  WriteStringAttribute(dset, file, full_name, "units", units);
  WriteStringAttribute(dset, file, full_name, "long_name", long_name);
  const std::vector<std::string> parts = Split(units, ", ");
  if (parts.size() > 1) WriteStringArrayAttribute(dset, file, full_name, "component_units", parts);
}

void MakeScale(hid_t dset, const std::string& file, const std::string& full_name,
               const char* dim, bool has_data) {
  CheckOk(H5DSset_scale(dset, has_data ? dim : kNotAVariable), file, DatasetWhat(full_name),
          "H5DSset_scale");
}

void AttachScales(hid_t dset, const std::string& file, const std::string& full_name,
                  const std::vector<hid_t>& scales) {
  for (size_t axis = 0; axis < scales.size(); ++axis) {
    CheckOk(H5DSattach_scale(dset, scales[axis], static_cast<unsigned>(axis)), file,
            DatasetWhat(full_name), "H5DSattach_scale");
  }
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
// Objects

Handle MakeFapl(const std::string& path, const std::string& what, bool writer) {
  Handle fapl(CheckId(H5Pcreate(H5P_FILE_ACCESS), path, what, "H5Pcreate"), H5Pclose);
  // 1.8-format objects (v2 object headers) are readable by every HDF5 since 1.8 and by
  // h5py 3.x, allow attributes over 64 KiB (a long config) and carry no timestamps once
  // tracking is off; the 1.10 chunk indexes would add nothing a one-pass writer needs.
  CheckOk(H5Pset_libver_bounds(fapl.get(), H5F_LIBVER_V18, H5F_LIBVER_LATEST), path, what,
          "H5Pset_libver_bounds");
  // A writer closes strongly and uses endocp's driver (common/hdf5_write_driver.h).
  // Readers keep the default: HDF5 refuses to open one file twice with different close
  // degrees, and a tool may well have the file open already.
  if (writer) {
    CheckOk(h5::SetWriterAccess(fapl.get()), path, what, "H5Pset_fclose_degree/H5Pset_driver");
  }
  return fapl;
}

Handle MakeDcpl(const std::string& file, const std::string& what) {
  Handle dcpl(CheckId(H5Pcreate(H5P_DATASET_CREATE), file, what, "H5Pcreate"), H5Pclose);
  // Creation/modification times would make two runs with the same input differ.
  CheckOk(H5Pset_obj_track_times(dcpl.get(), 0), file, what, "H5Pset_obj_track_times");
  CheckOk(h5::SetCompactMetadata(dcpl.get(), false) ? 0 : -1, file, what, "H5Pset_attr_phase_change");
  return dcpl;
}

void WriteFixedDataset(hid_t group, const std::string& file, const std::string& full_name,
                       const char* name, hid_t file_type, hid_t mem_type,
                       const std::vector<hsize_t>& dims, const void* data, bool checksum) {
  const std::string what = DatasetWhat(full_name);
  const int rank = static_cast<int>(dims.size());
  Handle space(CheckId(H5Screate_simple(rank, dims.data(), nullptr), file, what,
                       "H5Screate_simple"),
               H5Sclose);
  Handle dcpl = MakeDcpl(file, what);
  if (!h5::SetWrittenOnceLayout(dcpl.get(), dims.data(), rank, H5Tget_size(file_type), checksum))
    ThrowHdf5(file, what, "H5Pset_layout/H5Pset_chunk");
  Handle dset(CheckId(H5Dcreate2(group, name, file_type, space.get(), H5P_DEFAULT, dcpl.get(),
                                 H5P_DEFAULT),
                      file, what, "H5Dcreate2"),
              H5Dclose);
  CheckOk(H5Dwrite(dset.get(), mem_type, H5S_ALL, H5S_ALL, H5P_DEFAULT, data), file, what,
          "H5Dwrite");
  CheckOk(dset.Close(), file, what, "H5Dclose");
}

void WriteStringDataset(hid_t group, const std::string& file, const std::string& full_name,
                        const char* name, const std::vector<std::string>& values,
                        bool checksum) {
  size_t width = 0;
  Handle type = FixedStringType(values, file, DatasetWhat(full_name), &width);
  const std::string packed = PackStrings(values, width);
  WriteFixedDataset(group, file, full_name, name, type.get(), type.get(), {values.size()},
                    packed.data(), checksum);
  MarkEncoding(group, file, full_name, name, type.get());
}

void MarkEncoding(hid_t group, const std::string& file, const std::string& full_name,
                  const char* name, hid_t string_type) {
  if (H5Tget_cset(string_type) != H5T_CSET_UTF8) return;
  Handle dset(CheckId(H5Dopen2(group, name, H5P_DEFAULT), file, DatasetWhat(full_name),
                      "H5Dopen2"),
              H5Dclose);
  WriteStringAttribute(dset.get(), file, full_name, "_Encoding", "utf-8");
}

Handle OpenOrCreateGroup(hid_t file_id, const std::string& file, const std::string& group_name,
                         const std::string& what) {
  Handle current(CheckId(H5Gopen2(file_id, "/", H5P_DEFAULT), file, what, "H5Gopen2"), H5Gclose);
  if (group_name == "/") return current;
  Handle gcpl(CheckId(H5Pcreate(H5P_GROUP_CREATE), file, what, "H5Pcreate"), H5Pclose);
  CheckOk(H5Pset_obj_track_times(gcpl.get(), 0), file, what, "H5Pset_obj_track_times");
  CheckOk(h5::SetCompactMetadata(gcpl.get(), true) ? 0 : -1, file, what, "H5Pset_*_phase_change");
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

}  // namespace endocp::h5_detail
