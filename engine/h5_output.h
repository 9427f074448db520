// The public HDF5 writer: H5Output (one output file) and EpisodeSetWriter (one set in it).
//
// One file, one group per episode set, columnar chunked datasets written by a single writer
// in episode-index order. Layout: docs/file_format.md; the reader is
// engine/episode_set_reader.h.
//
// Crash safety: everything is written to "<out>.tmp-<pid>" beside the final path; Commit()
// flushes, fsyncs and renames it into place. A destroyed, uncommitted output removes its
// temporary file, so a failed run never leaves a truncated file at the final path.
#pragma once

#include <cstdint>
#include <functional>
#include <memory>
#include <string>
#include <vector>

#include "common/bounds.h"
#include "engine/episode_record.h"
#include "engine/h5_metadata.h"

namespace endocp {

struct H5Settings {
  int chunk_rows = 1024;   // rows per chunk of the per-step datasets
  int deflate_level = 4;   // gzip level 0..9 (0 = no compression); shuffle is always on
  // Fletcher-32 checksum on every dataset (after shuffle and deflate), checked by HDF5 on
  // every read; a damaged chunk then fails to read instead of giving wrong numbers.
  bool checksum = true;
  // Episode-set chunks are filtered by us (engine/chunk_filters.h, on whichever thread
  // calls EpisodeChunks::Encode) and stored as they are with H5Dwrite_chunk. false: rows
  // go to H5Dwrite and HDF5 filters them on the writer's thread; the file is the same byte
  // for byte (the reference the tests compare the direct path with).
  bool direct_chunk_write = true;

  // At most 65536 rows: a chunk of N = 8, H = 30 predictions is then 240 MiB, below the
  // readers' 256 MiB cap (docs/fuzzing.md, F5).
  static constexpr Bounds kChunkRowsBounds = Bounds::Closed(1, 65536);
  static constexpr Bounds kDeflateLevelBounds = Bounds::Closed(0, 9);  // gzip's levels

  void Validate() const {  // throws std::invalid_argument naming the field
    RequireIn(chunk_rows, kChunkRowsBounds, "H5Settings.chunk_rows");
    RequireIn(deflate_level, kDeflateLevelBounds, "H5Settings.deflate_level");
  }
};

// The chunks of an episode set that one episode completes, copied out of the writer so
// that another thread can compress them. EpisodeSetWriter::NewChunks makes them.
class EpisodeChunks {
 public:
  virtual ~EpisodeChunks() = default;
  // Applies each dataset's filters (shuffle, deflate, Fletcher-32) to the staged chunks.
  // Any thread; different objects concurrently. Allocates only while buffers grow.
  virtual void Encode() = 0;
};

class EpisodeSetWriter {
 public:
  virtual ~EpisodeSetWriter() = default;
  // Appends one episode; episodes must arrive with episode_index 0, 1, 2, … in order.
  // Throws std::runtime_error (naming the dataset) if HDF5 fails, after which the set
  // refuses further use; std::invalid_argument if the record's index or shape is wrong
  // (nothing is written then).
  virtual void Append(const EpisodeRecord& record) = 0;

