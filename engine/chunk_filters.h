// HDF5's filter pipeline for one chunk, done by us so that any thread can compress a chunk
// and the writer can store it as it is (H5Dwrite_chunk, filter mask 0). The pipeline is
// HDF5's: shuffle (H5Z_FILTER_SHUFFLE, the same bytes), deflate (a zlib stream, made by
// libdeflate, which writes other bytes than zlib's compress2 but inflates to the same
// data, 2x as fast) and Fletcher-32 (H5_checksum_fletcher32 of the stored bytes,
// appended little-endian), in that order. tests/engine/test_chunk_filters.cpp checks
// that HDF5 reads every encoded chunk back as the data, and that without deflate the
// bytes are HDF5's own.
//
// Threads: a ChunkEncoder is used by one thread at a time; separate encoders run
// concurrently. Allocation: only while its buffers grow to the largest chunk seen.
#pragma once

#include <cstddef>
#include <cstdint>
#include <memory>
#include <new>
#include <utility>
#include <vector>

struct libdeflate_compressor;

namespace endocp {

// An allocator whose value-initialisation does nothing, so that resizing a byte buffer up
// does not zero the bytes it gains (they are written next). Every other operation is
// std::allocator's.
template <typename T>
struct UninitializedAllocator : std::allocator<T> {
  template <typename U>
  struct rebind {
    using other = UninitializedAllocator<U>;
  };
  UninitializedAllocator() = default;
  template <typename U>
  UninitializedAllocator(const UninitializedAllocator<U>&) noexcept {}
  template <typename U>
  void construct(U* p) noexcept {
    ::new (static_cast<void*>(p)) U;  // default-initialised: indeterminate for bytes
  }
  template <typename U, typename... Args>
  void construct(U* p, Args&&... args) {
    ::new (static_cast<void*>(p)) U(std::forward<Args>(args)...);
  }
};

// A chunk's bytes; resize() up leaves the new bytes unset.
using ByteBuffer = std::vector<unsigned char, UninitializedAllocator<unsigned char>>;

// The pipeline of one dataset, as its creation property list sets it.
struct ChunkFilters {
  size_t element_size = 8;  // [bytes] the shuffle's word (1 = the shuffle does nothing)
  int deflate_level = 4;    // deflate level 1..9; 0 = no deflate filter in the pipeline
  bool fletcher32 = true;   // a 4-byte checksum appended last
};

// Fletcher-32 over 16-bit big-endian words, an odd last byte as the high byte of a word,
// with HDF5's folds (every 360 words, after the odd byte, and once more at the end), so
// the value equals H5_checksum_fletcher32's bit for bit.
uint32_t Fletcher32(const unsigned char* data, size_t size);

class ChunkEncoder {
 public:
  ChunkEncoder();
  ~ChunkEncoder();
  ChunkEncoder(const ChunkEncoder&) = delete;
  ChunkEncoder& operator=(const ChunkEncoder&) = delete;

  // Stores in `out` (resized) the filtered chunk to write to disk for the `size` raw bytes
  // at `raw` (a whole chunk, padding included) under `filters`, which HDF5's filters
  // decode back to those bytes. Throws std::runtime_error
  // only if deflate fails (out of memory).
  void Encode(const ChunkFilters& filters, const unsigned char* raw, size_t size,
              ByteBuffer& out);

 private:
  struct CompressorDeleter {
    void operator()(libdeflate_compressor* c) const;
  };
  // Kept between chunks, for the level compressor_level_.
  std::unique_ptr<libdeflate_compressor, CompressorDeleter> compressor_;
  int compressor_level_ = -1;
  ByteBuffer shuffled_;  // (size) the shuffle's output
};

}  // namespace endocp
