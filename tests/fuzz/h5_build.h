// Raw-HDF5 building blocks for hostile files: types, dataspaces, layouts, values and
// attributes chosen by small integers ("variants"), so a fuzz input or a test can ask for
// "this dataset, as float32, of shape (S, N, 5), chunked with no chunk written, all NaN".
// Used by the episode-set and model-file recipes. Variant 0 is always the valid choice.
//
// Nothing here allocates with the declared sizes: data is written only for the first
// kMaxWriteBytes of a dataset, so a declared E = 10^9 costs a few bytes of file.
#pragma once

#include <fcntl.h>
#include <hdf5.h>
#include <sys/stat.h>
#include <unistd.h>

#include <algorithm>
#include <cmath>
#include <cstdint>
#include <cstring>
#include <functional>
#include <limits>
#include <string>
#include <vector>

#include "tests/fuzz/fuzz_common.h"

namespace endocp::fuzz::h5b {

inline constexpr size_t kMaxWriteBytes = 64 * 1024;  // data written per dataset, at most
inline constexpr double kNaN = std::numeric_limits<double>::quiet_NaN();
inline constexpr double kInf = std::numeric_limits<double>::infinity();

// Owns an HDF5 id; closes it with the matching H5?close.
class Id {
 public:
  Id() = default;
  Id(hid_t id, herr_t (*closer)(hid_t)) : id_(id), closer_(closer) {}
  Id(Id&& o) noexcept : id_(o.id_), closer_(o.closer_) { o.id_ = H5I_INVALID_HID; }
  Id& operator=(Id&& o) noexcept {
    if (this != &o) {
      Reset();
      id_ = o.id_;
      closer_ = o.closer_;
      o.id_ = H5I_INVALID_HID;
    }
    return *this;
  }
  Id(const Id&) = delete;
  Id& operator=(const Id&) = delete;
  ~Id() { Reset(); }
  void Reset() {
    if (id_ >= 0 && closer_ != nullptr) closer_(id_);
    id_ = H5I_INVALID_HID;
  }
  hid_t get() const { return id_; }
  bool ok() const { return id_ >= 0; }

 private:
  hid_t id_ = H5I_INVALID_HID;
  herr_t (*closer_)(hid_t) = nullptr;
};

inline Id Type(hid_t id) { return Id(id, H5Tclose); }
inline Id Space(hid_t id) { return Id(id, H5Sclose); }
inline Id Plist(hid_t id) { return Id(id, H5Pclose); }

// Deterministic pseudo-random numbers (PCG-style LCG), seeded from the recipe.
class Rng {
 public:
  explicit Rng(uint64_t seed) : s_(seed * 0x9E3779B97F4A7C15ULL + 0x632BE59BD9B4E019ULL) {}
  uint64_t Next() {
    s_ = s_ * 6364136223846793005ULL + 1442695040888963407ULL;
    uint64_t x = s_;
    x ^= x >> 33;
    return x * 0xff51afd7ed558ccdULL;
  }
  double Uniform(double lo, double hi) {
    return lo + (hi - lo) * static_cast<double>(Next() >> 11) * 0x1.0p-53;
  }

