// Checks of a dataset's storage layout made before libhdf5 reads its data: the chunk index
// and the chunk sizes it records.
//
// Fletcher-32 covers a chunk's bytes, not the index that says which chunk is where. A
// damaged index entry (a flipped key) makes a chunk vanish from its place, and libhdf5 then
// reads the fill value, zeros, without an error; a damaged size makes its Fletcher-32
// filter read before the buffer it was given (a 2-byte chunk crashed every reader). So
// every reader and `endocp verify` check, for every chunked dataset, that:
//   - every chunk the extent implies exists, and no other (endocp writes every chunk);
//   - each was stored with every filter of the pipeline (filter mask 0);
//   - its size is plausible for the pipeline: exactly the chunk's bytes (+ 4 for the
//     checksum) without compression, between a deflate stream's least and greatest size
//     with it;
//   - it lies inside the file, and no two chunks overlap.
// For a contiguous dataset with storage, its bytes must lie inside the file.
// Include it only from .cpp files: it pulls in <hdf5.h>.
#pragma once

#include <hdf5.h>

#include <cstdint>
#include <string>
#include <vector>

namespace endocp::h5 {

// The bytes [first, first + size) of the file that hold a dataset's stored data.
struct StoredExtent {
  uint64_t first = 0;
  uint64_t size = 0;
};

// "" when the storage of the open dataset `dset` passes every check above, else what is
// wrong, in words that follow "<file>: dataset '<name>': ", e.g. "damaged chunk index: no
// chunk at element (0, 0, 0) (the file is damaged)". Reads only the index (one lookup per
// chunk), never the data. Appends the dataset's stored extents to `extents` when given.
// Clears the HDF5 error stack.
std::string StorageProblem(hid_t dset, std::vector<StoredExtent>* extents = nullptr);

// The global heap, where libhdf5 keeps variable-length values (the dimension lists of
// dimension scales), carries no checksum, and a damaged object size in it makes libhdf5
// read past its buffers (a crash, or a hang). This reads it without libhdf5: every
// collection found by its signature ("GCOL", version 1) among the bytes of the
// `file_size`-byte file `path` that are not stored data (`data`: every dataset's
// StoredExtent), checked as the file format defines it (its size inside the file, each
// object's 16-byte header and padded data inside the collection, no object index twice,
// the free-space object last). Returns "" and appends every object's data to `objects`,
// or what is wrong with the first collection that is not well formed.
struct HeapObject {
  uint64_t collection = 0;          // the collection's address
  unsigned index = 0;               // the object's index in it
  std::vector<unsigned char> data;  // its bytes (without the padding)
};
std::string ReadGlobalHeap(const std::string& path, uint64_t file_size,
                           std::vector<StoredExtent> data, std::vector<HeapObject>* objects);

// Throws DamagedData "<file>: <what>: <StorageProblem>" if there is a problem.
void RequireSoundStorage(hid_t dset, const std::string& file, const std::string& what);

}  // namespace endocp::h5
