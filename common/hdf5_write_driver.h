// endocp's HDF5 file driver for the files it writes.
//
// It does what HDF5's default "sec2" driver does (POSIX pread/pwrite on one descriptor, the
// same allocation features, so the same file bytes), with one difference: after the first
// refused write (disk full, file-size limit, I/O error), which it reports as sec2 does
// ("errno = 28, ..."), it discards every later write and truncate as if it had succeeded
// (and remembers the refusal for ThrowIfWriteRefused).
// libhdf5 1.10 can then finish closing the file and free everything it holds for it; with
// sec2, the flush inside H5Fclose fails again, and the library keeps a half-closed file
// with no identifier left to close it. The file's content after a refused write is
// meaningless; every endocp writer writes a temporary file and deletes it on failure.
// Include it only from .cpp files: it pulls in <hdf5.h>.
#pragma once

#include <hdf5.h>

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

}  // namespace endocp::h5
