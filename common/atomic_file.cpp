#include "common/atomic_file.h"

#include <fcntl.h>
#include <unistd.h>

#include <cerrno>
#include <cstdio>
#include <cstring>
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

std::string TemporaryPathFor(const std::string& final_path) {
  return final_path + kTemporaryMarker + std::to_string(getpid());
}

bool IsTemporaryName(const std::string& file_name) {
  return file_name.find(kTemporaryMarker) != std::string::npos;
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
