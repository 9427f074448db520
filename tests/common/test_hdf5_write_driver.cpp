// endocp's HDF5 write driver (common/hdf5_write_driver.h) against HDF5's own sec2 driver:
// the same file bytes for the same calls; and, after a refused write, a close that
// finishes and leaves libhdf5 holding nothing.

#include <algorithm>
#include <cstdio>
#include <fstream>
#include <iterator>
#include <string>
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

}  // namespace
}  // namespace endocp
