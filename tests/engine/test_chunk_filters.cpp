// ChunkEncoder against HDF5's own filter pipeline, for every element size, level, checksum
// setting and kind of data: each encoded chunk, stored raw (H5Dwrite_chunk) in a dataset
// with shuffle, deflate and Fletcher-32, must read back (H5Dread: zlib's inflate, the
// checksum checked) as the data; without deflate, the bytes must equal what HDF5 itself
// stores for the same data (H5Dwrite, then H5Dread_chunk).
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

// A dataset of `rows` elements chunked by `chunk` (>= rows: one chunk, its tail beyond
// the extent left to HDF5's fill) with the pipeline `f`, in an in-memory file.
class FilteredDataset {
 public:
  FilteredDataset(const ChunkFilters& f, hsize_t rows, hsize_t chunk)
      : type_(TypeOfSize(f.element_size)) {
    fapl_ = H5Pcreate(H5P_FILE_ACCESS);
    H5Pset_fapl_core(fapl_, 1 << 20, 0);
    file_ = H5Fcreate("chunk_filters_reference.h5", H5F_ACC_TRUNC, H5P_DEFAULT, fapl_);
    const hsize_t max = H5S_UNLIMITED;
    space_ = H5Screate_simple(1, &rows, &max);
    dcpl_ = H5Pcreate(H5P_DATASET_CREATE);
    H5Pset_chunk(dcpl_, 1, &chunk);
    H5Pset_shuffle(dcpl_);
    if (f.deflate_level > 0) H5Pset_deflate(dcpl_, static_cast<unsigned>(f.deflate_level));
    if (f.fletcher32) H5Pset_fletcher32(dcpl_);
    dset_ = H5Dcreate2(file_, "d", type_, space_, H5P_DEFAULT, dcpl_, H5P_DEFAULT);
  }
  ~FilteredDataset() {
    H5Dclose(dset_);
    H5Pclose(dcpl_);
    H5Sclose(space_);
    H5Fclose(file_);
    H5Pclose(fapl_);
  }
  FilteredDataset(const FilteredDataset&) = delete;
  FilteredDataset& operator=(const FilteredDataset&) = delete;
  hid_t dset() const { return dset_; }
  hid_t file() const { return file_; }
  hid_t type() const { return type_; }

 private:
  hid_t type_, fapl_, file_, space_, dcpl_, dset_;
};

// What HDF5 stores for `values` (whole elements) in a FilteredDataset of as many elements
// chunked by `chunk`.
Stored HdfStores(const ChunkFilters& f, const std::vector<unsigned char>& values,
                 hsize_t chunk) {
  FilteredDataset d(f, values.size() / f.element_size, chunk);
  EXPECT_GE(H5Dwrite(d.dset(), d.type(), H5S_ALL, H5S_ALL, H5P_DEFAULT, values.data()), 0);
  H5Fflush(d.file(), H5F_SCOPE_LOCAL);
  Stored s;
  const hsize_t origin = 0;
  hsize_t size = 0;
  EXPECT_GE(H5Dget_chunk_storage_size(d.dset(), &origin, &size), 0);
  s.bytes.resize(size);
  EXPECT_GE(H5Dread_chunk(d.dset(), H5P_DEFAULT, &origin, &s.mask, s.bytes.data()), 0);
  return s;
}

