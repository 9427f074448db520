// Atomic, durable replacement of a file or directory: write under a temporary name, fsync
// it, rename it over the final name, fsync the parent directory. A reader then sees either
// nothing or the complete object, and a crash never leaves a half-written final file.
// Every writer of a final output (episode sets, run files, model files, the journal's
// units and manifest) commits through CommitAtomically.
#pragma once

#include <stdexcept>
#include <string>

namespace endocp {

// A write that the system refused for lack of room or a failing device (disk full, quota,
// file-size limit, I/O error): the run can continue with --resume once that is fixed.
class WriteFailure : public std::runtime_error {
 public:
  using std::runtime_error::runtime_error;
};

// Stored data that failed its checksum on read (common/hdf5_handle.h throws it):
// "<file>: dataset '<name>': checksum mismatch (the file is damaged)". Nothing read from
// the damaged chunk is used; every command exits 1 with that line.
class DamagedData : public std::runtime_error {
 public:
  using std::runtime_error::runtime_error;
};

// Plain words for the errno of a failed write, or "" when it is not one WriteFailure
// covers: ENOSPC "the disk is full", EDQUOT, EFBIG, EIO.
std::string DescribeWriteErrno(int err);

// What every temporary name contains: "<final>.tmp-<pid>". A resume deletes such names.
inline constexpr char kTemporaryMarker[] = ".tmp-";

// "<final_path>.tmp-<pid of this process>".
std::string TemporaryPathFor(const std::string& final_path);

// Whether a file name (no directory part) is one TemporaryPathFor makes, of any process.
bool IsTemporaryName(const std::string& file_name);

// The directory that holds `path` ("." for a bare name, "/" for a file in the root).
std::string ParentDirectory(const std::string& path);

// fsyncs the file or directory `path`. Returns "" on success, else what failed, naming
// `path` and the system's reason.
std::string FsyncPath(const std::string& path);

// Makes `temp` durable and visible as `final_path` (fsync, rename, fsync of the parent
// directory). Returns "" on success, else what failed, naming the file and the system's
// reason. If the failure comes before the rename, `temp` is removed (file or directory);
// *renamed (when given) says whether `final_path` now holds the new content. Renaming a
// directory onto an existing non-empty directory fails.
std::string CommitAtomically(const std::string& temp, const std::string& final_path,
                             bool* renamed = nullptr);

}  // namespace endocp
