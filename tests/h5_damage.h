// Test helpers that damage HDF5 files on purpose: where a dataset's first chunk or an
// object's header is stored, and flipping one byte there. Needs the test linked to HDF5.
#pragma once

#include <hdf5.h>

#include <cstdint>
#include <filesystem>
#include <fstream>
#include <string>

#include <gtest/gtest.h>

namespace endocp::test {

// Where chunk 0 of `dataset` (or its contiguous data) is stored in the file.
struct Extent {
  haddr_t address = HADDR_UNDEF;
  hsize_t size = 0;
};

inline Extent FirstChunk(const std::string& path, const std::string& dataset) {
  Extent e;
  const hid_t f = H5Fopen(path.c_str(), H5F_ACC_RDONLY, H5P_DEFAULT);
  const hid_t d = H5Dopen2(f, dataset.c_str(), H5P_DEFAULT);
  const hid_t p = H5Dget_create_plist(d);
  if (H5Pget_layout(p) == H5D_CHUNKED) {
    const hid_t s = H5Dget_space(d);
    hsize_t offset[8] = {};
    unsigned mask = 0;
    H5Dget_chunk_info(d, s, 0, offset, &mask, &e.address, &e.size);
    H5Sclose(s);
  } else {
    e.address = H5Dget_offset(d);
    e.size = H5Dget_storage_size(d);
  }
  H5Pclose(p);
  H5Dclose(d);
  H5Fclose(f);
  return e;
}

// The address of an object's header (metadata).
inline haddr_t HeaderAddress(const std::string& path, const std::string& object) {
  const hid_t f = H5Fopen(path.c_str(), H5F_ACC_RDONLY, H5P_DEFAULT);
  H5O_info_t info{};
  H5Oget_info_by_name2(f, object.c_str(), &info, H5O_INFO_BASIC, H5P_DEFAULT);
  H5Fclose(f);
  return info.addr;
}

inline void FlipByte(const std::string& path, uint64_t at) {
  std::fstream io(path, std::ios::in | std::ios::out | std::ios::binary);
  io.seekg(static_cast<std::streamoff>(at));
  char c = 0;
  io.get(c);
  io.seekp(static_cast<std::streamoff>(at));
  io.put(static_cast<char>(c ^ 0x10));
}

// A copy of `src` with one byte flipped in the middle of chunk 0 of `dataset`.
inline std::string DamageChunk(const std::string& src, const std::string& dataset,
                        const std::string& copy) {
  std::filesystem::copy_file(src, copy, std::filesystem::copy_options::overwrite_existing);
  const Extent e = FirstChunk(copy, dataset);
  EXPECT_NE(e.address, HADDR_UNDEF) << dataset;
  EXPECT_GT(e.size, 4u) << dataset;
  FlipByte(copy, e.address + e.size / 2);
  return copy;
}

}  // namespace endocp::test
