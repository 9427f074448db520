#include "common/atomic_file.h"

#include <fcntl.h>
#include <sys/random.h>
#include <sys/stat.h>
#include <unistd.h>

#include <cctype>
#include <cerrno>
#include <cstdio>
#include <cstdint>
#include <cstring>
#include <stdexcept>
#include <filesystem>

namespace endocp {

std::string DescribeWriteErrno(int err) {
  switch (err) {
    case ENOSPC: return "the disk is full (no space left on device)";
    case EDQUOT: return "the disk quota is exhausted";
    case EFBIG: return "the file is too large (a filesystem or 'ulimit -f' file-size limit)";
    case EIO: return "an I/O error on the device";
    default: return "";
  }
}

namespace {

// 64 bits from the kernel's random source; /dev/urandom's only when getrandom is missing.
uint64_t RandomWord() {
  uint64_t word = 0;
  if (getrandom(&word, sizeof word, 0) == static_cast<ssize_t>(sizeof word)) return word;
  const int fd = open("/dev/urandom", O_RDONLY | O_CLOEXEC);
  if (fd >= 0) {
    const ssize_t got = read(fd, &word, sizeof word);
    close(fd);
    if (got == static_cast<ssize_t>(sizeof word)) return word;
  }
  throw std::runtime_error(std::string("no random source for a temporary name: ") +
                           std::strerror(errno));
}

bool AllOf(const std::string& s, size_t from, size_t to, int (*is)(int)) {
  if (from >= to) return false;
  for (size_t i = from; i < to; ++i)
    if (!is(static_cast<unsigned char>(s[i]))) return false;
  return true;
}

// The part after the marker: "<digits>-<16 hex digits>".
bool IsTemporarySuffix(const std::string& name, size_t from) {
  const size_t dash = name.find('-', from);
  if (dash == std::string::npos) return false;
  return AllOf(name, from, dash, isdigit) && name.size() - dash - 1 == 16 &&
         AllOf(name, dash + 1, name.size(), isxdigit);
}

}  // namespace

std::string TemporaryPathFor(const std::string& final_path) {
  char suffix[48];
  std::snprintf(suffix, sizeof suffix, "%ld-%016llx", static_cast<long>(getpid()),
                static_cast<unsigned long long>(RandomWord()));
  return final_path + kTemporaryMarker + suffix;
}

bool IsTemporaryName(const std::string& file_name) {
  const size_t at = file_name.rfind(kTemporaryMarker);
  return at != std::string::npos && at > 0 &&
         IsTemporarySuffix(file_name, at + sizeof kTemporaryMarker - 1);
}

bool IsTemporaryNameFor(const std::string& file_name, const std::string& final_name) {
  const std::string prefix = final_name + kTemporaryMarker;
  return !final_name.empty() && file_name.rfind(prefix, 0) == 0 &&
         IsTemporarySuffix(file_name, prefix.size());
}

int CreateExclusiveFile(const std::string& path) {
  return open(path.c_str(), O_WRONLY | O_CREAT | O_EXCL | O_NOFOLLOW | O_CLOEXEC, 0666);
}

std::string OutputTargetProblem(const std::string& path) {
  struct stat st {};
  if (lstat(path.c_str(), &st) != 0) return "";  // nothing there (or unreachable: the write says)
  if (S_ISREG(st.st_mode)) return "";
  const char* kind = S_ISDIR(st.st_mode)    ? "a directory"
                     : S_ISLNK(st.st_mode)  ? "a symbolic link (give the path it points to)"
                     : S_ISCHR(st.st_mode)  ? "a character device"
                     : S_ISBLK(st.st_mode)  ? "a block device"
                     : S_ISFIFO(st.st_mode) ? "a FIFO (named pipe)"
                     : S_ISSOCK(st.st_mode) ? "a socket"
                                            : "not a regular file";
  return "'" + path + "' exists and is " + kind +
         "; endocp writes only a new file or over a regular file";
}

std::string InputFileProblem(const std::string& path) {
  struct stat st {};
  if (stat(path.c_str(), &st) != 0) {
    if (errno == ENOENT || errno == ENOTDIR) return "'" + path + "' does not exist";
    return "'" + path + "' cannot be read: " + std::strerror(errno);
  }
  if (S_ISDIR(st.st_mode)) return "'" + path + "' is a directory, not a file";
  const int fd = open(path.c_str(), O_RDONLY | O_CLOEXEC | O_NONBLOCK);
  if (fd < 0) return "'" + path + "' cannot be read: " + std::strerror(errno);
  close(fd);
  return "";
}

void RequireInputFile(const std::string& path) {
  errno = 0;
  const std::string problem = InputFileProblem(path);
  if (problem.empty()) return;
  struct stat st {};
  const int error = stat(path.c_str(), &st) != 0 ? errno : S_ISDIR(st.st_mode) ? EISDIR : EACCES;
  throw InputFileError(problem, error);
}

std::string UnwritableOutputMessage(const std::string& output, const std::string& temp, int err) {
  std::error_code ec;
  const std::filesystem::path parent = std::filesystem::absolute(output, ec).parent_path();
  const bool missing = !std::filesystem::is_directory(parent, ec);
  return "'" + output + "' cannot be written: directory '" + parent.string() + "' " +
         (missing ? "does not exist" : "is not writable") + " (creating '" + temp + "': " +
         std::strerror(err) + ")";
}

std::string SameFileProblem(const std::string& output, const std::string& input) {
  struct stat a {}, b {};
  if (stat(output.c_str(), &a) != 0 || stat(input.c_str(), &b) != 0) return "";
  if (a.st_dev != b.st_dev || a.st_ino != b.st_ino) return "";
  return output == input ? "'" + output + "' is also an input of this run"
                         : "'" + output + "' is the input file '" + input + "' under another name";
}

std::string ParentDirectory(const std::string& path) {
  const size_t slash = path.find_last_of('/');
  if (slash == std::string::npos) return ".";
  return slash == 0 ? "/" : path.substr(0, slash);
}

std::string FsyncPath(const std::string& path) {
  // O_RDONLY opens a directory too; fsync then flushes its entries.
  const int fd = open(path.c_str(), O_RDONLY | O_CLOEXEC);
  if (fd < 0) return "cannot open '" + path + "' to fsync: " + std::strerror(errno);
  const int rc = fsync(fd);
  const int err = errno;
  close(fd);
  if (rc != 0) return "fsync of '" + path + "' failed: " + std::strerror(err);
  return "";
}

std::string CommitAtomically(const std::string& temp, const std::string& final_path,
                             bool* renamed) {
  if (renamed != nullptr) *renamed = false;
  auto discard = [&temp](std::string reason) {
    std::error_code ec;
    std::filesystem::remove_all(temp, ec);
    return reason;
  };
  std::string reason = FsyncPath(temp);
  if (!reason.empty()) return discard(reason);
  if (std::rename(temp.c_str(), final_path.c_str()) != 0) {
    return discard("rename from '" + temp + "' failed: " + std::strerror(errno));
  }
  if (renamed != nullptr) *renamed = true;
  // The rename is durable only once the directory entry is on disk.
  return FsyncPath(ParentDirectory(final_path));
}

}  // namespace endocp
