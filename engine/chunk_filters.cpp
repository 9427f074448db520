// Shuffle, deflate and Fletcher-32 for one chunk, as HDF5's filters store it.
#include "engine/chunk_filters.h"

#include <libdeflate.h>

#include <cstring>
#include <stdexcept>
#include <string>

#include <fmt/format.h>

namespace endocp {
namespace {

// Byte j of element i goes to position j·n + i: the high bytes of all doubles end up next
// to each other, where deflate finds their repeats.
void Shuffle(const unsigned char* src, size_t size, size_t word, unsigned char* dst) {
  const size_t n = size / word;
  for (size_t j = 0; j < word; ++j) {
    unsigned char* out = dst + j * n;
    const unsigned char* in = src + j;
    for (size_t i = 0; i < n; ++i) out[i] = in[i * word];
  }
  // A tail shorter than one word stays as it is (HDF5 copies it unchanged).
  std::memcpy(dst + n * word, src + n * word, size - n * word);
}

}  // namespace

uint32_t Fletcher32(const unsigned char* data, size_t size) {
  // Each block of at most 360 words keeps both sums below 2^32 before they are folded.
  constexpr size_t kBlockWords = 360;
  uint32_t a = 0, b = 0;
  size_t words = size / 2;
  while (words > 0) {
    const size_t block = words < kBlockWords ? words : kBlockWords;
    words -= block;
    for (size_t i = 0; i < block; ++i, data += 2) {
      a += (static_cast<uint32_t>(data[0]) << 8) | data[1];
      b += a;
    }
    a = (a & 0xffff) + (a >> 16);
    b = (b & 0xffff) + (b >> 16);
  }
  if (size % 2 != 0) {
    a += static_cast<uint32_t>(data[0]) << 8;
    b += a;
    a = (a & 0xffff) + (a >> 16);
    b = (b & 0xffff) + (b >> 16);
  }
  a = (a & 0xffff) + (a >> 16);
  b = (b & 0xffff) + (b >> 16);
  return (b << 16) | a;
}

void ChunkEncoder::CompressorDeleter::operator()(libdeflate_compressor* c) const {
  libdeflate_free_compressor(c);
}

ChunkEncoder::ChunkEncoder() = default;
ChunkEncoder::~ChunkEncoder() = default;

void ChunkEncoder::Encode(const ChunkFilters& filters, const unsigned char* raw, size_t size,
                          ByteBuffer& out) {
  const unsigned char* data = raw;
  if (filters.element_size > 1 && size > filters.element_size) {
    shuffled_.resize(size);
    Shuffle(raw, size, filters.element_size, shuffled_.data());
    data = shuffled_.data();
  }
  size_t stored = size;
  if (filters.deflate_level > 0) {
    // A zlib stream (RFC 1950), which HDF5's deflate filter inflates with zlib. The
    // compressor is kept between chunks; it is rebuilt only when the level changes.
    if (!compressor_ || compressor_level_ != filters.deflate_level) {
      compressor_.reset(libdeflate_alloc_compressor(filters.deflate_level));
      compressor_level_ = compressor_ ? filters.deflate_level : -1;
      if (!compressor_) {
        throw std::runtime_error(fmt::format(
            "deflate: no compressor for level {} (out of memory or level outside 1..12)",
            filters.deflate_level));
      }
    }
    const size_t bound = libdeflate_zlib_compress_bound(compressor_.get(), size);
    out.resize(bound + 4);
    stored = libdeflate_zlib_compress(compressor_.get(), data, size, out.data(), bound);
    if (stored == 0) {
      throw std::runtime_error(
          fmt::format("deflate of a {}-byte chunk failed (output over its bound)", size));
    }
  } else {
    out.resize(size + 4);
    std::memcpy(out.data(), data, size);
  }
  if (filters.fletcher32) {
    const uint32_t sum = Fletcher32(out.data(), stored);
    for (int i = 0; i < 4; ++i) out[stored + static_cast<size_t>(i)] = static_cast<unsigned char>(sum >> (8 * i));
    stored += 4;
  }
  out.resize(stored);
}

}  // namespace endocp
