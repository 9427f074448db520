#include "common/hdf5_storage_check.h"

#include <sys/stat.h>

#include <algorithm>
#include <cstdio>
#include <cstring>
#include <cstdint>
#include <string>
#include <utility>
#include <vector>

#include <fmt/format.h>
#include <fmt/ranges.h>

#include "common/hdf5_handle.h"

namespace endocp::h5 {
namespace {

constexpr int kMaxRank = 32;  // H5S_MAX_RANK

// The file's size on disk, or 0 when it cannot be told (then nothing is checked against it).
uint64_t FileSize(hid_t obj) {
  const hid_t file = H5Iget_file_id(obj);
  if (file < 0) return 0;
  Handle closer(file, H5Fclose);
  const ssize_t n = H5Fget_name(file, nullptr, 0);
  if (n <= 0) return 0;
  std::string name(static_cast<size_t>(n) + 1, '\0');
  if (H5Fget_name(file, name.data(), name.size()) < 0) return 0;
  name.resize(static_cast<size_t>(n));
  struct stat st {};
  if (stat(name.c_str(), &st) != 0) return 0;
  return static_cast<uint64_t>(st.st_size);
}

// The filters of a dataset's pipeline that decide a stored chunk's size.
struct Pipeline {
  bool checksum = false;  // Fletcher-32: 4 bytes after the data
  bool deflate = false;
  bool other = false;     // a filter endocp never writes (its sizes are not known)
};

Pipeline ReadPipeline(hid_t dcpl) {
  Pipeline p;
  const int n = H5Pget_nfilters(dcpl);
  for (int i = 0; i < n; ++i) {
    unsigned flags = 0;
    size_t nelmts = 0;
    unsigned config = 0;
    const H5Z_filter_t id = H5Pget_filter2(dcpl, static_cast<unsigned>(i), &flags, &nelmts,
                                           nullptr, 0, nullptr, &config);
    if (id == H5Z_FILTER_FLETCHER32) {
      p.checksum = true;
    } else if (id == H5Z_FILTER_DEFLATE) {
      p.deflate = true;
    } else if (id != H5Z_FILTER_SHUFFLE) {
      p.other = true;
    }
  }
  return p;
}

std::string Damaged(const std::string& what) {
  return "damaged chunk index: " + what + " (the file is damaged)";
}

std::string ChunkedProblem(hid_t dset, hid_t dcpl, hid_t space, size_t element,
                           std::vector<StoredExtent>* stored_extents) {
  const int rank = H5Sget_simple_extent_ndims(space);
  if (rank < 1 || rank > kMaxRank) return Damaged(fmt::format("rank {}", rank));
  hsize_t dims[kMaxRank] = {}, chunk[kMaxRank] = {};
  if (H5Sget_simple_extent_dims(space, dims, nullptr) < 0 || H5Pget_chunk(dcpl, rank, chunk) != rank)
    return Damaged("the extent or the chunk shape cannot be read");
  uint64_t expected = 1, chunk_elements = 1;
  for (int i = 0; i < rank; ++i) {
    if (chunk[i] == 0) return Damaged("a chunk dimension of 0");
    expected *= dims[i] == 0 ? 0 : (dims[i] + chunk[i] - 1) / chunk[i];
    chunk_elements *= chunk[i];
  }
  hsize_t stored = 0;
  if (H5Dget_num_chunks(dset, space, &stored) < 0)
    return Damaged("the index cannot be read: " + TakeHdf5Error());
  if (stored != expected) {
    return Damaged(fmt::format("{} chunks stored where the extent ({}) implies {}", stored,
                               fmt::join(dims, dims + rank, " x "), expected));
  }
  if (expected == 0) return "";
  const Pipeline pipe = ReadPipeline(dcpl);
  const uint64_t raw = chunk_elements * element;
  const uint64_t tail = pipe.checksum ? 4 : 0;
  // zlib's compressBound (n + n/4096 + n/16384 + n/2^25 + 13) with room to spare; a
  // stream holds at least its 2-byte header, one block and its 4-byte Adler-32.
  const uint64_t least = pipe.deflate ? 8 + tail : raw + tail;
  const uint64_t most = pipe.deflate ? raw + raw / 1024 + 64 + tail : raw + tail;
  const uint64_t file_size = FileSize(dset);

  std::vector<std::pair<uint64_t, uint64_t>> extents;  // (address, size), one per chunk
  extents.reserve(static_cast<size_t>(expected));
  hsize_t at[kMaxRank] = {};  // the chunk's first element, in row-major chunk order
  for (uint64_t c = 0; c < expected; ++c) {
    unsigned mask = 0;
    haddr_t addr = HADDR_UNDEF;
    hsize_t size = 0;
    const auto where = [&] { return fmt::format("({})", fmt::join(at, at + rank, ", ")); };
    if (H5Dget_chunk_info_by_coord(dset, at, &mask, &addr, &size) < 0)
      return Damaged("the chunk at element " + where() + " cannot be looked up");
    if (addr == HADDR_UNDEF) return Damaged("no chunk at element " + where());
    // The lookup H5Dread makes (H5Dget_chunk_storage_size shares it): a damaged key that
    // only it trips over reads the chunk as the fill value.
    hsize_t read_size = 0;
    if (H5Dget_chunk_storage_size(dset, at, &read_size) < 0 || read_size != size)
      return Damaged("the chunk at element " + where() + " is not found where a read looks");
    if (mask != 0)
      return Damaged(fmt::format("the chunk at element {} skips filters (mask {:#x})", where(), mask));
    if (!pipe.other && (size < least || size > most)) {
      return Damaged(fmt::format("the chunk at element {} has {} bytes where {} hold", where(),
                                 size,
                                 least == most ? fmt::format("{}", least)
                                               : fmt::format("{} to {}", least, most)));
    }
    if (size == 0 || addr > UINT64_MAX - size || (file_size > 0 && addr + size > file_size)) {
      return Damaged(fmt::format("the chunk at element {} ({} bytes at {}) lies outside the "
                                 "{}-byte file", where(), size, addr, file_size));
    }
    extents.emplace_back(addr, size);
    for (int i = rank - 1; i >= 0; --i) {  // the next chunk's first element
      at[i] += chunk[i];
      if (at[i] < dims[i]) break;
      at[i] = 0;
    }
  }
  std::sort(extents.begin(), extents.end());
  for (size_t i = 1; i < extents.size(); ++i) {
    if (extents[i - 1].first + extents[i - 1].second > extents[i].first)
      return Damaged(fmt::format("two chunks overlap at byte {}", extents[i].first));
  }
  if (stored_extents != nullptr)
    for (const auto& [addr, size] : extents) stored_extents->push_back({addr, size});
  return "";
}

}  // namespace

std::string StorageProblem(hid_t dset, std::vector<StoredExtent>* extents) {
  Handle dcpl(H5Dget_create_plist(dset), H5Pclose);
  Handle space(H5Dget_space(dset), H5Sclose);
  Handle type(H5Dget_type(dset), H5Tclose);
  std::string problem;
  if (!dcpl.valid() || !space.valid() || !type.valid()) {
    problem = "its header cannot be read: " + TakeHdf5Error();
  } else {
    const size_t element = H5Tget_size(type.get());
    const H5D_layout_t layout = H5Pget_layout(dcpl.get());
    if (layout == H5D_CHUNKED) {
      problem = ChunkedProblem(dset, dcpl.get(), space.get(), element, extents);
    } else if (layout == H5D_CONTIGUOUS) {
      const haddr_t addr = H5Dget_offset(dset);  // HADDR_UNDEF: no storage allocated
      const hssize_t points = H5Sget_simple_extent_npoints(space.get());
      const uint64_t bytes = points > 0 ? static_cast<uint64_t>(points) * element : 0;
      const uint64_t file_size = FileSize(dset);
      if (addr != HADDR_UNDEF && file_size > 0 &&
          (addr > file_size || bytes > file_size - addr)) {
        problem = fmt::format("its {} bytes at {} lie outside the {}-byte file (the file is "
                              "damaged)", bytes, addr, file_size);
      } else if (addr != HADDR_UNDEF && extents != nullptr) {
        extents->push_back({addr, bytes});
      }
    }
  }
  H5Eclear2(H5E_DEFAULT);
  return problem;
}

namespace {

uint64_t ReadLe(const unsigned char* p, int bytes) {
  uint64_t v = 0;
  for (int i = bytes - 1; i >= 0; --i) v = (v << 8) | p[i];
  return v;
}

// What is wrong with the collection whose signature is at byte `at` of `bytes` (the file's
// bytes from `at` on, at most the collection's size), or "".
std::string CollectionProblem(const std::vector<unsigned char>& bytes, uint64_t at,
                              uint64_t file_size, std::vector<HeapObject>* objects) {
  const auto bad = [&](const std::string& what) {
    return fmt::format("damaged global heap collection at byte {}: {} (the file is damaged)", at,
                       what);
  };
  if (bytes.size() < 16) return bad("cut short by the end of the file");
  const uint64_t size = ReadLe(bytes.data() + 8, 8);
  constexpr uint64_t kSmallest = 4096;  // libhdf5 never makes a smaller collection
  constexpr uint64_t kLargest = uint64_t{1} << 24;  // endocp's are 4 KiB
  if (size < kSmallest || size > kLargest || size > file_size - at)
    return bad(fmt::format("a size of {} bytes", size));
  if (bytes.size() < size) return bad("cut short by the end of the file");
  std::vector<bool> used(65536, false);
  uint64_t pos = 16;
  while (true) {
    if (pos + 16 > size) return bad(fmt::format("an object header at offset {} past its end", pos));
    const uint64_t index = ReadLe(bytes.data() + pos, 2);
    const uint64_t length = ReadLe(bytes.data() + pos + 8, 8);
    if (index == 0) {  // the free space, which runs to the end
      if (length != size - pos) return bad(fmt::format("{} bytes of free space at offset {}", length, pos));
      return "";
    }
    if (used[index]) return bad(fmt::format("object {} twice", index));
    used[index] = true;
    const uint64_t room = size - pos - 16;
    if (length > room || (length + 7) / 8 * 8 > room)
      return bad(fmt::format("object {} of {} bytes at offset {}", index, length, pos));
    const auto* begin = bytes.data() + pos + 16;
    objects->push_back({at, static_cast<unsigned>(index), {begin, begin + length}});
    pos += 16 + (length + 7) / 8 * 8;
    if (pos == size) return "";  // full: no free-space object
  }
}

}  // namespace

std::string ReadGlobalHeap(const std::string& path, uint64_t file_size,
                           std::vector<StoredExtent> data, std::vector<HeapObject>* objects) {
  std::sort(data.begin(), data.end(),
            [](const StoredExtent& a, const StoredExtent& b) { return a.first < b.first; });
  // The metadata: the gaps between the stored extents.
  std::vector<std::pair<uint64_t, uint64_t>> gaps;
  uint64_t from = 0;
  for (const StoredExtent& e : data) {
    if (e.first > from) gaps.emplace_back(from, std::min(e.first, file_size));
    from = std::max(from, e.first + e.size);
  }
  if (from < file_size) gaps.emplace_back(from, file_size);

  std::FILE* f = std::fopen(path.c_str(), "rb");
  if (f == nullptr) return "cannot be read to check its global heap";
  const auto read_at = [&](uint64_t at, unsigned char* out, size_t n) {
    return std::fseek(f, static_cast<long>(at), SEEK_SET) == 0 && std::fread(out, 1, n, f) == n;
  };
  constexpr size_t kBlock = size_t{1} << 20;
  constexpr uint64_t kLargest = uint64_t{1} << 24;  // read of one collection, at most
  std::vector<unsigned char> block(kBlock);
  std::string problem;
  for (const auto& [a, b] : gaps) {
    // Blocks overlap by 4 bytes, so a signature across a block boundary is seen once.
    for (uint64_t pos = a; pos + 5 <= b && problem.empty();) {
      const size_t n = static_cast<size_t>(std::min<uint64_t>(kBlock, b - pos));
      if (!read_at(pos, block.data(), n)) {
        problem = "cannot be read to check its global heap";
        break;
      }
      for (size_t i = 0; i + 5 <= n && problem.empty(); ++i) {
        if (block[i] != 'G' || std::memcmp(block.data() + i, "GCOL\x01", 5) != 0) continue;
        const uint64_t at = pos + i;
        std::vector<unsigned char> collection(static_cast<size_t>(std::min(file_size - at, kLargest)));
        if (!read_at(at, collection.data(), collection.size())) collection.resize(0);
        problem = CollectionProblem(collection, at, file_size, objects);
      }
      if (pos + n >= b) break;
      pos += n - 4;
    }
    if (!problem.empty()) break;
  }
  std::fclose(f);
  return problem;
}

void RequireSoundStorage(hid_t dset, const std::string& file, const std::string& what) {
  const std::string problem = StorageProblem(dset);
  if (!problem.empty()) throw DamagedData(file + ": " + what + ": " + problem);
}

}  // namespace endocp::h5