// The `rows` elements HDF5 reads from a FilteredDataset whose one chunk is `encoded`,
// stored as it is (filter mask 0). Empty if HDF5 cannot decode the chunk (a bad stream or
// a checksum mismatch).
std::vector<unsigned char> HdfReadsBack(const ChunkFilters& f, const ByteBuffer& encoded,
                                        hsize_t rows, hsize_t chunk) {
  FilteredDataset d(f, rows, chunk);
  const hsize_t origin = 0;
  EXPECT_GE(H5Dwrite_chunk(d.dset(), H5P_DEFAULT, 0, &origin, encoded.size(), encoded.data()), 0);
  std::vector<unsigned char> values(rows * f.element_size);
  herr_t read = -1;
  H5E_BEGIN_TRY {
    read = H5Dread(d.dset(), d.type(), H5S_ALL, H5S_ALL, H5P_DEFAULT, values.data());
  }
  H5E_END_TRY;
  if (read < 0) values.clear();
  return values;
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

TEST(ChunkFilters, HdfDecodesEveryEncodedChunkToItsData) {
  ChunkEncoder encoder;  // one encoder for every case: its reuse must not leak state
  ByteBuffer ours;
  int cases = 0;
  for (size_t element : {1, 2, 4, 8}) {
    for (int level : {0, 1, 4, 9}) {
      for (bool checksum : {true, false}) {
        for (const char* kind : {"smooth", "random", "zeros", "ones"}) {
          // 1023 elements: an odd byte count for element size 1 (Fletcher's odd tail).
          for (size_t rows : {size_t{1}, size_t{1023}, size_t{4096}}) {
            const ChunkFilters f{element, level, checksum};
            const std::vector<unsigned char> data = Data(kind, rows * element);
            encoder.Encode(f, data.data(), data.size(), ours);
            const std::string what = "element size " + std::to_string(element) + ", level " +
                                     std::to_string(level) + ", checksum " +
                                     std::to_string(checksum) + ", " + kind + ", " +
                                     std::to_string(rows) + " elements";
            ASSERT_EQ(HdfReadsBack(f, ours, rows, rows), data) << what;
            if (level == 0) {
              const Stored want = HdfStores(f, data, rows);
              ASSERT_EQ(want.mask, 0u) << "HDF5 skipped a filter";
              ASSERT_EQ(std::vector<unsigned char>(ours.begin(), ours.end()), want.bytes) << what;
            }
            ++cases;
          }
        }
      }
    }
  }
  EXPECT_EQ(cases, 4 * 4 * 2 * 4 * 3);
}

// The deflate stage compresses: zeros almost vanish, the smooth doubles' high bytes
// (shuffled together) shrink, and random bytes grow by no more than the stream's framing.
TEST(ChunkFilters, DeflateShrinksCompressibleData) {
  ChunkEncoder encoder;
  ByteBuffer out;
  for (int level : {1, 4, 9}) {
    const std::vector<unsigned char> zeros = Data("zeros", 4096 * 8);
    encoder.Encode(ChunkFilters{8, level, false}, zeros.data(), zeros.size(), out);
    EXPECT_LT(out.size(), zeros.size() / 100) << "level " << level;
    const std::vector<unsigned char> smooth = Data("smooth", 4096 * 8);
    encoder.Encode(ChunkFilters{8, level, false}, smooth.data(), smooth.size(), out);
    EXPECT_LT(out.size(), smooth.size() * 9 / 10) << "level " << level;
    const std::vector<unsigned char> random = Data("random", 4096 * 8);
    encoder.Encode(ChunkFilters{1, level, false}, random.data(), random.size(), out);
    EXPECT_LE(out.size(), random.size() + 64) << "level " << level;
  }
}

// A damaged chunk must not read back as data: the checksum (or the stream) catches it.
TEST(ChunkFilters, ADamagedChunkFailsToDecode) {
  ChunkEncoder encoder;
  const ChunkFilters f{8, 4, true};
  const std::vector<unsigned char> data = Data("smooth", 1024 * 8);
  ByteBuffer ours;
  encoder.Encode(f, data.data(), data.size(), ours);
  ASSERT_EQ(HdfReadsBack(f, ours, 1024, 1024), data);
  ours[ours.size() / 2] ^= 0x10;
  EXPECT_TRUE(HdfReadsBack(f, ours, 1024, 1024).empty());
}

// A set's last chunk holds fewer rows than the chunk: HDF5 fills the rest with zeros
// before the filters run, and so must the writer (episode_set_writer.cpp pads with zeros).
TEST(ChunkFilters, APartialChunkIsTheDataPaddedWithZeros) {
  ChunkEncoder encoder;
  for (int level : {0, 4}) {
    for (bool checksum : {true, false}) {
      const ChunkFilters f{8, level, checksum};
      const std::vector<unsigned char> data = Data("smooth", 37 * 8);
      std::vector<unsigned char> padded = data;
      padded.resize(100 * 8, 0);
      ByteBuffer ours;
      encoder.Encode(f, padded.data(), padded.size(), ours);
      EXPECT_EQ(HdfReadsBack(f, ours, 37, 100), data) << "level " << level << ", checksum " << checksum;
      if (level == 0) {
        EXPECT_EQ(std::vector<unsigned char>(ours.begin(), ours.end()), HdfStores(f, data, 100).bytes)
            << "checksum " << checksum;
      }
    }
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