 private:
  uint64_t s_;
};

// ---------------------------------------------------------------------------------------
// Types

// What the reader expects of a dataset; the valid file type is derived from it.
enum class Base { kF64, kI8, kI16, kI32, kI64, kSolveStatus, kEpisodeStatus };

struct Label {
  const char* name;
  int8_t value;
};
inline constexpr Label kSolveStatusLabels[] = {{"converged", 0},         {"acceptable", 1},
                                               {"max_iterations", 2},    {"numerical_failure", 3},
                                               {"invalid_input", 4},     {"not_solved", 5}};
inline constexpr Label kEpisodeStatusLabels[] = {
    {"all_at_goal", 0}, {"collision", 1}, {"timeout", 2}, {"non_finite_state", 3}};

inline bool IsEnum(Base b) { return b == Base::kSolveStatus || b == Base::kEpisodeStatus; }

inline hid_t IntType(Base b) {
  switch (b) {
    case Base::kI8: return H5T_STD_I8LE;
    case Base::kI16: return H5T_STD_I16LE;
    case Base::kI32: return H5T_STD_I32LE;
    case Base::kI64: return H5T_STD_I64LE;
    default: return H5T_STD_I8LE;
  }
}

// `rename_last`: the last label gets another name; `shift`: values are permuted; `extra`
// adds a label. All three make the enum differ from the one the reader requires.
inline Id MakeEnum(Base b, hid_t base, bool rename_last, bool shift, bool extra) {
  Id t = Type(H5Tenum_create(base));
  const Label* labels = b == Base::kSolveStatus ? kSolveStatusLabels : kEpisodeStatusLabels;
  const int count = b == Base::kSolveStatus ? 6 : 4;
  const size_t size = H5Tget_size(base);
  for (int i = 0; i < count; ++i) {
    const char* name = rename_last && i == count - 1 ? "crashed" : labels[i].name;
    int64_t v = shift ? (labels[i].value + 1) % count : labels[i].value;
    uint8_t raw[8] = {};
    std::memcpy(raw, &v, size);  // little-endian host and base
    H5Tenum_insert(t.get(), name, raw);
  }
  if (extra) {
    int64_t v = count;
    uint8_t raw[8] = {};
    std::memcpy(raw, &v, size);
    H5Tenum_insert(t.get(), "extra", raw);
  }
  return t;
}

// The valid file type of `b`.
inline Id ValidType(Base b) {
  if (b == Base::kF64) return Type(H5Tcopy(H5T_IEEE_F64LE));
  if (IsEnum(b)) return MakeEnum(b, H5T_STD_I8LE, false, false, false);
  return Type(H5Tcopy(IntType(b)));
}

inline constexpr int kNumTypeVariants = 15;

// Variant 0 is valid. The others cover another width or sign, byte order, class,
// compound / array / vlen wrappers, enums with other labels, opaque, bitfield,
// references and odd custom precisions.
inline Id FileType(Base b, uint8_t variant) {
  const bool is_float = b == Base::kF64;
  const bool is_enum = IsEnum(b);
  Id valid = ValidType(b);
  const size_t size = H5Tget_size(valid.get());
  switch (variant % kNumTypeVariants) {
    case 0: return valid;
    case 1:
      if (is_float) return Type(H5Tcopy(H5T_IEEE_F32LE));
      if (is_enum) return Type(H5Tcopy(H5T_STD_I8LE));
      return Type(H5Tcopy(size == 1 ? H5T_STD_U8LE : size == 2 ? H5T_STD_U16LE
                                                 : size == 4 ? H5T_STD_U32LE
                                                             : H5T_STD_U64LE));
    case 2:
      if (is_float) return Type(H5Tcopy(H5T_STD_I64LE));
      if (is_enum) return MakeEnum(b, H5T_STD_I8LE, true, false, false);
      return Type(H5Tcopy(H5T_IEEE_F64LE));
    case 3:
      if (is_float) return Type(H5Tcopy(H5T_IEEE_F64BE));
      if (is_enum) return MakeEnum(b, H5T_STD_I16LE, false, false, false);
      return Type(H5Tcopy(size == 1 ? H5T_STD_I8BE : size == 2 ? H5T_STD_I16BE
                                                 : size == 4 ? H5T_STD_I32BE
                                                             : H5T_STD_I64BE));
    case 4: {
      Id s = Type(H5Tcopy(H5T_C_S1));
      H5Tset_size(s.get(), 8);
      return s;
    }
    case 5: {
      Id c = Type(H5Tcreate(H5T_COMPOUND, size));
      H5Tinsert(c.get(), "x", 0, valid.get());
      return c;
    }
    case 6: {
      const hsize_t two = 2;
      return Type(H5Tarray_create2(valid.get(), 1, &two));
    }
    case 7: return Type(H5Tvlen_create(valid.get()));
    case 8:
      if (is_enum) return MakeEnum(b, H5T_STD_I8LE, false, false, true);
      return MakeEnum(Base::kEpisodeStatus, H5T_STD_I8LE, false, false, false);
    case 9: {
      Id o = Type(H5Tcreate(H5T_OPAQUE, size));
      H5Tset_tag(o.get(), "endocp fuzz");
      return o;
    }
    case 10:
      return Type(H5Tcopy(size == 1 ? H5T_STD_B8LE : size == 2 ? H5T_STD_B16LE
                                                : size == 4 ? H5T_STD_B32LE
                                                            : H5T_STD_B64LE));
    case 11: return Type(H5Tcopy(H5T_STD_REF_OBJ));
    case 12:
      if (is_float) {  // IEEE half precision, a custom float HDF5 converts in software
        Id h = Type(H5Tcopy(H5T_IEEE_F32LE));
        H5Tset_fields(h.get(), 15, 10, 5, 0, 10);
        H5Tset_size(h.get(), 2);
        H5Tset_ebias(h.get(), 15);
        return h;
      }
      if (is_enum) return MakeEnum(b, H5T_STD_I8LE, false, true, false);
      {  // the right size, but only 3 significant bits
        Id t = Type(H5Tcopy(IntType(b)));
        H5Tset_precision(t.get(), 3);
        return t;
      }
    case 13:
      if (is_float) return Type(H5Tcopy(H5T_NATIVE_LDOUBLE));
      return Type(H5Tcopy(H5T_STD_U64LE));
    default: {  // signed integer stored in the middle of a wider word
      Id t = Type(H5Tcopy(is_float ? H5T_STD_I64LE : H5T_STD_I32LE));
      H5Tset_precision(t.get(), 16);
      H5Tset_offset(t.get(), 8);
      return t;
    }
  }
}

// ---------------------------------------------------------------------------------------
// Dataspaces

inline constexpr int kNumShapeVariants = 12;
inline constexpr hsize_t kBillion = 1000000000ULL;

// Variant 0 keeps `dims`. Others: an extra axis, a dropped axis, the last axis + 1, the
// first axis + 1 / − 1 / = 10^9 / = 0 / = 2^62, scalar, null, and rank 32.
inline std::vector<hsize_t> ShapeDims(std::vector<hsize_t> dims, uint8_t variant, bool* scalar,
                                      bool* null) {
  *scalar = false;
  *null = false;
  switch (variant % kNumShapeVariants) {
    case 0: break;
    case 1: dims.push_back(2); break;
    case 2:
      if (dims.empty()) *null = true;
      else dims.pop_back();
      if (dims.empty()) *scalar = true;
      break;
    case 3:
      if (dims.empty()) dims.push_back(1);
      else dims.back() += 1;
      break;
    case 4:
      if (dims.empty()) dims.push_back(2);
      else dims[0] += 1;
      break;
    case 5:
      if (dims.empty()) dims.push_back(0);
      else dims[0] = dims[0] > 0 ? dims[0] - 1 : 2;
      break;
    case 6:
      if (dims.empty()) dims.push_back(kBillion);
      else dims[0] = kBillion;
      break;
    case 7: *scalar = true; dims.clear(); break;
    case 8: *null = true; dims.clear(); break;
    case 9:
      if (dims.empty()) dims.push_back(0);
      else dims[0] = 0;
      break;
    case 10:
      if (dims.empty()) dims.push_back(hsize_t{1} << 62);
      else dims[0] = hsize_t{1} << 62;
      break;
    default: dims.assign(H5S_MAX_RANK, 1); break;
  }
  return dims;
}

// ---------------------------------------------------------------------------------------
// Values

inline constexpr int kNumValueVariants = 8;

// Applies a value variant to the valid values (doubles for float types, integers carried
// in doubles otherwise): 1 all NaN / the type's max, 2 all +Inf / the type's min, 3 one NaN
// / one −1 in the middle, 4 all 1e308 / 0, 5 random bits, 6 negated, 7 unchanged.
inline void ApplyValueVariant(std::vector<double>& v, bool is_float, uint8_t variant, Rng& rng) {
  const size_t n = v.size();
  switch (variant % kNumValueVariants) {
    case 1:
      for (double& x : v) x = is_float ? kNaN : 1e300;
      break;
    case 2:
      for (double& x : v) x = is_float ? kInf : -1e300;
      break;
    case 3:
      if (n > 0) v[n / 2] = is_float ? kNaN : -1;
      break;
    case 4:
      for (double& x : v) x = is_float ? 1e308 : 0;
      break;
    case 5:
      for (double& x : v) {
        const uint64_t bits = rng.Next();
        if (is_float) std::memcpy(&x, &bits, sizeof(x));
        else x = static_cast<double>(static_cast<int64_t>(bits) >> (rng.Next() % 64));
      }
      break;
    case 6:
      for (double& x : v) x = -x - 1;
      break;
    default: break;
  }
}

// Converts values to the raw bytes of an integer-like file type (enum, opaque, bitfield),
// little-endian, saturating; for types HDF5 cannot convert from a native number.
inline std::vector<uint8_t> RawBytes(const std::vector<double>& v, size_t size) {
  std::vector<uint8_t> out(v.size() * size);
  for (size_t i = 0; i < v.size(); ++i) {
    const double x = v[i];
    int64_t w = !(x == x) ? 0 : x >= 9.2e18 ? INT64_MAX : x <= -9.2e18 ? INT64_MIN
                                                                       : static_cast<int64_t>(x);
    std::memcpy(out.data() + i * size, &w, std::min<size_t>(size, 8));
  }
  return out;
}

// ---------------------------------------------------------------------------------------
// Datasets

inline constexpr int kNumLayoutVariants = 15;

// zlib stream of 65 536 zero bytes (84 bytes), written directly as the first chunk by
// layouts 13 (a chunk declared up to 4 GiB) and 14 (a 1 MiB chunk): a chunk whose stream
// inflates to less than the chunk's size.
inline constexpr uint8_t kDeflatedZeros[] = {
    0x78, 0xda, 0xed, 0xc1, 0x01, 0x01, 0x00, 0x00, 0x00, 0x80, 0x90, 0xfe, 0xaf, 0xee,
    0x08, 0x0a, 0x00, 0x00, 0x00, 0x00, 0x00, 0x00, 0x00, 0x00, 0x00, 0x00, 0x00, 0x00,
    0x00, 0x00, 0x00, 0x00, 0x00, 0x00, 0x00, 0x00, 0x00, 0x00, 0x00, 0x00, 0x00, 0x00,
    0x00, 0x00, 0x00, 0x00, 0x00, 0x00, 0x00, 0x00, 0x00, 0x00, 0x00, 0x00, 0x00, 0x00,
    0x00, 0x00, 0x00, 0x00, 0x00, 0x00, 0x00, 0x00, 0x00, 0x00, 0x00, 0x00, 0x00, 0x00,
    0x00, 0x00, 0x00, 0x00, 0x00, 0x00, 0x00, 0x00, 0x00, 0x6a, 0x00, 0x0f, 0x00, 0x01};

struct DatasetPlan {
  std::string name;                 // relative to the location
  Base base = Base::kF64;
  std::vector<hsize_t> dims;        // the valid shape
  bool extendible = true;           // first axis unlimited in the valid file (chunked sets)
  uint8_t type = 0, shape = 0, layout = 0, values = 0;
  // Valid values of element `i` (C order) of the valid shape; a value variant is applied
  // on top. Only the first elements that fit kMaxWriteBytes are asked for.
  std::function<double(uint64_t i)> value;
  uint64_t seed = 1;
};

inline uint64_t SafeProduct(const std::vector<hsize_t>& dims, uint64_t cap) {
  uint64_t p = 1;
  for (hsize_t d : dims) {
    if (d == 0) return 0;
    if (p > cap / d) return cap + 1;
    p *= d;
  }
  return p;
}

// Creates the dataset (or nothing if HDF5 refuses the combination) and writes its first
// elements. Returns false if it could not be created. Layouts (DatasetPlan::layout):
//   0 chunked (1024 rows), shuffle + deflate, written    7 as 0 plus fletcher32
//   1 contiguous, written                                 8 chunked, scale-offset filter
//   2 chunked, no chunk written (reads give the fill)     9 as 0, half written, fill NaN/−1
//   3 contiguous, never written                          10 external storage: /dev/zero
//   4 compact, written                                   11 virtual dataset mapping itself
//   5 one chunk of up to 4 GiB, not written              12 chunked, n-bit filter
//   6 chunks of one element, written                     13 chunk of up to 4 GiB, deflate,
//  14 1 MiB chunk, deflate, first chunk = 84 bytes          first chunk = 84 bytes that
//     that inflate to 64 KiB                                 inflate to 64 KiB
inline bool CreateDataset(hid_t loc, const DatasetPlan& p) {
  bool scalar = false, null = false;
  std::vector<hsize_t> dims = ShapeDims(p.dims, p.shape, &scalar, &null);
  const int rank = static_cast<int>(dims.size());
  Id type = FileType(p.base, p.type);
  if (!type.ok()) return false;
  const size_t type_size = H5Tget_size(type.get());
  const int layout = p.layout % kNumLayoutVariants;
  const bool chunked = !scalar && !null && rank > 0 &&
                       layout != 1 && layout != 3 && layout != 4 && layout != 10 && layout != 11;

  std::vector<hsize_t> maxdims = dims;
  if (chunked && p.extendible) maxdims[0] = H5S_UNLIMITED;
  Id space = Space(null ? H5Screate(H5S_NULL)
                        : scalar ? H5Screate(H5S_SCALAR)
                                 : H5Screate_simple(rank, dims.data(),
                                                    chunked ? maxdims.data() : nullptr));
  if (!space.ok()) return false;

  Id dcpl = Plist(H5Pcreate(H5P_DATASET_CREATE));
  H5Pset_obj_track_times(dcpl.get(), 0);
  // Elements a written prefix may hold (rows of the first axis that fit the budget).
  uint64_t row_elems = 1;
  for (int i = 1; i < rank; ++i) row_elems = SafeProduct({row_elems, dims[i]}, UINT64_MAX / 2);
  const uint64_t budget_elems = kMaxWriteBytes / std::max<size_t>(type_size, 1);
  uint64_t write_rows = 0;
  if (rank > 0 && row_elems > 0 && row_elems <= budget_elems)
    write_rows = std::min<uint64_t>(dims[0], budget_elems / row_elems);
  bool write = layout != 2 && layout != 3 && layout != 5 && layout != 10 && layout != 11 &&
               layout != 13 && layout != 14;
  // libhdf5 1.10.8 itself crashes (H5B_find, SIGSEGV) writing to a chunked dataset with
  // an axis 2^62 long (H5Dwrite and H5Dwrite_chunk), so such extents are only declared.
  bool absurd = false;
  for (hsize_t d : dims) absurd = absurd || d >= (hsize_t{1} << 40);
  if (absurd) write = false;

  if (chunked) {
    std::vector<hsize_t> chunk = dims;
    if (layout == 5 || layout == 13) {  // one giant chunk: as many rows as fit 4 GiB
      const uint64_t row_bytes = SafeProduct({row_elems, type_size}, UINT64_MAX / 2);
      chunk[0] = std::max<uint64_t>(1, ((uint64_t{1} << 32) - 1) / std::max<uint64_t>(row_bytes, 1));
    } else if (layout == 14) {  // a 1 MiB chunk
      const uint64_t row_bytes = SafeProduct({row_elems, type_size}, UINT64_MAX / 2);
      chunk[0] = std::max<uint64_t>(1, (uint64_t{1} << 20) / std::max<uint64_t>(row_bytes, 1));
    } else if (layout == 6) {
      std::fill(chunk.begin(), chunk.end(), 1);
      if (SafeProduct(dims, 4096) > 4096) write = false;  // too many chunks to write
    } else {
      chunk[0] = 1024;  // the writer's default chunk_rows
    }
    for (hsize_t& c : chunk) c = std::max<hsize_t>(c, 1);
    // Keep chunks under 4 GiB (HDF5's limit) and, except the giant one, under 1 MiB.
    const uint64_t limit =
        layout == 5 || layout == 13 ? (uint64_t{1} << 32) - 1 : uint64_t{1} << 20;
    for (int guard = 0; guard < 256; ++guard) {
      if (SafeProduct({SafeProduct(chunk, UINT64_MAX / 16), type_size}, UINT64_MAX / 2) <= limit)
        break;
      auto big = std::max_element(chunk.begin(), chunk.end());
      *big = std::max<hsize_t>(1, *big / 2);
    }
    // Fixed-size axes cannot have chunks larger than the axis.
    for (int i = 0; i < rank; ++i) {
      if (maxdims[i] != H5S_UNLIMITED && dims[i] > 0) chunk[i] = std::min(chunk[i], dims[i]);
    }
    H5Pset_chunk(dcpl.get(), rank, chunk.data());
    if (layout == 0 || layout == 7 || layout == 9) H5Pset_shuffle(dcpl.get());
    if (layout == 0 || layout == 7 || layout == 9) H5Pset_deflate(dcpl.get(), 4);
    if (layout == 7) H5Pset_fletcher32(dcpl.get());
    if (layout == 8) {
      if (H5Tget_class(type.get()) == H5T_INTEGER) H5Pset_scaleoffset(dcpl.get(), H5Z_SO_INT, 0);
      else H5Pset_scaleoffset(dcpl.get(), H5Z_SO_FLOAT_DSCALE, 3);
    }
    if (layout == 12) H5Pset_nbit(dcpl.get());
    if (layout == 13 || layout == 14) H5Pset_deflate(dcpl.get(), 9);
  } else if (layout == 4) {
    if (SafeProduct(dims, 1 << 15) * type_size > (1 << 15)) return false;
    H5Pset_layout(dcpl.get(), H5D_COMPACT);
  } else if (layout == 10 && !scalar && !null) {
    // Raw data "stored" in another file: /dev/zero reads as zeros, whatever the size.
    H5Pset_external(dcpl.get(), "/dev/zero", 0, H5F_UNLIMITED);
  }
  if (layout == 9 || (!write && (p.values % kNumValueVariants) == 1)) {
    // A fill value for the unwritten part: NaN for floats, −1 otherwise.
    if (H5Tget_class(type.get()) == H5T_FLOAT) {
      const double fill = kNaN;
      H5Pset_fill_value(dcpl.get(), H5T_NATIVE_DOUBLE, &fill);
    } else if (H5Tget_class(type.get()) == H5T_INTEGER) {
      const int64_t fill = -1;
      H5Pset_fill_value(dcpl.get(), H5T_NATIVE_INT64, &fill);
    }
  }
  if (layout == 11 && !scalar && !null) {  // a virtual dataset whose source is itself
    Id src = Space(H5Screate_simple(rank, dims.data(), nullptr));
    if (src.ok()) H5Pset_virtual(dcpl.get(), space.get(), ".", p.name.c_str(), src.get());
  }

  Id ds(H5Dcreate2(loc, p.name.c_str(), type.get(), space.get(), H5P_DEFAULT, dcpl.get(),
                   H5P_DEFAULT),
        H5Dclose);
  if (!ds.ok()) {
    // The combination is impossible (e.g. a filter for this type): fall back to the
    // default layout so the dataset still exists with the chosen type and shape.
    H5Eclear2(H5E_DEFAULT);
    ds = Id(H5Dcreate2(loc, p.name.c_str(), type.get(), space.get(), H5P_DEFAULT, H5P_DEFAULT,
                       H5P_DEFAULT),
            H5Dclose);
    if (!ds.ok()) return false;
  }
  // Only for extendible, non-empty datasets of plain numbers: libhdf5 1.10.8's
  // H5Dwrite_chunk crashes (SIGSEGV in H5B_find / H5FA via H5F__accum_read) instead of
  // failing for a chunk outside an empty extent, for vlen / reference types and for some
  // fixed-size datasets (whose chunks cannot exceed the extent anyway).
  const H5T_class_t type_class = H5Tget_class(type.get());
  const bool direct_ok = p.extendible && !absurd && rank > 0 && dims[0] > 0 &&
                         (type_class == H5T_FLOAT || type_class == H5T_INTEGER);
  if ((layout == 13 || layout == 14) && chunked && direct_ok) {
    // The first chunk, written directly: 84 bytes that inflate to 64 KiB.
    const std::vector<hsize_t> origin(static_cast<size_t>(rank), 0);
    H5Dwrite_chunk(ds.get(), H5P_DEFAULT, 0, origin.data(), sizeof(kDeflatedZeros),
                   kDeflatedZeros);
    H5Eclear2(H5E_DEFAULT);
  }
  if (!write || null) return true;
  if (layout == 9) write_rows = (write_rows + 1) / 2;  // half written, the rest is fill
  const bool whole = rank == 0 || write_rows == dims[0];
  // Writing part of a contiguous dataset allocates all of it in the file.
  if (!chunked && !whole) return true;

  const uint64_t count = rank == 0 ? 1 : write_rows * row_elems;
  if (count == 0 || count * type_size > kMaxWriteBytes) return true;
  std::vector<double> v(count);
  // Values follow the valid shape's element order; for other shapes they are just numbers.
  for (uint64_t i = 0; i < count; ++i) v[i] = p.value ? p.value(i) : 0.0;
  Rng rng(p.seed);
  const H5T_class_t cls = H5Tget_class(type.get());
  ApplyValueVariant(v, cls == H5T_FLOAT, p.values, rng);

  Id file_space = Space(H5Dget_space(ds.get()));
  Id mem_space;
  if (rank > 0 && !whole) {
    std::vector<hsize_t> start(rank, 0), cnt = dims;
    cnt[0] = write_rows;
    H5Sselect_hyperslab(file_space.get(), H5S_SELECT_SET, start.data(), nullptr, cnt.data(),
                        nullptr);
    mem_space = Space(H5Screate_simple(rank, cnt.data(), nullptr));
  } else {
    mem_space = Space(H5Scopy(file_space.get()));
  }
  if (cls == H5T_FLOAT) {
    H5Dwrite(ds.get(), H5T_NATIVE_DOUBLE, mem_space.get(), file_space.get(), H5P_DEFAULT,
             v.data());
  } else if (cls == H5T_INTEGER) {
    std::vector<int64_t> w(count);
    for (uint64_t i = 0; i < count; ++i) {
      const double x = v[i];
      w[i] = !(x == x) ? 0 : x >= 9.2e18 ? INT64_MAX : x <= -9.2e18 ? INT64_MIN
                                                                     : static_cast<int64_t>(x);
    }
    H5Dwrite(ds.get(), H5T_NATIVE_INT64, mem_space.get(), file_space.get(), H5P_DEFAULT,
             w.data());
  } else if (cls == H5T_ENUM || cls == H5T_OPAQUE || cls == H5T_BITFIELD) {
    // Raw bytes in the file type itself: any value, labelled or not, reaches the file.
    const std::vector<uint8_t> raw = RawBytes(v, type_size);
    H5Dwrite(ds.get(), type.get(), mem_space.get(), file_space.get(), H5P_DEFAULT, raw.data());
  }
  H5Eclear2(H5E_DEFAULT);
  return true;
}

// ---------------------------------------------------------------------------------------
// Attributes

inline constexpr int kNumNumberAttrVariants = 16;
inline constexpr int kNumStringAttrVariants = 16;

inline void PutAttr(hid_t loc, const char* name, hid_t type, hid_t space, hid_t mem,
                    const void* data) {
  if (H5Aexists(loc, name) > 0) H5Adelete(loc, name);
  Id a(H5Acreate2(loc, name, type, space, H5P_DEFAULT, H5P_DEFAULT), H5Aclose);
  if (a.ok() && data != nullptr) H5Awrite(a.get(), mem, data);
  H5Eclear2(H5E_DEFAULT);
}

inline void PutScalar(hid_t loc, const char* name, hid_t type, hid_t mem, const void* data) {
  Id s = Space(H5Screate(H5S_SCALAR));
  PutAttr(loc, name, type, s.get(), mem, data);
}

inline Id FixedString(size_t size, H5T_cset_t cset = H5T_CSET_UTF8,
                      H5T_str_t pad = H5T_STR_NULLPAD) {
  Id t = Type(H5Tcopy(H5T_C_S1));
  H5Tset_size(t.get(), std::max<size_t>(size, 1));
  H5Tset_strpad(t.get(), pad);
  H5Tset_cset(t.get(), cset);
  return t;
}

inline void PutString(hid_t loc, const char* name, const std::string& value) {
  Id t = FixedString(value.size());
  std::string buf = value;
  buf.resize(std::max<size_t>(value.size(), 1), '\0');
  PutScalar(loc, name, t.get(), t.get(), buf.data());
}

// A number attribute. `file_type` is the valid type (e.g. H5T_STD_I32LE, H5T_IEEE_F64LE,
// H5T_STD_U64LE); variant 0 writes it with `value`. Others: missing, a string, two values,
// another width, another class, null or empty dataspaces, overflowing, NaN, −Inf,
// big-endian, compound, variable-length string, a (1, 1) dataspace.
inline void NumberAttr(hid_t loc, const char* name, hid_t file_type, double value,
                       uint8_t variant) {
  const bool is_float = H5Tget_class(file_type) == H5T_FLOAT;
  const double v1[2] = {value, value};
  const int64_t as_int = !(value == value) ? 0 : value >= 9.2e18 ? INT64_MAX
                         : value <= -9.2e18 ? INT64_MIN : static_cast<int64_t>(value);
  const int64_t i1[2] = {as_int, as_int};
  const hid_t mem = is_float ? H5T_NATIVE_DOUBLE : H5T_NATIVE_INT64;
  const void* data = is_float ? static_cast<const void*>(v1) : static_cast<const void*>(i1);
  switch (variant % kNumNumberAttrVariants) {
    case 0: PutScalar(loc, name, file_type, mem, data); break;
    case 1: break;  // missing
    case 2: PutString(loc, name, "2"); break;
    case 3: {
      const hsize_t two = 2;
      Id s = Space(H5Screate_simple(1, &two, nullptr));
      PutAttr(loc, name, file_type, s.get(), mem, data);
      break;
    }
    case 4: PutScalar(loc, name, is_float ? H5T_IEEE_F32LE : H5T_STD_I64LE, mem, data); break;
    case 5: PutScalar(loc, name, is_float ? H5T_STD_I32LE : H5T_STD_U8LE, mem, data); break;
    case 6:
      if (is_float) PutString(loc, name, "0.1");
      else PutScalar(loc, name, H5T_IEEE_F64LE, H5T_NATIVE_DOUBLE, v1);
      break;
    case 7: {
      Id s = Space(H5Screate(H5S_NULL));
      PutAttr(loc, name, file_type, s.get(), mem, nullptr);
      break;
    }
    case 8:
      if (is_float) {
        const double nan = kNaN;
        PutScalar(loc, name, file_type, H5T_NATIVE_DOUBLE, &nan);
      } else {
        const int64_t big = int64_t{1} << 40;
        PutScalar(loc, name, H5T_STD_I64LE, H5T_NATIVE_INT64, &big);
      }
      break;
    case 9:
      if (is_float) {
        const double ninf = -kInf;
        PutScalar(loc, name, file_type, H5T_NATIVE_DOUBLE, &ninf);
      } else {
        const int64_t m1 = -1;
        PutScalar(loc, name, H5T_STD_I8LE, H5T_NATIVE_INT64, &m1);
      }
      break;
    case 10:
      PutScalar(loc, name,
                is_float ? H5T_IEEE_F64BE : H5Tget_size(file_type) == 8 ? H5T_STD_U64BE
                                                                         : H5T_STD_I32BE,
                mem, data);
      break;
    case 11: {
      Id c = Type(H5Tcreate(H5T_COMPOUND, 8));
      H5Tinsert(c.get(), "v", 0, is_float ? H5T_NATIVE_DOUBLE : H5T_NATIVE_INT64);
      PutScalar(loc, name, c.get(), c.get(), data);
      break;
    }
    case 12:
      if (is_float) {
        const double huge = 1e308;
        PutScalar(loc, name, file_type, H5T_NATIVE_DOUBLE, &huge);
      } else {
        const int64_t lowest = INT64_MIN;
        PutScalar(loc, name, H5T_STD_I64LE, H5T_NATIVE_INT64, &lowest);
      }
      break;
    case 13: {
      Id t = Type(H5Tcopy(H5T_C_S1));
      H5Tset_size(t.get(), H5T_VARIABLE);
      const char* text = "1";
      PutScalar(loc, name, t.get(), t.get(), &text);
      break;
    }
    case 14: {
      const hsize_t zero = 0;
      Id s = Space(H5Screate_simple(1, &zero, nullptr));
      PutAttr(loc, name, file_type, s.get(), mem, nullptr);
      break;
    }
    default: {
      const hsize_t one[2] = {1, 1};
      Id s = Space(H5Screate_simple(2, one, nullptr));
      PutAttr(loc, name, file_type, s.get(), mem, data);
      break;
    }
  }
}

// A string attribute. Variant 0 writes `value` as the writers do (fixed length, UTF-8,
// NUL-padded). Others: missing, an integer, an array of 3 strings, variable-length (scalar
// and an array of 2), bytes that are not UTF-8, ASCII space-padded, empty, null and empty
// dataspaces, 60 000 characters, NUL-terminated, (1, 1), a 4 GiB string type with no data.
inline void StringAttr(hid_t loc, const char* name, const std::string& value, uint8_t variant) {
  const size_t len = std::max<size_t>(value.size(), 1);
  switch (variant % kNumStringAttrVariants) {
    case 0: PutString(loc, name, value); break;
    case 1: break;
    case 2: {
      const int32_t one = 1;
      PutScalar(loc, name, H5T_STD_I32LE, H5T_NATIVE_INT32, &one);
      break;
    }
    case 3: {
      Id t = FixedString(len);
      const hsize_t three = 3;
      Id s = Space(H5Screate_simple(1, &three, nullptr));
      std::string buf;
      for (int i = 0; i < 3; ++i) {
        std::string one = value;
        one.resize(len, '\0');
        buf += one;
      }
      PutAttr(loc, name, t.get(), s.get(), t.get(), buf.data());
      break;
    }
    case 4:
    case 5: {
      Id t = Type(H5Tcopy(H5T_C_S1));
      H5Tset_size(t.get(), H5T_VARIABLE);
      H5Tset_cset(t.get(), H5T_CSET_UTF8);
      const char* texts[2] = {value.c_str(), "second"};
      const hsize_t two = 2;
      Id s = Space(variant % kNumStringAttrVariants == 4 ? H5Screate(H5S_SCALAR)
                                                         : H5Screate_simple(1, &two, nullptr));
      PutAttr(loc, name, t.get(), s.get(), t.get(), texts);
      break;
    }
    case 6: PutString(loc, name, value + "\xff\xfe\x80 not utf-8 \xc3"); break;
    case 7: {
      Id t = FixedString(len, H5T_CSET_ASCII, H5T_STR_SPACEPAD);
      std::string buf = value;
      buf.resize(len, ' ');
      PutScalar(loc, name, t.get(), t.get(), buf.data());
      break;
    }
    case 8: PutString(loc, name, ""); break;
    case 9: {
      Id t = FixedString(len);
      Id s = Space(H5Screate(H5S_NULL));
      PutAttr(loc, name, t.get(), s.get(), t.get(), nullptr);
      break;
    }
    case 10: PutString(loc, name, value + std::string(60000, 'x')); break;
    case 11: {
      Id t = FixedString(len, H5T_CSET_UTF8, H5T_STR_NULLTERM);
      std::string buf = value;
      buf.resize(len, '\0');
      PutScalar(loc, name, t.get(), t.get(), buf.data());
      break;
    }
    case 12: {
      Id t = FixedString(len);
      const hsize_t one[2] = {1, 1};
      Id s = Space(H5Screate_simple(2, one, nullptr));
      std::string buf = value;
      buf.resize(len, '\0');
      PutAttr(loc, name, t.get(), s.get(), t.get(), buf.data());
      break;
    }
    case 13: {
      Id t = FixedString(len);
      const hsize_t zero = 0;
      Id s = Space(H5Screate_simple(1, &zero, nullptr));
      PutAttr(loc, name, t.get(), s.get(), t.get(), nullptr);
      break;
    }
    case 14: {
      Id t = Type(H5Tcopy(H5T_C_S1));
      H5Tset_size(t.get(), H5T_VARIABLE);
      Id s = Space(H5Screate(H5S_NULL));
      PutAttr(loc, name, t.get(), s.get(), t.get(), nullptr);
      break;
    }
    default: {  // the type says 4 GiB per string; there is no data (null dataspace)
      Id t = FixedString(0xFFFFFFF0u);
      Id s = Space(H5Screate(H5S_NULL));
      PutAttr(loc, name, t.get(), s.get(), t.get(), nullptr);
      break;
    }
  }
}

// ---------------------------------------------------------------------------------------
// Files

// Says which HDF5 objects are still open ("" if none) and, with `close`, closes them. The
// fuzz targets call it after building a file (without closing: when libhdf5's H5Fclose has
// failed on an odd recipe, the half-closed file crashes any later H5Fclose or H5Iget_name)
// and after the readers ran (then anything open is a reader's leak).
inline std::string OpenObjects(bool close) {
  const ssize_t n = H5Fget_obj_count(H5F_OBJ_ALL, H5F_OBJ_ALL);
  if (n <= 0) return "";
  std::vector<hid_t> ids(static_cast<size_t>(n));
  const ssize_t got = H5Fget_obj_ids(H5F_OBJ_ALL, H5F_OBJ_ALL, static_cast<size_t>(n), ids.data());
  std::string what;
  for (ssize_t i = 0; i < got; ++i) {
    const hid_t id = ids[static_cast<size_t>(i)];
    const H5I_type_t type = H5Iget_type(id);
    char name[512] = "";
    if (type != H5I_FILE) H5Iget_name(id, name, sizeof(name));  // crashes on a half-closed file
    what += std::string(what.empty() ? "" : ", ") +
            (type == H5I_FILE ? "file" : type == H5I_GROUP ? "group" : type == H5I_DATASET ? "dataset"
             : type == H5I_ATTR ? "attribute" : type == H5I_DATATYPE ? "datatype" : "object") +
            " '" + name + "'";
  }
  if (!close) return what;
  for (ssize_t i = 0; i < got; ++i) {
    const hid_t id = ids[static_cast<size_t>(i)];
    if (H5Iget_type(id) != H5I_FILE) H5Idec_ref(id);
  }
  for (ssize_t i = 0; i < got; ++i) {
    const hid_t id = ids[static_cast<size_t>(i)];
    if (H5Iis_valid(id) > 0 && H5Iget_type(id) == H5I_FILE) H5Fclose(id);
  }
  H5Eclear2(H5E_DEFAULT);
  return what;
}

// libver bounds: 0 = the project's (1.8 objects), 1 = HDF5's default (earliest), 2 = 1.10
// objects (other chunk indexes: fixed and extensible arrays, v2 B-trees).
// `format` bits: 1 = a 512-byte user block before the HDF5 data, 2 = 4-byte addresses and
// lengths, 4 = B-trees of small order (deep chunk and group indexes).
inline Id CreateFile(const std::string& path, uint8_t libver, uint8_t format = 0) {
  Id fcpl = Plist(H5Pcreate(H5P_FILE_CREATE));
  H5Pset_obj_track_times(fcpl.get(), 0);
  if (format & 1) H5Pset_userblock(fcpl.get(), 512);
  if (format & 2) H5Pset_sizes(fcpl.get(), 4, 4);
  if (format & 4) {
    H5Pset_sym_k(fcpl.get(), 1, 1);
    H5Pset_istore_k(fcpl.get(), 2);  // 1 makes H5Fclose fail on array-typed chunks (1.10.8)
  }
  Id fapl = Plist(H5Pcreate(H5P_FILE_ACCESS));
  switch (libver % 3) {
    case 0: H5Pset_libver_bounds(fapl.get(), H5F_LIBVER_V18, H5F_LIBVER_LATEST); break;
    case 1: break;
    default: H5Pset_libver_bounds(fapl.get(), H5F_LIBVER_LATEST, H5F_LIBVER_LATEST); break;
  }
  H5Pset_fclose_degree(fapl.get(), H5F_CLOSE_STRONG);
  return Id(H5Fcreate(path.c_str(), H5F_ACC_TRUNC, fcpl.get(), fapl.get()), H5Fclose);
}

// Creates every missing group on the way to `path` ("/a/b/c"); returns the last one.
inline Id MakeGroups(hid_t file, const std::string& path) {
  Id g(H5Gopen2(file, "/", H5P_DEFAULT), H5Gclose);
  size_t begin = 1;
  while (begin < path.size()) {
    size_t end = path.find('/', begin);
    if (end == std::string::npos) end = path.size();
    const std::string name = path.substr(begin, end - begin);
    if (!name.empty()) {
      Id next(H5Lexists(g.get(), name.c_str(), H5P_DEFAULT) > 0
                  ? H5Gopen2(g.get(), name.c_str(), H5P_DEFAULT)
                  : H5Gcreate2(g.get(), name.c_str(), H5P_DEFAULT, H5P_DEFAULT, H5P_DEFAULT),
              H5Gclose);
      if (!next.ok()) break;
      g = std::move(next);
    }
    begin = end + 1;
  }
  H5Eclear2(H5E_DEFAULT);
  return g;
}

// Truncates and overwrites bytes of a finished file: keep = truncate / 65536 of it (0 =
// all), then `count` bytes from `at` (mod size) set to `value`.
inline void Damage(const std::string& path, uint16_t truncate, uint32_t at, uint8_t value,
                   uint8_t count) {
  if (truncate == 0 && count == 0) return;
  // In place: a recipe file may be sparse and large.
  const int fd = open(path.c_str(), O_RDWR | O_CLOEXEC);
  if (fd < 0) return;
  struct stat st {};
  fstat(fd, &st);
  auto size = static_cast<uint64_t>(st.st_size);
  if (truncate != 0) {
    size = size * truncate / 65536;
    if (ftruncate(fd, static_cast<off_t>(size)) != 0) size = static_cast<uint64_t>(st.st_size);
  }
  for (uint8_t i = 0; i < count && size > 0; ++i) {
    ssize_t ignored = pwrite(fd, &value, 1, static_cast<off_t>((uint64_t{at} + i) % size));
    (void)ignored;
  }
  close(fd);
}

}  // namespace endocp::fuzz::h5b

