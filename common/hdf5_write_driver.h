// endocp's HDF5 file driver for the files it writes.
//
// It does what HDF5's default "sec2" driver does (POSIX pread/pwrite on one descriptor, the
// same allocation features, so the same file bytes), with one difference: after the first
// refused write (disk full, file-size limit, I/O error), which it reports as sec2 does
// ("errno = 28, ..."), it discards every later write and truncate as if it had succeeded
// (and remembers the refusal for ThrowIfWriteRefused).
// libhdf5 1.10 can then finish closing the file and free everything it holds for it; with
// sec2, the flush inside H5Fclose fails again, and the library keeps a half-closed file
// with no identifier left to close it.
// And it writes a global heap collection (where libhdf5 keeps variable-length data, such
// as the DIMENSION_LIST of a dimension scale) with its free space and padding zeroed:
// libhdf5 1.10 leaves those bytes as it found them in memory, which would make two runs'
// files differ. The file's content after a refused write is
// meaningless; every endocp writer writes a temporary file and deletes it on failure.
// Include it only from .cpp files: it pulls in <hdf5.h>.
#pragma once

#include <hdf5.h>

#include <cstddef>
#include <string>

namespace endocp::h5 {

// What every file endocp writes needs on its access list `fapl`: a strong close (closing
// the file really closes it before fsync and rename, even if a handle leaked) and this
// driver (registered with libhdf5 on first use). Returns a negative value, with HDF5's
// error stack set, on failure.
herr_t SetWriterAccess(hid_t fapl);

// libhdf5 does not pass every failed write on to its caller (some are dropped inside its
// caches), and once the driver discards, nothing later fails either. So a writer asks the
// driver itself, after closing the file and before committing it: this throws a
// WriteFailure "cannot write '<file>' (<what>, <op>): <errno in plain words>" if any write
// to `opened_path` (the name the file was created with) was refused since it was opened.
// Each refusal is reported once.
void ThrowIfWriteRefused(const std::string& opened_path, const std::string& file,
                         const std::string& what, const char* op);

// Whether the `size` bytes at `buf` are one whole global heap collection ("GCOL",
// version 1, its encoded size equal to `size`): how the driver recognises one, since
// libhdf5 passes the heap to a driver as raw data.
bool IsGlobalHeapCollection(const unsigned char* buf, size_t size);
// Zeroes a collection's free space (after the free-space object's header) and the padding
// after each object's data. Stops, leaving the rest, where the objects do not parse.
void ZeroGlobalHeapSlack(unsigned char* buf, size_t size);

}  // namespace endocp::h5
