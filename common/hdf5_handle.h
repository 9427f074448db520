// RAII ownership of HDF5 identifiers and HDF5 error-stack helpers, shared by every file
// that reads or writes HDF5 (the LSTM model files here, the episode sets in engine/).
// It lives in common/, below every library that uses HDF5.
// Include it only from .cpp files: it pulls in <hdf5.h>.
#pragma once

#include <hdf5.h>

#include <cstddef>
#include <cstdlib>
#include <stdexcept>
#include <string>
#include <utility>

#include "common/atomic_file.h"

namespace endocp::h5 {

using Closer = herr_t (*)(hid_t);

// Owns one HDF5 identifier. Close() reports the close result; the destructor cannot.
class Handle {
 public:
  Handle() = default;
  Handle(hid_t id, Closer closer) : id_(id), closer_(closer) {}
  Handle(Handle&& other) noexcept
      : id_(std::exchange(other.id_, H5I_INVALID_HID)), closer_(other.closer_) {}
  Handle& operator=(Handle&& other) noexcept {
    if (this != &other) {
      Close();
      id_ = std::exchange(other.id_, H5I_INVALID_HID);
      closer_ = other.closer_;
    }
    return *this;
  }
  Handle(const Handle&) = delete;
  Handle& operator=(const Handle&) = delete;
  ~Handle() { Close(); }

  hid_t get() const { return id_; }
  bool valid() const { return id_ >= 0; }
  herr_t Close() {
    herr_t rc = 0;
    if (id_ >= 0 && closer_ != nullptr) rc = closer_(id_);
    id_ = H5I_INVALID_HID;
    return rc;
  }

