// Internal to engine's HDF5 files: error checks that name the file and object; group paths.
// Include it only from the engine .cpp files that call HDF5: it pulls in <hdf5.h>.
#pragma once

#include <hdf5.h>

#include <cstdlib>
#include <stdexcept>
#include <string>

#include <fmt/format.h>

#include "common/atomic_file.h"
#include "common/hdf5_handle.h"

namespace endocp::h5_detail {

using h5::Handle;
using h5::QuietHdf5;
using h5::TakeHdf5Error;

// `what` names the object, e.g. "dataset '/state'".
// A chunk that fails its checksum is h5::DamagedData "<file>: <what>: checksum mismatch …".
// A failure whose cause libhdf5 reports as a refused write ("errno = 28", ...) becomes a
// WriteFailure in plain words; anything else keeps HDF5's own innermost message.
[[noreturn]] inline void ThrowHdf5(const std::string& file, const std::string& what,
                                   const char* op) {
  const std::string detail = TakeHdf5Error();
  h5::ThrowIfDamaged(file, what, detail);
  const size_t at = detail.find("errno = ");
  if (at != std::string::npos) {
    const std::string plain = DescribeWriteErrno(std::atoi(detail.c_str() + at + 8));
    if (!plain.empty())
      throw WriteFailure(fmt::format("cannot write '{}' ({}, {}): {}", file, what, op, plain));
  }
  throw std::runtime_error(fmt::format("{}: {}: {} failed: {}", file, what, op, detail));
}

inline hid_t CheckId(hid_t id, const std::string& file, const std::string& what, const char* op) {
  if (id < 0) ThrowHdf5(file, what, op);
  return id;
}

inline void CheckOk(herr_t rc, const std::string& file, const std::string& what, const char* op) {
  if (rc < 0) ThrowHdf5(file, what, op);
}

inline std::string DatasetWhat(const std::string& full_name) {
  return fmt::format("dataset '{}'", full_name);
}

// "/" + "state" -> "/state"; "/train" + "state" -> "/train/state".
inline std::string JoinPath(const std::string& group, const std::string& name) {
  return group == "/" ? "/" + name : group + "/" + name;
}

// "train/" -> "/train"; "" -> "/".
inline std::string NormalizeGroup(const std::string& group) {
  std::string g = group.empty() || group[0] != '/' ? "/" + group : group;
  while (g.size() > 1 && g.back() == '/') g.pop_back();
  return g;
}

}  // namespace endocp::h5_detail