  // Append in three steps, so that the compression runs off the writer's thread:
  //   Stage(record, chunks)         in episode order, one call at a time, any thread;
  //   chunks.Encode()               any thread, concurrently for different objects;
  //   AppendStaged(record, chunks)  in episode order, where Append would be called.
  // The file gets exactly the bytes Append gives. Stage throws std::invalid_argument as
  // Append does (nothing staged then), AppendStaged throws as Append does. A writer that
  // cannot split its appends returns null from NewChunks and is only given Append.
  virtual std::unique_ptr<EpisodeChunks> NewChunks() { return nullptr; }
  virtual void Stage(const EpisodeRecord& record, EpisodeChunks& chunks) {
    (void)record;
    (void)chunks;
  }
  virtual void AppendStaged(const EpisodeRecord& record, EpisodeChunks& chunks) {
    (void)chunks;
    Append(record);
  }
  // Writes the closing datasets (episode_offset is kept current on every Append).
  // H5Output::Commit finishes sets that were not finished; a second Finish does nothing.
  virtual void Finish() = 0;
  virtual int64_t num_episodes() const = 0;
};

// What a run's results are written into: episode sets and run-level content at absolute
// paths. An output file (H5Output) is one; a view of a group of one (GroupView) is another,
// which the protocol of one seed of a multi-seed study writes into.
class H5Content {
 public:
  virtual ~H5Content() = default;
  // group "/" writes the set at the file root (as `simulate` does).
  virtual std::unique_ptr<EpisodeSetWriter> BeginSet(const std::string& group,
                                                     const EpisodeSetInfo& info) = 0;
  // Run-level content beside the episode sets (the `endocp reproduce` run file). Paths are
  // absolute ("/methods/icp/q"); missing parent groups are created. Arrays are written
  // once, compact when small (h5::SetWrittenOnceLayout), row-major with the given dims.
  // Strings are fixed-length and NUL-padded (so files stay byte-reproducible), tagged UTF-8
  // if every value is valid UTF-8 and ASCII (raw bytes) otherwise.
  virtual void WriteDoubles(const std::string& path, const std::vector<int64_t>& dims,
                            const std::vector<double>& values) = 0;
  virtual void WriteInts(const std::string& path, const std::vector<int64_t>& dims,
                         const std::vector<int64_t>& values) = 0;
  virtual void WriteStrings(const std::string& path, const std::vector<std::string>& values) = 0;
  // Self-description of run content (docs/file_format.md, "Self-description"): makes the
  // existing 1-D dataset `path` the dimension scale of its name (its values are the
  // coordinates); and gives dataset `path` the attributes `units` and `long_name` and
  // attaches the scales at `scale_paths` to its axes, in axis order. Call each once per
  // dataset, in a fixed order: the scales' attachment lists keep that order.
  virtual void MarkScale(const std::string& path) = 0;
  virtual void DescribeArray(const std::string& path, const std::string& units,
                             const std::string& long_name,
                             const std::vector<std::string>& scale_paths) = 0;
  // Attributes of group `group` (created if missing); an existing attribute is replaced.
  virtual void SetStringAttr(const std::string& group, const std::string& name,
                             const std::string& value) = 0;
  virtual void SetDoubleAttr(const std::string& group, const std::string& name, double value) = 0;
  virtual void SetIntAttr(const std::string& group, const std::string& name, int64_t value) = 0;
  virtual void SetIntArrayAttr(const std::string& group, const std::string& name,
                               const std::vector<int64_t>& values) = 0;
  // Calls `write` with the HDF5 id (an hid_t) of group `path`, created if missing, for
  // content that another library writes (LSTM models). The id is valid only during the call.
  virtual void WithGroup(const std::string& path, const std::function<void(int64_t)>& write) = 0;

  // Copies group `src_group` of the HDF5 file `src_file` (everything in it: datasets,
  // attributes, subgroups) to the absolute path `dst_group` of this file; missing parents
  // are created. Used to assemble a run file from journal units.
  virtual void CopyGroup(const std::string& src_file, const std::string& src_group,
                         const std::string& dst_group) = 0;
};

// One output file: its content, and its life (the provenance, the atomic commit).
class H5Output : public H5Content {
 public:
  // Creates the temporary file next to final_path. Throws OutputRefused with the path and
  // reason if the directory is missing or not writable, or final_path is not a regular file.
  static std::unique_ptr<H5Output> Create(const std::string& final_path,
                                          const H5Settings& settings);
  virtual void WriteProvenance(const RunProvenance& provenance) = 0;
  // Closes, fsyncs and atomically renames to the final path.
  virtual void Commit() = 0;
  virtual const std::string& temp_path() const = 0;
};

// A view of `base` in which every absolute path is inside `group` ("/x" -> "<group>/x",
// "/" -> "<group>"): what RunProtocol writes for one seed of a multi-seed study, in the
// single-seed layout inside /seeds/<seed>. The base must outlive the view.
std::unique_ptr<H5Content> GroupView(H5Content& base, const std::string& group);

// Version of the HDF5 library linked in, e.g. "1.10.8".
std::string Hdf5Version();

// Call first in main(): stops libhdf5 from closing files still open at exit. With HDF5's
// default driver, a file whose write failed (disk full, file-size limit) could stay open
// after its close failed, and libhdf5's own close of it at exit crashed (SIGSEGV in
// H5F__close_cb). endocp's writers now use their own driver (common/hdf5_write_driver.h),
// whose close always finishes, so this is a second guard; our writers close and remove
// their files themselves on every path, so nothing is lost by skipping it.
void DisableHdf5CloseAtExit();

}  // namespace endocp
