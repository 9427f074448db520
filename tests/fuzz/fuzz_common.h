// Shared pieces of the fuzz targets (docs/fuzzing.md): a little-endian byte reader for
// recipes, a scratch directory whose file names are not valid UTF-8, the oracle applied
// to every error message, and the "finding" exit.
//
// The oracle: a reader may refuse its input only with a std::exception whose message
// names the file it was given. Anything else is a finding and aborts, so libFuzzer saves
// the input and the corpus runner fails: a crash, a sanitizer report, a hang (libFuzzer's
// -timeout, the runner's alarm), std::bad_alloc (an allocation the file made unbounded),
// or a message without the file name.
#pragma once

#include <fcntl.h>
#include <stdlib.h>
#include <sys/stat.h>
#include <unistd.h>

#include <cstdint>
#include <cstdio>
#include <cstdlib>
#include <cstring>
#include <exception>
#include <new>
#include <string>
#include <vector>

namespace endocp::fuzz {

// Whether this is an AddressSanitizer build (GCC defines the macro, clang the feature):
// its shadow memory needs address space, so address-space caps are left off.
#if defined(__SANITIZE_ADDRESS__)
inline constexpr bool kAsanBuild = true;
#elif defined(__has_feature)
#if __has_feature(address_sanitizer)
inline constexpr bool kAsanBuild = true;
#else
inline constexpr bool kAsanBuild = false;
#endif
#else
inline constexpr bool kAsanBuild = false;
#endif

// Prints the finding and aborts (libFuzzer then writes the input to crash-<sha1>).
[[noreturn]] inline void Finding(const std::string& what) {
  std::fprintf(stderr, "\n==endocp-fuzz== FINDING: %s\n", what.c_str());
  std::fflush(stderr);
  std::abort();
}

// Reads fixed-size little-endian fields; past the end every field reads as 0, which every
// recipe maps to its valid choice, so a short input is a mostly valid file.
class ByteReader {
 public:
  ByteReader(const uint8_t* data, size_t size) : data_(data), size_(size) {}
  template <class T>
  void Field(T& out) {
    uint64_t v = 0;
    for (size_t i = 0; i < sizeof(T); ++i) {
      if (pos_ < size_) v |= static_cast<uint64_t>(data_[pos_]) << (8 * i);
      ++pos_;
    }
    out = static_cast<T>(v);
  }
  size_t consumed() const { return pos_ < size_ ? pos_ : size_; }

 private:
  const uint8_t* data_;
  size_t size_;
  size_t pos_ = 0;
};

class ByteWriter {
 public:
  template <class T>
  void Field(T& in) {
    const auto v = static_cast<uint64_t>(in);
    for (size_t i = 0; i < sizeof(T); ++i) bytes_.push_back(static_cast<uint8_t>(v >> (8 * i)));
  }
  // The bytes with trailing zeros dropped (they read back as zeros).
  std::vector<uint8_t> Trimmed() const {
    std::vector<uint8_t> out = bytes_;
    while (!out.empty() && out.back() == 0) out.pop_back();
    return out;
  }

 private:
  std::vector<uint8_t> bytes_;
};

// One scratch directory per process. File names carry the bytes 0xff 0xfe (never valid
// UTF-8), so every fuzzed read also checks that non-UTF-8 paths work and are reported
// byte for byte.
class Scratch {
 public:
  Scratch() {
    const char* tmp = std::getenv("TMPDIR");
    std::string pattern = std::string(tmp != nullptr && *tmp != '\0' ? tmp : "/tmp") +
                          "/endocp_fuzz_XXXXXX";
    if (mkdtemp(pattern.data()) == nullptr) Finding("mkdtemp failed for " + pattern);
    dir_ = pattern;
  }
  ~Scratch() {
    for (const std::string& f : made_) unlink(f.c_str());
    rmdir(dir_.c_str());
  }
  Scratch(const Scratch&) = delete;
  Scratch& operator=(const Scratch&) = delete;

  // "<dir>/<stem>-\xff\xfe<ext>"; the file is removed when the process ends.
  std::string File(const std::string& stem, const std::string& ext) {
    std::string path = dir_ + "/" + stem + "-\xff\xfe" + ext;
    for (const std::string& f : made_)
      if (f == path) return path;
    made_.push_back(path);
    return path;
  }
  const std::string& dir() const { return dir_; }

 private:
  std::string dir_;
  std::vector<std::string> made_;
};

inline void WriteBytes(const std::string& path, const void* data, size_t size) {
  const int fd = open(path.c_str(), O_WRONLY | O_CREAT | O_TRUNC | O_CLOEXEC, 0600);
  if (fd < 0) Finding("cannot write scratch file " + path);
  const auto* p = static_cast<const uint8_t*>(data);
  while (size > 0) {
    const ssize_t n = write(fd, p, size);
    if (n <= 0) Finding("short write to scratch file " + path);
    p += n;
    size -= static_cast<size_t>(n);
  }
  close(fd);
}

inline std::vector<uint8_t> ReadBytes(const std::string& path) {
  std::vector<uint8_t> out;
  const int fd = open(path.c_str(), O_RDONLY | O_CLOEXEC);
  if (fd < 0) return out;
  uint8_t buf[1 << 16];
  for (;;) {
    const ssize_t n = read(fd, buf, sizeof(buf));
    if (n <= 0) break;
    out.insert(out.end(), buf, buf + n);
  }
  close(fd);
  return out;
}

// ENDOCP_FUZZ_SAVE=<file> keeps a copy of the file an input was turned into (to inspect
// what a recipe builds, e.g. with h5dump).
inline void MaybeSave(const std::string& path) {
  const char* keep = std::getenv("ENDOCP_FUZZ_SAVE");
  if (keep == nullptr || *keep == '\0') return;
  const std::vector<uint8_t> bytes = ReadBytes(path);
  WriteBytes(keep, bytes.data(), bytes.size());
}

// Runs `read`, which may throw. Accepts std::exception whose message contains `path`;
// anything else is a finding.
// ENDOCP_FUZZ_VERBOSE=1 prints every outcome (to see the messages a corpus produces).
inline bool Verbose() {
  static const bool verbose = std::getenv("ENDOCP_FUZZ_VERBOSE") != nullptr;
  return verbose;
}

template <class F>
void ExpectCleanOutcome(const char* reader, const std::string& path, F&& read) {
  try {
    read();
    if (Verbose()) std::fprintf(stderr, "  %s: ok\n", reader);
  } catch (const std::bad_alloc&) {
    Finding(std::string(reader) + ": std::bad_alloc: the file made an allocation unbounded");
  } catch (const std::exception& e) {
    const std::string message = e.what();
    if (Verbose()) std::fprintf(stderr, "  %s: %s\n", reader, message.c_str());
    if (message.find(path) == std::string::npos)
      Finding(std::string(reader) + ": error message does not name the file: " + message);
  } catch (...) {
    Finding(std::string(reader) + ": threw something that is not a std::exception");
  }
}

}  // namespace endocp::fuzz
