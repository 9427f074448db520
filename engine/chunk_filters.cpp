// Shuffle, deflate and Fletcher-32 for one chunk, byte-identical to HDF5's filters.
#include "engine/chunk_filters.h"

#include <zlib.h>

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

struct ChunkEncoder::Zlib {
  z_stream stream{};
  bool ready = false;
  ~Zlib() {
    if (ready) deflateEnd(&stream);
  }
};

ChunkEncoder::ChunkEncoder() : zlib_(std::make_unique<Zlib>()) {}
ChunkEncoder::~ChunkEncoder() = default;

void ChunkEncoder::Encode(const ChunkFilters& filters, const unsigned char* raw, size_t size,
                          std::vector<unsigned char>& out) {
  const unsigned char* data = raw;
  if (filters.element_size > 1 && size > filters.element_size) {
    shuffled_.resize(size);
    Shuffle(raw, size, filters.element_size, shuffled_.data());
    data = shuffled_.data();
  }
  size_t stored = size;
  if (filters.deflate_level > 0) {
    // compress2(level) is deflateInit(level) + one deflate(Z_FINISH) when the output has
    // room; deflateReset gives the same stream state without reallocating it.
    z_stream& z = zlib_->stream;
    int rc = Z_OK;
    if (!zlib_->ready || zlib_level_ != filters.deflate_level) {
      if (zlib_->ready) deflateEnd(&z);
      z = z_stream{};
      zlib_->ready = false;
      rc = deflateInit(&z, filters.deflate_level);
      zlib_->ready = rc == Z_OK;
      zlib_level_ = filters.deflate_level;
    } else {
      rc = deflateReset(&z);
    }
    const size_t bound = compressBound(static_cast<uLong>(size));
    out.resize(bound + 4);
    if (rc == Z_OK) {
      z.next_in = const_cast<Bytef*>(data);
      z.avail_in = static_cast<uInt>(size);
      z.next_out = out.data();
      z.avail_out = static_cast<uInt>(bound);
      rc = deflate(&z, Z_FINISH);
    }
    if (rc != Z_STREAM_END) {
      throw std::runtime_error(fmt::format("deflate of a {}-byte chunk failed (zlib status {})",
                                           size, rc));
    }
    stored = static_cast<size_t>(z.total_out);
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
