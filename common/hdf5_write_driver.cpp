#include "common/hdf5_write_driver.h"

#include <fcntl.h>
#include <sys/file.h>
#include <sys/stat.h>
#include <unistd.h>

#include <cerrno>
#include <cstdint>
#include <cstring>
#include <limits>
#include <map>
#include <mutex>
#include <string>
#include <type_traits>
#include <vector>

#include "common/atomic_file.h"

// The driver class below is the layout of libhdf5 1.10's virtual file layer (H5FDpublic.h).
#if H5_VERS_MAJOR != 1 || H5_VERS_MINOR != 10
#error "common/hdf5_write_driver.cpp is written for the HDF5 1.10 file driver interface"
#endif

namespace endocp::h5 {
namespace {

// The largest address a signed 64-bit file offset can reach.
constexpr haddr_t kMaxAddress = static_cast<haddr_t>(std::numeric_limits<off_t>::max());

// The first refused write of each file, by the name it was opened with, until
// ThrowIfWriteRefused reports it.
std::mutex refusals_mutex;
std::map<std::string, int>& Refusals() {
  static std::map<std::string, int> refusals;
  return refusals;
}

void Refuse(const std::string& name, int err) {
  try {
    const std::lock_guard<std::mutex> lock(refusals_mutex);
    Refusals().emplace(name, err);  // keeps the first
  } catch (...) {
    // Out of memory: the refusal still reaches libhdf5 as this write's failure.
  }
}

// Standard layout, so that the H5FD_t* libhdf5 holds is a pointer to the whole.
struct WriteFile {
  H5FD_t pub;  // must come first: libhdf5 sees a pointer to it
  std::string* name = nullptr;  // as opened
  int fd = -1;
  haddr_t eoa = 0;  // end of the address space libhdf5 has allocated
  haddr_t eof = 0;  // end of the bytes on disk (as far as this driver knows)
  dev_t device = 0;
  ino_t inode = 0;
  bool refused = false;  // a write failed: discard the rest
};
static_assert(std::is_standard_layout_v<WriteFile>);

// Pushes an error in the form sec2 uses, which TakeHdf5Error reads the errno from.
void PushErrno(const char* func, hid_t minor, const char* what, int err) {
  H5Epush2(H5E_DEFAULT, __FILE__, func, __LINE__, H5E_ERR_CLS, H5E_VFL, minor,
           "%s, errno = %d, error message = '%s'", what, err, std::strerror(err));
}

void Push(const char* func, hid_t minor, const char* what) {
  H5Epush2(H5E_DEFAULT, __FILE__, func, __LINE__, H5E_ERR_CLS, H5E_VFL, minor, "%s", what);
}

bool Overflows(haddr_t addr, size_t size) {
  return addr == HADDR_UNDEF || addr > kMaxAddress || size > kMaxAddress - addr;
}

H5FD_t* Open(const char* name, unsigned flags, hid_t /*fapl*/, haddr_t maxaddr) {
  if (name == nullptr || *name == '\0') {
    Push("Open", H5E_BADVALUE, "invalid file name");
    return nullptr;
  }
  if (maxaddr == 0 || maxaddr == HADDR_UNDEF || maxaddr > kMaxAddress) {
    Push("Open", H5E_BADRANGE, "bogus maxaddr");
    return nullptr;
  }
  int o_flags = (flags & H5F_ACC_RDWR) ? O_RDWR : O_RDONLY;
  if (flags & H5F_ACC_TRUNC) o_flags |= O_TRUNC;
  if (flags & H5F_ACC_CREAT) o_flags |= O_CREAT;
  if (flags & H5F_ACC_EXCL) o_flags |= O_EXCL;
  // A file endocp creates is never reached through a symbolic link (a planted one would
  // make the write land on its target).
  if (o_flags & O_CREAT) o_flags |= O_NOFOLLOW;
  const int fd = ::open(name, o_flags | O_CLOEXEC, 0666);
  if (fd < 0) {
    PushErrno("Open", H5E_CANTOPENFILE, "unable to open file", errno);
    return nullptr;
  }
  struct stat st {};
  if (fstat(fd, &st) != 0) {
    PushErrno("Open", H5E_BADFILE, "unable to fstat file", errno);
    ::close(fd);
    return nullptr;
  }
  // No exception may leave a callback into libhdf5's C code.
  WriteFile* file = nullptr;
  try {
    file = new WriteFile();  // value-initialised: pub is all zero, as libhdf5 expects
    file->name = new std::string(name);
    const std::lock_guard<std::mutex> lock(refusals_mutex);
    Refusals().erase(*file->name);
  } catch (...) {
    if (file != nullptr) delete file->name;
    delete file;
    Push("Open", H5E_CANTALLOC, "out of memory");
    ::close(fd);
    return nullptr;
  }
  file->fd = fd;
  file->eof = static_cast<haddr_t>(st.st_size);
  file->device = st.st_dev;
  file->inode = st.st_ino;
  return &file->pub;
}

herr_t Close(H5FD_t* pub) {
  auto* file = reinterpret_cast<WriteFile*>(pub);
  const int rc = ::close(file->fd);
  const int err = errno;
  delete file->name;
  delete file;
  if (rc != 0) {
    PushErrno("Close", H5E_CANTCLOSEFILE, "unable to close file", err);
    return -1;
  }
  return 0;
}

int Compare(const H5FD_t* a, const H5FD_t* b) {
  const auto* fa = reinterpret_cast<const WriteFile*>(a);
  const auto* fb = reinterpret_cast<const WriteFile*>(b);
  if (fa->device != fb->device) return fa->device < fb->device ? -1 : 1;
  if (fa->inode != fb->inode) return fa->inode < fb->inode ? -1 : 1;
  return 0;
}

herr_t Query(const H5FD_t* /*file*/, unsigned long* flags) {
  // sec2's features, so that libhdf5 lays the file out exactly as it does with sec2.
  if (flags != nullptr) {
    *flags = H5FD_FEAT_AGGREGATE_METADATA | H5FD_FEAT_ACCUMULATE_METADATA | H5FD_FEAT_DATA_SIEVE |
             H5FD_FEAT_AGGREGATE_SMALLDATA | H5FD_FEAT_POSIX_COMPAT_HANDLE |
             H5FD_FEAT_DEFAULT_VFD_COMPATIBLE;
  }
  return 0;
}

haddr_t GetEoa(const H5FD_t* pub, H5FD_mem_t /*type*/) {
  return reinterpret_cast<const WriteFile*>(pub)->eoa;
}

herr_t SetEoa(H5FD_t* pub, H5FD_mem_t /*type*/, haddr_t addr) {
  reinterpret_cast<WriteFile*>(pub)->eoa = addr;
  return 0;
}

haddr_t GetEof(const H5FD_t* pub, H5FD_mem_t /*type*/) {
  return reinterpret_cast<const WriteFile*>(pub)->eof;
}

herr_t GetHandle(H5FD_t* pub, hid_t /*fapl*/, void** handle) {
  if (handle == nullptr) {
    Push("GetHandle", H5E_BADVALUE, "file handle not valid");
    return -1;
  }
  *handle = &reinterpret_cast<WriteFile*>(pub)->fd;
  return 0;
}

herr_t Read(H5FD_t* pub, H5FD_mem_t /*type*/, hid_t /*dxpl*/, haddr_t addr, size_t size,
            void* buffer) {
  auto* file = reinterpret_cast<WriteFile*>(pub);
  if (Overflows(addr, size) || addr + size > file->eoa) {
    Push("Read", H5E_OVERFLOW, "addr overflow");
    return -1;
  }
  auto* out = static_cast<unsigned char*>(buffer);
  while (size > 0) {
    const ssize_t n = pread(file->fd, out, size, static_cast<off_t>(addr));
    if (n < 0) {
      if (errno == EINTR) continue;
      PushErrno("Read", H5E_READERROR, "file read failed", errno);
      return -1;
    }
    if (n == 0) {  // past the end of the file: zeros, as sec2 gives
      std::memset(out, 0, size);
      break;
    }
    out += n;
    addr += static_cast<haddr_t>(n);
    size -= static_cast<size_t>(n);
  }
  return 0;
}

}  // namespace

// Layout (HDF5 file format spec, "Global Heap"): "GCOL", version 1, 3 reserved bytes, the
// collection size (8 bytes, little-endian); then objects, each a 16-byte header (index 2,
// reference count 2, reserved 4, size 8) and its data padded to 8 bytes; index 0 is the
// free space, which runs to the end.
bool IsGlobalHeapCollection(const unsigned char* buf, size_t size) {
  if (size < 32 || std::memcmp(buf, "GCOL", 4) != 0 || buf[4] != 1) return false;
  uint64_t encoded = 0;
  for (int i = 7; i >= 0; --i) encoded = (encoded << 8) | buf[8 + i];
  return encoded == size;
}

void ZeroGlobalHeapSlack(unsigned char* buf, size_t size) {
  auto read_le = [&](size_t at, int bytes) {
    uint64_t v = 0;
    for (int i = bytes - 1; i >= 0; --i) v = (v << 8) | buf[at + static_cast<size_t>(i)];
    return v;
  };
  size_t at = 16;
  while (at + 16 <= size) {
    const uint64_t index = read_le(at, 2);
    const uint64_t length = read_le(at + 8, 8);
    if (index == 0) {  // the free space: keep its header, clear the rest
      std::memset(buf + at + 16, 0, size - at - 16);
      return;
    }
    const uint64_t padded = (length + 7) / 8 * 8;
    if (length > size || padded > size - at - 16) return;  // not a collection after all
    std::memset(buf + at + 16 + length, 0, padded - length);
    at += 16 + padded;
  }
}

namespace {

herr_t Write(H5FD_t* pub, H5FD_mem_t /*type*/, hid_t /*dxpl*/, haddr_t addr, size_t size,
             const void* buffer) {
  auto* file = reinterpret_cast<WriteFile*>(pub);
  if (Overflows(addr, size) || addr + size > file->eoa) {
    Push("Write", H5E_OVERFLOW, "addr overflow");
    return -1;
  }
  const haddr_t end = addr + size;
  if (!file->refused) {
    const auto* in = static_cast<const unsigned char*>(buffer);
    std::vector<unsigned char> heap;  // a global heap collection with its slack zeroed
    if (IsGlobalHeapCollection(in, size)) {
      heap.assign(in, in + size);
      ZeroGlobalHeapSlack(heap.data(), heap.size());
      in = heap.data();
    }
    while (size > 0) {
      const ssize_t n = pwrite(file->fd, in, size, static_cast<off_t>(addr));
      if (n < 0) {
        if (errno == EINTR) continue;
        const int err = errno;
        file->refused = true;
        Refuse(*file->name, err);
        PushErrno("Write", H5E_WRITEERROR, "file write failed", err);
        return -1;
      }
      in += n;
      addr += static_cast<haddr_t>(n);
      size -= static_cast<size_t>(n);
    }
  }
  if (end > file->eof) file->eof = end;
  return 0;
}

herr_t Truncate(H5FD_t* pub, hid_t /*dxpl*/, hbool_t /*closing*/) {
  auto* file = reinterpret_cast<WriteFile*>(pub);
  if (file->eoa == file->eof) return 0;
  if (!file->refused && ftruncate(file->fd, static_cast<off_t>(file->eoa)) != 0) {
    const int err = errno;
    file->refused = true;
    Refuse(*file->name, err);
    PushErrno("Truncate", H5E_SEEKERROR, "unable to extend file properly", err);
    return -1;
  }
  file->eof = file->eoa;
  return 0;
}

herr_t Lock(H5FD_t* pub, hbool_t rw) {
  auto* file = reinterpret_cast<WriteFile*>(pub);
  if (flock(file->fd, (rw ? LOCK_EX : LOCK_SH) | LOCK_NB) != 0) {
    if (errno == ENOSYS) return 0;  // a filesystem without locks: as sec2 can be told to
    PushErrno("Lock", H5E_CANTLOCKFILE, "unable to lock file", errno);
    return -1;
  }
  return 0;
}

herr_t Unlock(H5FD_t* pub) {
  auto* file = reinterpret_cast<WriteFile*>(pub);
  if (flock(file->fd, LOCK_UN) != 0 && errno != ENOSYS) {
    PushErrno("Unlock", H5E_CANTUNLOCKFILE, "unable to unlock file", errno);
    return -1;
  }
  return 0;
}

H5FD_class_t MakeClass() {
  H5FD_class_t c;
  std::memset(&c, 0, sizeof(c));
  c.name = "endocp_write";
  c.maxaddr = kMaxAddress;
  c.fc_degree = H5F_CLOSE_WEAK;
  c.open = Open;
  c.close = Close;
  c.cmp = Compare;
  c.query = Query;
  c.get_eoa = GetEoa;
  c.set_eoa = SetEoa;
  c.get_eof = GetEof;
  c.get_handle = GetHandle;
  c.read = Read;
  c.write = Write;
  c.truncate = Truncate;
  c.lock = Lock;
  c.unlock = Unlock;
  const H5FD_mem_t map[] = H5FD_FLMAP_DICHOTOMY;
  std::memcpy(c.fl_map, map, sizeof(map));
  return c;
}

herr_t SetWriteDriver(hid_t fapl) {
  static const H5FD_class_t kClass = MakeClass();
  static const hid_t driver = H5FDregister(&kClass);
  if (driver < 0) return -1;
  return H5Pset_driver(fapl, driver, nullptr);
}

}  // namespace

herr_t SetWriterAccess(hid_t fapl) {
  if (H5Pset_fclose_degree(fapl, H5F_CLOSE_STRONG) < 0) return -1;
  return SetWriteDriver(fapl);
}

void ThrowIfWriteRefused(const std::string& opened_path, const std::string& file,
                         const std::string& what, const char* op) {
  int err = 0;
  {
    const std::lock_guard<std::mutex> lock(refusals_mutex);
    const auto it = Refusals().find(opened_path);
    if (it == Refusals().end()) return;
    err = it->second;
    Refusals().erase(it);
  }
  std::string plain = DescribeWriteErrno(err);
  if (plain.empty()) plain = std::strerror(err);
  throw WriteFailure("cannot write '" + file + "' (" + what + ", " + op + "): " + plain);
}

}  // namespace endocp::h5