namespace endocp::fuzz {

// One libFuzzer input of the two HDF5 targets, turned into the file it describes.
struct Hdf5Input {
  bool usable = false;   // false: libhdf5 could not close the built file; skip the input
  std::string path;      // the file to read
  std::string group;     // where the recipe put the object ("/" for raw and patch input)
};

// The three input modes of docs/fuzzing.md (the first byte mod 3): 0, the rest is a recipe,
// which build(path, body, size) turns into a file and returns its group; 1, the rest is the
// file; 2, the rest truncates and pokes the bytes of valid(), the recipe-0 file. Files are
// `stem`.h5 in the scratch directory, renamed when libhdf5 leaves one open.
template <class Build, class Valid>
Hdf5Input MakeHdf5Input(const std::string& stem, const uint8_t* data, size_t size, Build build,
                        Valid valid) {
  static Scratch scratch;
  static int generation = 0;  // bumped when a built file stays open inside libhdf5
  H5Eset_auto2(H5E_DEFAULT, nullptr, nullptr);
  Hdf5Input in;
  in.path = scratch.File(stem + (generation == 0 ? "" : std::to_string(generation)), ".h5");
  in.group = "/";
  const uint8_t mode = size > 0 ? data[0] % 3 : 0;
  const uint8_t* body = size > 0 ? data + 1 : data;
  const size_t body_size = size > 0 ? size - 1 : 0;
  if (mode == 0) {
    in.group = build(in.path, body, body_size);
  } else if (mode == 1) {
    WriteBytes(in.path, body, body_size);
  } else {
    static const std::vector<uint8_t> valid_bytes = [&] {
      const std::string path = scratch.File("valid", ".h5");
      valid(path);
      return ReadBytes(path);
    }();
    std::vector<uint8_t> bytes = valid_bytes;
    ByteReader reader(body, body_size);
    uint16_t keep = 0;
    reader.Field(keep);
    for (size_t at = 2; at + 4 <= body_size; at += 4) {
      const uint32_t pos = static_cast<uint32_t>(body[at]) |
                           static_cast<uint32_t>(body[at + 1]) << 8 |
                           static_cast<uint32_t>(body[at + 2]) << 16;
      bytes[pos % bytes.size()] = body[at + 3];
    }
    if (keep != 0) bytes.resize(bytes.size() * keep / 65536);
    WriteBytes(in.path, bytes.data(), bytes.size());
  }
  if (!h5b::OpenObjects(false).empty()) {
    // libhdf5 failed to close the file it built (not a reader's doing): skip this input and
    // build the next one under another name, since this one stays open inside HDF5.
    if (Verbose()) std::fprintf(stderr, "  (the recipe's file could not be closed; skipped)\n");
    ++generation;
    return in;
  }
  MaybeSave(in.path);
  in.usable = true;
  return in;
}

}  // namespace endocp::fuzz
