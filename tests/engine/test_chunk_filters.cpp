// ChunkEncoder against HDF5's own filter pipeline: the same data written through H5Dwrite
// with shuffle, deflate and Fletcher-32 is read back raw (H5Dread_chunk), and our bytes
// must equal HDF5's, for every element size, level, checksum setting and kind of data.
#include "engine/chunk_filters.h"

#include <gtest/gtest.h>

#include <cmath>
#include <cstdint>
#include <cstring>
#include <random>
#include <string>
#include <vector>

#if __has_include(<hdf5.h>)
#include <hdf5.h>
#else
#include <hdf5/serial/hdf5.h>
#endif

namespace endocp {
namespace {

hid_t TypeOfSize(size_t size) {
  switch (size) {
    case 1: return H5T_STD_U8LE;
    case 2: return H5T_STD_U16LE;
    case 4: return H5T_STD_U32LE;
    default: return H5T_STD_U64LE;
  }
}

struct Stored {
  std::vector<unsigned char> bytes;
  unsigned mask = 0xffffffffu;
};

// What HDF5 stores for `values` (whole elements) in a dataset of `rows` elements chunked by
// `chunk` (>= rows: one chunk, its tail beyond the extent left to HDF5's fill), in an
// in-memory file.
Stored HdfStores(const ChunkFilters& f, const std::vector<unsigned char>& values,
                 hsize_t chunk) {
  const hsize_t rows = values.size() / f.element_size;
  const hid_t fapl = H5Pcreate(H5P_FILE_ACCESS);
  H5Pset_fapl_core(fapl, 1 << 20, 0);
  const hid_t file = H5Fcreate("chunk_filters_reference.h5", H5F_ACC_TRUNC, H5P_DEFAULT, fapl);
  const hsize_t max = H5S_UNLIMITED;
  const hid_t space = H5Screate_simple(1, &rows, &max);
  const hid_t dcpl = H5Pcreate(H5P_DATASET_CREATE);
  H5Pset_chunk(dcpl, 1, &chunk);
  H5Pset_shuffle(dcpl);
  if (f.deflate_level > 0) H5Pset_deflate(dcpl, static_cast<unsigned>(f.deflate_level));
  if (f.fletcher32) H5Pset_fletcher32(dcpl);
  const hid_t type = TypeOfSize(f.element_size);
  const hid_t dset = H5Dcreate2(file, "d", type, space, H5P_DEFAULT, dcpl, H5P_DEFAULT);
  EXPECT_GE(H5Dwrite(dset, type, H5S_ALL, H5S_ALL, H5P_DEFAULT, values.data()), 0);
  H5Fflush(file, H5F_SCOPE_LOCAL);
  Stored s;
  const hsize_t origin = 0;
  hsize_t size = 0;
  EXPECT_GE(H5Dget_chunk_storage_size(dset, &origin, &size), 0);
  s.bytes.resize(size);
  EXPECT_GE(H5Dread_chunk(dset, H5P_DEFAULT, &origin, &s.mask, s.bytes.data()), 0);
  H5Dclose(dset);
  H5Pclose(dcpl);
  H5Sclose(space);
  H5Fclose(file);
  H5Pclose(fapl);
  return s;
}

// Slowly varying doubles (what trajectories look like), random bytes (incompressible),
// zeros, all-ones bytes (Fletcher's sums then sit at the 0 / 0xffff ambiguity).
std::vector<unsigned char> Data(const std::string& kind, size_t bytes) {
  std::vector<unsigned char> v(bytes, 0);
  std::mt19937_64 rng(17);
  if (kind == "smooth") {
    for (size_t i = 0; i + 8 <= bytes; i += 8) {
      const double x = std::sin(0.01 * static_cast<double>(i)) * 3.0 + 1e-3 * static_cast<double>(i);
      std::memcpy(&v[i], &x, 8);
    }
  } else if (kind == "random") {
    for (auto& b : v) b = static_cast<unsigned char>(rng());
  } else if (kind == "ones") {
    for (auto& b : v) b = 0xff;
  }
  return v;
}

TEST(ChunkFilters, EncodedChunksEqualHdf5sFilterOutput) {
  ChunkEncoder encoder;  // one encoder for every case: its reuse must not leak state
  std::vector<unsigned char> ours;
  int cases = 0;
  for (size_t element : {1, 2, 4, 8}) {
    for (int level : {0, 1, 4, 9}) {
      for (bool checksum : {true, false}) {
        for (const char* kind : {"smooth", "random", "zeros", "ones"}) {
          // 1023 elements: an odd byte count for element size 1 (Fletcher's odd tail).
          for (size_t rows : {size_t{1}, size_t{1023}, size_t{4096}}) {
            const ChunkFilters f{element, level, checksum};
            const std::vector<unsigned char> data = Data(kind, rows * element);
            const Stored want = HdfStores(f, data, rows);
            ASSERT_EQ(want.mask, 0u) << "HDF5 skipped a filter";
            encoder.Encode(f, data.data(), data.size(), ours);
            ASSERT_EQ(ours, want.bytes) << "element size " << element << ", level " << level
                                        << ", checksum " << checksum << ", " << kind << ", "
                                        << rows << " elements";
            ++cases;
          }
        }
      }
    }
  }
  EXPECT_EQ(cases, 4 * 4 * 2 * 4 * 3);
}

// A set's last chunk holds fewer rows than the chunk: HDF5 fills the rest with zeros
// before the filters run, and so must the writer (episode_set_writer.cpp pads with zeros).
TEST(ChunkFilters, APartialChunkIsTheDataPaddedWithZeros) {
  ChunkEncoder encoder;
  for (bool checksum : {true, false}) {
    const ChunkFilters f{8, 4, checksum};
    const std::vector<unsigned char> data = Data("smooth", 37 * 8);
    const Stored want = HdfStores(f, data, 100);
    std::vector<unsigned char> padded = data;
    padded.resize(100 * 8, 0);
    std::vector<unsigned char> ours;
    encoder.Encode(f, padded.data(), padded.size(), ours);
    EXPECT_EQ(ours, want.bytes) << "checksum " << checksum;
  }
}

TEST(ChunkFilters, Fletcher32OfKnownWords) {
  // Words 0x0102, 0x0304: a = 0x0406, b = 0x0102 + 0x0406 = 0x0508.
  const unsigned char even[] = {1, 2, 3, 4};
  EXPECT_EQ(Fletcher32(even, 4), 0x05080406u);
  // An odd last byte is the high byte of a word: 0x0102, 0x0300, so a = 0x0402 and
  // b = 0x0102 + 0x0402.
  const unsigned char odd[] = {1, 2, 3};
  EXPECT_EQ(Fletcher32(odd, 3), (0x0504u << 16) | 0x0402u);
  EXPECT_EQ(Fletcher32(even, 0), 0u);
}

}  // namespace
}  // namespace endocp
