// Test helpers that damage HDF5 files on purpose: where a dataset's first chunk or an
// object's header is stored, and flipping one byte there. Needs the test linked to HDF5.
#pragma once

#include <hdf5.h>

#include <cstdint>
#include <filesystem>
#include <fstream>
#include <iterator>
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

// Where the version-1 B-tree of a chunked dataset keeps the key of the chunk stored at
// `chunk_address` (a dataset of rank `rank`): the file offset of the key's first byte, or
// 0 if no node holds it. A key is the chunk's stored size (4 bytes), its filter mask (4)
// and its first element (8 bytes per axis, and one more, always 0, for the element bytes);
// a node is "TREE", its type (1 = chunks), level, entry count (2), two sibling addresses,
// then key, child, key, child, …, key (HDF5 file format, "Version 1 B-trees").
inline uint64_t ChunkKeyOffset(const std::string& path, haddr_t chunk_address, int rank) {
  std::ifstream in(path, std::ios::binary);
  const std::string bytes{std::istreambuf_iterator<char>(in), std::istreambuf_iterator<char>()};
  const auto le = [&](size_t at, int n) {
    uint64_t v = 0;
    for (int i = n - 1; i >= 0; --i) v = (v << 8) | static_cast<unsigned char>(bytes[at + i]);
    return v;
  };
  const size_t key = 8 + 8 * static_cast<size_t>(rank + 1);
  for (size_t at = bytes.find("TREE"); at != std::string::npos; at = bytes.find("TREE", at + 1)) {
    if (at + 24 > bytes.size() || bytes[at + 4] != 1 || bytes[at + 5] != 0) continue;
    const uint64_t entries = le(at + 6, 2);
    for (uint64_t i = 0; i < entries; ++i) {
      const size_t k = at + 24 + i * (key + 8);
      if (k + key + 8 <= bytes.size() && le(k + key, 8) == chunk_address) return k;
    }
  }
  return 0;
}

// Overwrites `n` bytes at `at` with `value`'s little-endian bytes.
inline void WriteLe(const std::string& path, uint64_t at, uint64_t value, int n) {
  std::fstream io(path, std::ios::in | std::ios::out | std::ios::binary);
  io.seekp(static_cast<std::streamoff>(at));
  for (int i = 0; i < n; ++i) io.put(static_cast<char>((value >> (8 * i)) & 0xff));
}

// Where `text` first occurs in the file (npos if nowhere).
inline size_t FindInFile(const std::string& path, const std::string& text) {
  std::ifstream in(path, std::ios::binary);
  const std::string bytes{std::istreambuf_iterator<char>(in), std::istreambuf_iterator<char>()};
  return bytes.find(text);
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

// A copy of `src` with one byte flipped among the stored values of `dataset`, wherever they
// are: the middle of chunk 0 (or of the contiguous block), or, for a compact dataset, the
// middle of its values inside its object header (found there by their bytes).
inline std::string DamageData(const std::string& src, const std::string& dataset,
                              const std::string& copy) {
  std::filesystem::copy_file(src, copy, std::filesystem::copy_options::overwrite_existing);
  const hid_t f = H5Fopen(copy.c_str(), H5F_ACC_RDONLY, H5P_DEFAULT);
  const hid_t d = H5Dopen2(f, dataset.c_str(), H5P_DEFAULT);
  const hid_t p = H5Dget_create_plist(d);
  const bool compact = H5Pget_layout(p) == H5D_COMPACT;
  std::string values;
  if (compact) {
    const hid_t t = H5Dget_type(d), s = H5Dget_space(d);
    values.resize(H5Tget_size(t) * static_cast<size_t>(H5Sget_simple_extent_npoints(s)));
    H5Dread(d, t, H5S_ALL, H5S_ALL, H5P_DEFAULT, values.data());
    H5Tclose(t);
    H5Sclose(s);
  }
  H5Pclose(p);
  H5Dclose(d);
  H5Fclose(f);
  if (!compact) return DamageChunk(src, dataset, copy);
  std::ifstream in(copy, std::ios::binary);
  const std::string bytes{std::istreambuf_iterator<char>(in), std::istreambuf_iterator<char>()};
  const size_t at = bytes.find(values, HeaderAddress(copy, dataset));
  EXPECT_NE(at, std::string::npos) << dataset << ": its values are not in the file";
  if (at != std::string::npos) FlipByte(copy, at + values.size() / 2);
  return copy;
}

}  // namespace endocp::test
