// RAII ownership of HDF5 identifiers and HDF5 error-stack helpers, shared by every file
// that reads or writes HDF5 (the LSTM model files here, the episode sets in engine/).
// It lives in the lowest library that uses HDF5; engine links predictors, so the DAG holds.
// Include it only from .cpp files: it pulls in <hdf5.h>.
#pragma once

#include <hdf5.h>

#include <string>
#include <utility>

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

// The innermost entry of the error stack (where the library detected the problem, e.g. the
// errno text), which says more than the API-level message; clears the stack.
inline std::string TakeHdf5Error() {
  std::string message;
  H5Ewalk2(
      H5E_DEFAULT, H5E_WALK_UPWARD,
      [](unsigned n, const H5E_error2_t* err, void* data) -> herr_t {
        if (n == 0 && err->desc != nullptr) *static_cast<std::string*>(data) = err->desc;
        return 0;
      },
      &message);
  H5Eclear2(H5E_DEFAULT);
  return message.empty() ? std::string("unknown HDF5 error") : message;
}

}  // namespace endocp::h5
