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

// An output path that cannot be written at all, before any work: its directory is missing
// or refuses writes (permissions, a read-only mount), or it names a device, a FIFO, a
// directory or a link. Bad input: every command exits 2 with the message.
class OutputRefused : public std::runtime_error {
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

// What every temporary name contains: "<final>.tmp-<pid>-<16 hex digits>".
inline constexpr char kTemporaryMarker[] = ".tmp-";

// "<final_path>.tmp-<pid>-<16 random hex digits>": a new, unpredictable name on every call
// (the kernel's getrandom), so that nobody can plant a file or a symbolic link under the
// name a run is about to create. Create it with CreateExclusiveFile or mkdir, which fail
// if anything is there, so an unlucky collision is an error, never an overwrite.
std::string TemporaryPathFor(const std::string& final_path);

// Whether a file name (no directory part) is one TemporaryPathFor makes for `final_name`
// (no directory part), of any process: "<final_name>.tmp-<digits>-<16 hex digits>". The
// one-argument form accepts any final name.
bool IsTemporaryName(const std::string& file_name);
bool IsTemporaryNameFor(const std::string& file_name, const std::string& final_name);

// Opens a new file for writing (mode 0666 & ~umask) with O_CREAT | O_EXCL | O_NOFOLLOW:
// it fails, rather than follows or truncates, when anything (a file, a symbolic link, a
// device) already has the name. Returns the descriptor (close-on-exec), or -1 with errno.
int CreateExclusiveFile(const std::string& path);

// Why `path` cannot be an output that endocp replaces, or "" when it can: it does not
// exist, or it is a regular file (not a symbolic link). A device, a FIFO, a socket, a
// directory or a symbolic link is refused, so that a rename never replaces /dev/null for
// the whole machine and never replaces a link whose target the user meant to write. Reads
// the entry itself (lstat), never what it points to.
std::string OutputTargetProblem(const std::string& path);

// "'<output>' cannot be written: directory '<dir>' does not exist|is not writable
// (creating '<temp>': <strerror(err)>)": the refusal of a path whose directory refused the
// creation of `temp` with `err`, whoever runs (root too: /proc, /sys, a read-only mount).
std::string UnwritableOutputMessage(const std::string& output, const std::string& temp, int err);

// Why `path` cannot be an input file, or "" when it can be opened for reading: "'<path>'
// does not exist", "'<path>' is a directory, not a file" or "'<path>' cannot be read:
// <strerror>". Every command's input options and the readers give this one message.
std::string InputFileProblem(const std::string& path);

// Thrown by the readers for an input file InputFileProblem refuses: a bad argument (the
// commands exit 2), with the errno of the failed stat or open (ENOENT for a missing file,
// EISDIR for a directory), so that the Python module can raise FileNotFoundError and kin.
struct InputFileError : std::invalid_argument {
  InputFileError(const std::string& what, int error) : std::invalid_argument(what), error(error) {}
  int error;
};

// Throws InputFileError if InputFileProblem(path) is not "".
void RequireInputFile(const std::string& path);

// Why the output `output` cannot be written because it is the input file `input` (the
// same path, or another name of the same file: the same device and inode), or "".
// Missing files are never the same.
std::string SameFileProblem(const std::string& output, const std::string& input);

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
