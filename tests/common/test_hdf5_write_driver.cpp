// endocp's HDF5 write driver (common/hdf5_write_driver.h) against HDF5's own sec2 driver:
// the same file bytes for the same calls; and, after a refused write, a close that
// finishes and leaves libhdf5 holding nothing.

#include <algorithm>
#include <cstdint>
#include <cstdio>
#include <filesystem>
#include <fstream>
#include <iterator>
#include <string>
#include <utility>
#include <vector>

#include <gtest/gtest.h>
#include <hdf5.h>

#include "common/hdf5_handle.h"
#include "common/hdf5_write_driver.h"
#include "tests/limited_child.h"
#include "tests/scratch.h"

namespace endocp {
namespace {

std::string ReadAll(const std::string& path) {
  std::ifstream in(path, std::ios::binary);
  return {std::istreambuf_iterator<char>(in), std::istreambuf_iterator<char>()};
}

// Writes groups, attributes, a contiguous dataset and a chunked, filtered, extended
// dataset of `rows` rows through `fapl`; returns false if any call failed.
bool WriteSample(const std::string& path, hid_t fapl, int rows) {
  bool ok = true;
  const auto check = [&](herr_t rc) { ok = ok && rc >= 0; };
  hid_t fcpl = H5Pcreate(H5P_FILE_CREATE);
  check(H5Pset_obj_track_times(fcpl, 0));
  const hid_t file = H5Fcreate(path.c_str(), H5F_ACC_TRUNC, fcpl, fapl);
  H5Pclose(fcpl);
  if (file < 0) return false;
  hid_t gcpl = H5Pcreate(H5P_GROUP_CREATE);
  check(H5Pset_obj_track_times(gcpl, 0));
  const hid_t group = H5Gcreate2(file, "set", H5P_DEFAULT, gcpl, H5P_DEFAULT);
  H5Pclose(gcpl);
  ok = ok && group >= 0;

  const hsize_t one = 1;
  const hid_t scalar = H5Screate_simple(1, &one, nullptr);
  const int version = 7;
  const hid_t attr = H5Acreate2(group, "format_version", H5T_STD_I32LE, scalar, H5P_DEFAULT, H5P_DEFAULT);
  check(H5Awrite(attr, H5T_NATIVE_INT, &version));
  H5Aclose(attr);
  H5Sclose(scalar);

  std::vector<double> values(static_cast<size_t>(std::max(rows, 16)) * 4);
  for (size_t i = 0; i < values.size(); ++i) values[i] = 0.25 * static_cast<double>(i % 1013) - 3.0;
  hid_t dcpl = H5Pcreate(H5P_DATASET_CREATE);
  check(H5Pset_obj_track_times(dcpl, 0));
  const hsize_t small_dims[2] = {16, 4};
  const hid_t small_space = H5Screate_simple(2, small_dims, nullptr);
  const hid_t small = H5Dcreate2(group, "contiguous", H5T_IEEE_F64LE, small_space, H5P_DEFAULT, dcpl, H5P_DEFAULT);
  check(H5Dwrite(small, H5T_NATIVE_DOUBLE, H5S_ALL, H5S_ALL, H5P_DEFAULT, values.data()));
  H5Dclose(small);
  H5Sclose(small_space);

  const hsize_t chunk[2] = {256, 4}, start_dims[2] = {0, 4}, max_dims[2] = {H5S_UNLIMITED, 4};
  check(H5Pset_chunk(dcpl, 2, chunk));
  check(H5Pset_shuffle(dcpl));
  check(H5Pset_deflate(dcpl, 4));
  check(H5Pset_fletcher32(dcpl));
  const hid_t space = H5Screate_simple(2, start_dims, max_dims);
  const hid_t rows_set = H5Dcreate2(group, "rows", H5T_IEEE_F64LE, space, H5P_DEFAULT, dcpl, H5P_DEFAULT);
  H5Sclose(space);
  H5Pclose(dcpl);
  ok = ok && rows_set >= 0;
  // Appended in pieces, as the episode-set writer does.
  for (hsize_t done = 0; ok && done < static_cast<hsize_t>(rows);) {
    const hsize_t n = std::min<hsize_t>(300, static_cast<hsize_t>(rows) - done);
    const hsize_t new_dims[2] = {done + n, 4}, offset[2] = {done, 0}, count[2] = {n, 4};
    check(H5Dset_extent(rows_set, new_dims));
    const hid_t file_space = H5Dget_space(rows_set);
    check(H5Sselect_hyperslab(file_space, H5S_SELECT_SET, offset, nullptr, count, nullptr));
    const hid_t mem_space = H5Screate_simple(2, count, nullptr);
    check(H5Dwrite(rows_set, H5T_NATIVE_DOUBLE, mem_space, file_space, H5P_DEFAULT,
                   values.data() + done * 4));
    H5Sclose(mem_space);
    H5Sclose(file_space);
    done += n;
  }
  H5Dclose(rows_set);
  H5Gclose(group);
  check(H5Fclose(file));
  return ok;
}

hid_t Fapl(bool ours) {
  const hid_t fapl = H5Pcreate(H5P_FILE_ACCESS);
  H5Pset_libver_bounds(fapl, H5F_LIBVER_V18, H5F_LIBVER_LATEST);
  if (ours) {
    EXPECT_GE(h5::SetWriterAccess(fapl), 0);
  } else {
    H5Pset_fclose_degree(fapl, H5F_CLOSE_STRONG);
  }
  return fapl;
}

class Hdf5WriteDriver : public test::ScratchDirTest {};

TEST_F(Hdf5WriteDriver, WritesTheSameBytesAsSec2) {
  h5::QuietHdf5();
  for (int rows : {10, 2000, 20000}) {
    SCOPED_TRACE("rows " + std::to_string(rows));
    const hid_t sec2 = Fapl(false), ours = Fapl(true);
    ASSERT_TRUE(WriteSample(Path("sec2.h5"), sec2, rows));
    ASSERT_TRUE(WriteSample(Path("ours.h5"), ours, rows));
    H5Pclose(sec2);
    H5Pclose(ours);
    const std::string a = ReadAll(Path("sec2.h5")), b = ReadAll(Path("ours.h5"));
    ASSERT_GT(a.size(), 1000u);
    size_t first = 0;
    while (first < std::min(a.size(), b.size()) && a[first] == b[first]) ++first;
    EXPECT_TRUE(a == b) << "sizes " << a.size() << " and " << b.size() << ", first difference at byte "
                        << first;
  }
}

// A file the driver creates is never reached through a symbolic link, with or without
// H5F_ACC_EXCL: a link planted under the name (issue 29: endocp had overwritten the link's
// target with HDF5 bytes) makes the create fail and the target keeps its bytes.
TEST_F(Hdf5WriteDriver, CreatingThroughAPlantedLinkFailsAndLeavesItsTarget) {
  h5::QuietHdf5();
  { std::ofstream(Path("victim"), std::ios::binary) << "the victim's bytes"; }
  std::filesystem::create_symlink(Path("victim"), Path("planted.h5"));
  for (unsigned flags : {H5F_ACC_TRUNC, H5F_ACC_EXCL}) {
    const hid_t fapl = Fapl(true);
    const hid_t file = H5Fcreate(Path("planted.h5").c_str(), flags, H5P_DEFAULT, fapl);
    H5Pclose(fapl);
    EXPECT_LT(file, 0) << "flags " << flags;
    if (file >= 0) H5Fclose(file);
  }
  EXPECT_EQ(ReadAll(Path("victim")), "the victim's bytes");
  EXPECT_TRUE(std::filesystem::is_symlink(Path("planted.h5")));
}

TEST_F(Hdf5WriteDriver, FilesItWroteReadBackWithTheDefaultDriver) {
  h5::QuietHdf5();
  const hid_t ours = Fapl(true);
  ASSERT_TRUE(WriteSample(Path("ours.h5"), ours, 5000));
  H5Pclose(ours);
  const hid_t file = H5Fopen(Path("ours.h5").c_str(), H5F_ACC_RDONLY, H5P_DEFAULT);
  ASSERT_GE(file, 0);
  const hid_t set = H5Dopen2(file, "set/rows", H5P_DEFAULT);
  ASSERT_GE(set, 0);
  std::vector<double> back(5000 * 4);
  ASSERT_GE(H5Dread(set, H5T_NATIVE_DOUBLE, H5S_ALL, H5S_ALL, H5P_DEFAULT, back.data()), 0);
  for (size_t i = 0; i < back.size(); ++i)
    ASSERT_EQ(back[i], 0.25 * static_cast<double>(i % 1013) - 3.0) << i;
  H5Dclose(set);
  H5Fclose(file);
}

// In a forked child whose files may grow to `limit` bytes: writes the sample with
// endocp's driver, asks the driver whether a write was refused, and reports
// "<how the refusal showed> <objects libhdf5 still holds>". libhdf5 drops some failed
// writes inside its caches, so the sample's own calls may all succeed; the driver's
// ThrowIfWriteRefused must report the refusal either way.
std::string WriteLimited(const std::string& path, long limit) {
  return test::RunWithFileSizeLimit(limit, [&] {
    h5::QuietHdf5();
    const hid_t fapl = Fapl(true);
    WriteSample(path, fapl, 20000);
    H5Pclose(fapl);
    std::string shown = "unreported";
    try {
      h5::ThrowIfWriteRefused(path, "the sample", "file", "H5Fclose");
    } catch (const WriteFailure& e) {
      shown = std::string(e.what()).find("the file is too large") != std::string::npos ? "EFBIG"
                                                                                       : e.what();
    }
    return shown + " " + std::to_string(H5Fget_obj_count(H5F_OBJ_ALL, H5F_OBJ_ALL));
  });
}

TEST_F(Hdf5WriteDriver, AfterARefusedWriteTheCloseFinishesAndNothingStaysOpen) {
  const hid_t fapl = Fapl(true);
  ASSERT_TRUE(WriteSample(Path("clean.h5"), fapl, 20000));
  H5Pclose(fapl);
  const long size = static_cast<long>(ReadAll(Path("clean.h5")).size());
  for (long limit : {size / 8, size / 2, size - 200, size - 1}) {
    SCOPED_TRACE("limit " + std::to_string(limit) + " of " + std::to_string(size));
    // The refused write is reported, and nothing of the file is left open.
    EXPECT_EQ(WriteLimited(Path("out.h5"), limit), "EFBIG 0");
  }
}

// ---------------------------------------------------------------------------------------
// Global heap collections: their slack is written as zeros.

// A file whose root has the variable-length string attributes `big` (3000 'Z's) and
// `text` ("aaaaa"), both kept in one global heap collection.
bool WriteHeap(const std::string& path, hid_t fapl) {
  hid_t fcpl = H5Pcreate(H5P_FILE_CREATE);
  H5Pset_obj_track_times(fcpl, 0);
  const hid_t file = H5Fcreate(path.c_str(), H5F_ACC_TRUNC, fcpl, fapl);
  H5Pclose(fcpl);
  if (file < 0) return false;
  const hid_t type = H5Tcopy(H5T_C_S1);
  H5Tset_size(type, H5T_VARIABLE);
  const hid_t space = H5Screate(H5S_SCALAR);
  bool ok = true;
  for (const auto& [name, value] :
       {std::pair<const char*, std::string>{"big", std::string(3000, 'Z')}, {"text", "aaaaa"}}) {
    const hid_t attr = H5Acreate2(file, name, type, space, H5P_DEFAULT, H5P_DEFAULT);
    const char* data = value.c_str();
    ok = ok && attr >= 0 && H5Awrite(attr, type, &data) >= 0;
    H5Aclose(attr);
  }
  H5Sclose(space);
  H5Tclose(type);
  return H5Fclose(file) >= 0 && ok;
}

// The bytes of the file's one collection after its objects: from the end of the
// free-space object's header (16 bytes) to the collection's end. Parsed by the file format spec's layout.
std::string FreeSpaceOf(const std::string& bytes) {
  const size_t at = bytes.find("GCOL");
  if (at == std::string::npos) return "no GCOL";
  auto le = [&](size_t pos, int n) {
    uint64_t v = 0;
    for (int i = n - 1; i >= 0; --i)
      v = (v << 8) | static_cast<unsigned char>(bytes[pos + static_cast<size_t>(i)]);
    return v;
  };
  const size_t size = le(at + 8, 8);
  size_t obj = at + 16;
  while (le(obj, 2) != 0) obj += 16 + (le(obj + 8, 8) + 7) / 8 * 8;
  return bytes.substr(obj + 16, at + size - obj - 16);
}

// The driver recognises the collection it writes and clears only its slack: where
// libhdf5's memory was clean (a fresh process), the file is sec2's byte for byte, its
// free space is zeros, and both attributes read back.
TEST_F(Hdf5WriteDriver, WritesAGlobalHeapWithItsFreeSpaceZeroed) {
  h5::QuietHdf5();
  const hid_t sec2 = Fapl(false), ours = Fapl(true);
  ASSERT_TRUE(WriteHeap(Path("sec2.h5"), sec2));
  ASSERT_TRUE(WriteHeap(Path("heap.h5"), ours));
  H5Pclose(sec2);
  H5Pclose(ours);
  const std::string bytes = ReadAll(Path("heap.h5"));
  EXPECT_EQ(bytes, ReadAll(Path("sec2.h5")));
  const std::string free_space = FreeSpaceOf(bytes);
  ASSERT_GT(free_space.size(), 900u);
  EXPECT_EQ(free_space.find_first_not_of('\0'), std::string::npos);
  // The attribute still reads back (through the default driver).
  const hid_t file = H5Fopen(Path("heap.h5").c_str(), H5F_ACC_RDONLY, H5P_DEFAULT);
  ASSERT_GE(file, 0);
  const hid_t attr = H5Aopen(file, "text", H5P_DEFAULT);
  const hid_t type = H5Aget_type(attr);
  char* value = nullptr;
  ASSERT_GE(H5Aread(attr, type, &value), 0);
  EXPECT_STREQ(value, "aaaaa");
  H5free_memory(value);
  H5Tclose(type);
  H5Aclose(attr);
  H5Fclose(file);
}

// A collection built by hand from the format spec: two objects (one padded), the free
// space, garbage in the padding and the free space.
TEST(GlobalHeapSlack, ZeroesThePaddingAndTheFreeSpaceOnly) {
  std::vector<unsigned char> heap(4096, 0xCC);
  auto put = [&](size_t at, uint64_t v, int n) {
    for (int i = 0; i < n; ++i) heap[at + static_cast<size_t>(i)] = static_cast<unsigned char>(v >> (8 * i));
  };
  auto object = [&](size_t at, uint64_t index, uint64_t size) {
    put(at, index, 2);
    put(at + 2, 1, 2);
    put(at + 4, 0, 4);
    put(at + 8, size, 8);
  };
  std::copy_n("GCOL", 4, heap.begin());
  put(4, 1, 4);  // version 1, reserved
  put(8, 4096, 8);
  object(16, 1, 5);  // data at 32..36, padding 37..39
  std::copy_n("abcde", 5, heap.begin() + 32);
  object(40, 2, 8);  // data at 56..63
  std::copy_n("12345678", 8, heap.begin() + 56);
  object(64, 0, 4096 - 64);  // free space from 80
  std::vector<unsigned char> expected = heap;
  std::fill(expected.begin() + 37, expected.begin() + 40, 0);
  std::fill(expected.begin() + 80, expected.end(), 0);

  ASSERT_TRUE(h5::IsGlobalHeapCollection(heap.data(), heap.size()));
  h5::ZeroGlobalHeapSlack(heap.data(), heap.size());
  EXPECT_EQ(heap, expected);

  // Another size than the encoded one, or another version: not a collection.
  EXPECT_FALSE(h5::IsGlobalHeapCollection(heap.data(), heap.size() - 8));
  heap[4] = 2;
  EXPECT_FALSE(h5::IsGlobalHeapCollection(heap.data(), heap.size()));
}

}  // namespace
}  // namespace endocp