 private:
  hid_t id_ = H5I_INVALID_HID;
  Closer closer_ = nullptr;
};

// Automatic error printing is per thread in a thread-safe HDF5 build, so every entry point
// silences it for its calling thread and reports errors through exceptions instead.
inline void QuietHdf5() { H5Eset_auto2(H5E_DEFAULT, nullptr, nullptr); }

// What TakeHdf5Error returns when a chunk failed its Fletcher-32 check on read, and when
// metadata (an object header, with a compact dataset's values or an object's attributes
// and links in it) failed its checksum.
inline constexpr char kChecksumMismatch[] = "checksum mismatch (the file is damaged)";
inline constexpr char kMetadataChecksumMismatch[] =
    "metadata checksum mismatch (the file is damaged)";

using endocp::DamagedData;  // common/atomic_file.h

// The innermost entry of the error stack (where the library detected the problem, e.g. the
// errno text), which says more than the API-level message; kChecksumMismatch if any entry
// is the Fletcher-32 filter's ("data error detected by Fletcher32 checksum"). Clears the
// stack.
inline std::string TakeHdf5Error() {
  struct Found {
    std::string innermost;
    bool checksum = false;
    bool metadata = false;
  } found;
  H5Ewalk2(
      H5E_DEFAULT, H5E_WALK_UPWARD,
      [](unsigned n, const H5E_error2_t* err, void* data) -> herr_t {
        auto* f = static_cast<Found*>(data);
        if (err->desc == nullptr) return 0;
        if (n == 0) f->innermost = err->desc;
        const std::string desc = err->desc;
        if (desc.find("Fletcher32 checksum") != std::string::npos) f->checksum = true;
        if (desc.find("incorrect metadata checksum") != std::string::npos) f->metadata = true;
        return 0;
      },
      &found);
  H5Eclear2(H5E_DEFAULT);
  if (found.checksum) return kChecksumMismatch;
  if (found.metadata) return kMetadataChecksumMismatch;
  return found.innermost.empty() ? std::string("unknown HDF5 error") : found.innermost;
}

// Throws DamagedData "<file>: <what>: [metadata ]checksum mismatch ..." if `detail` (from
// TakeHdf5Error) is a checksum failure; does nothing otherwise.
inline void ThrowIfDamaged(const std::string& file, const std::string& what,
                           const std::string& detail) {
  if (detail == kChecksumMismatch || detail == kMetadataChecksumMismatch)
    throw DamagedData(file + ": " + what + ": " + detail);
}

// Keeps an object's attributes (and, for a group or the file's root, its links) in its
// object header instead of in a fractal heap: version-2 object headers carry a checksum
// that libhdf5 checks on every read, while a fractal heap's blocks carry none, so a flipped
// byte there changed an attribute's value or a dataset's name without an error. An
// attribute too large for a header message (64 KiB) still goes to dense storage: libhdf5
// moves it there itself. `cpl` is a file, group or dataset creation list. Returns false if
// HDF5 refused.
inline bool SetCompactMetadata(hid_t cpl, bool links) {
  constexpr unsigned kMaxCompact = 65535;  // the largest count libhdf5 accepts
  if (H5Pset_attr_phase_change(cpl, kMaxCompact, 0) < 0) return false;
  return !links || H5Pset_link_phase_change(cpl, kMaxCompact, 0) >= 0;
}

// The largest written-once dataset kept inside its object header (compact layout).
inline constexpr size_t kCompactDatasetBytes = size_t{16} << 10;

// Sets `dcpl` for a dataset of `dims` with elements of `element_bytes` that is written
// once, whole (scales, radii, run-file arrays, model weights), so that no byte of it lies
// where a damaged index could move it unnoticed:
//   - up to kCompactDatasetBytes: compact, its values inside the object header, which the
//     header's own checksum covers (no chunk index at all);
//   - larger: one chunk, shuffled and deflated (a chunk address that a flipped index byte
//     moves onto zeros or metadata then fails to inflate), with the Fletcher-32 filter when
//     `checksum`.
// An empty or scalar dataset stays contiguous (it stores nothing an index could lose).
// Returns false if HDF5 refused.
inline bool SetWrittenOnceLayout(hid_t dcpl, const hsize_t* dims, int rank, size_t element_bytes,
                                 bool checksum) {
  if (rank < 1) return true;
  size_t bytes = element_bytes;
  for (int i = 0; i < rank; ++i) {
    if (dims[i] == 0) return true;
    bytes *= static_cast<size_t>(dims[i]);
  }
  if (bytes <= kCompactDatasetBytes) return H5Pset_layout(dcpl, H5D_COMPACT) >= 0;
  constexpr unsigned kDeflateLevel = 4;
  return H5Pset_chunk(dcpl, rank, dims) >= 0 && H5Pset_shuffle(dcpl) >= 0 &&
         H5Pset_deflate(dcpl, kDeflateLevel) >= 0 && (!checksum || H5Pset_fletcher32(dcpl) >= 0);
}

// Throws for a failed HDF5 call `op` on object `what` (e.g. "dataset '/state'") of `file`.
// A failure whose cause libhdf5 reports as a refused write ("errno = 28", ...) becomes a
// WriteFailure in plain words, a chunk that fails its checksum a DamagedData
// "<file>: <what>: checksum mismatch ..."; anything else keeps HDF5's own innermost message.
[[noreturn]] inline void ThrowHdf5(const std::string& file, const std::string& what,
                                   const char* op) {
  const std::string detail = TakeHdf5Error();
  ThrowIfDamaged(file, what, detail);
  const size_t at = detail.find("errno = ");
  if (at != std::string::npos) {
    const std::string plain = DescribeWriteErrno(std::atoi(detail.c_str() + at + 8));
    if (!plain.empty())
      throw WriteFailure("cannot write '" + file + "' (" + what + ", " + op + "): " + plain);
  }
  throw std::runtime_error(file + ": " + what + ": " + op + " failed: " + detail);
}

// The longest string attribute a reader accepts (a config or a description is a few KB).
inline constexpr size_t kMaxStringAttributeBytes = size_t{1} << 24;

// Reads the string attribute `attr` into *value: one value (scalar, or a simple dataspace
// of one point), fixed-length (NUL- or space-padded, padding dropped) or variable-length
// (as h5py writes str), ASCII or UTF-8, at most kMaxStringAttributeBytes. Returns "" on
// success, else what was wrong in words that follow "expected a string, found ...".
inline std::string ReadStringAttribute(hid_t attr, std::string* value) {
  Handle type(H5Aget_type(attr), H5Tclose);
  Handle space(H5Aget_space(attr), H5Sclose);
  if (!type.valid() || !space.valid()) return "an unreadable type or dataspace";
  if (H5Tget_class(type.get()) != H5T_STRING) return "a value that is not a string";
  const H5S_class_t space_class = H5Sget_simple_extent_type(space.get());
  const hssize_t points = H5Sget_simple_extent_npoints(space.get());
  if (space_class == H5S_NULL || points != 1) {
    return "a dataspace of " + std::to_string(space_class == H5S_NULL ? 0 : points) +
           " strings (expected one)";
  }
  const H5T_cset_t cset = H5Tget_cset(type.get());
  if (cset != H5T_CSET_ASCII && cset != H5T_CSET_UTF8) return "a string of an unknown encoding";
  if (H5Tis_variable_str(type.get()) > 0) {
    // The memory type must have the file's encoding: HDF5 converts no string to another.
    Handle mem(H5Tcopy(H5T_C_S1), H5Tclose);
    char* text = nullptr;
    if (!mem.valid() || H5Tset_size(mem.get(), H5T_VARIABLE) < 0 ||
        H5Tset_cset(mem.get(), cset) < 0 || H5Aread(attr, mem.get(), &text) < 0) {
      return "a variable-length string that cannot be read (" + TakeHdf5Error() + ")";
    }
    const size_t length = text != nullptr ? std::char_traits<char>::length(text) : 0;
    if (length <= kMaxStringAttributeBytes) value->assign(text != nullptr ? text : "", length);
    H5free_memory(text);
    if (length > kMaxStringAttributeBytes) return "a string longer than 2^24 bytes";
    return "";
  }
  const size_t size = H5Tget_size(type.get());
  if (size == 0 || size > kMaxStringAttributeBytes) {
    return "a string type of " + std::to_string(size) + " bytes (at most 2^24)";
  }
  std::string buffer(size, '\0');
  if (H5Aread(attr, type.get(), buffer.data()) < 0) {
    return "a string that cannot be read (" + TakeHdf5Error() + ")";
  }
  size_t end = buffer.find('\0');
  if (end == std::string::npos) end = size;
  if (H5Tget_strpad(type.get()) == H5T_STR_SPACEPAD) {
    while (end > 0 && buffer[end - 1] == ' ') --end;
  }
  buffer.resize(end);
  *value = std::move(buffer);
  return "";
}

}  // namespace endocp::h5
