// The H5Output file object: its temporary file, run-level content, group copies and the commit.
#include "engine/h5_output.h"

#include <hdf5.h>
#include <sys/resource.h>
#include <sys/stat.h>
#include <sys/statvfs.h>
#include <unistd.h>

#include <algorithm>
#include <cerrno>
#include <cstdlib>
#include <cstring>
#include <functional>
#include <memory>
#include <stdexcept>
#include <string>
#include <utility>
#include <vector>

#include <fmt/format.h>

#include "common/atomic_file.h"
#include "common/hdf5_write_driver.h"
#include "engine/episode_set_writer.h"
#include "engine/h5_metadata.h"
#include "engine/h5_schema.h"
#include "engine/h5_util.h"

namespace endocp::h5_detail {
namespace {

std::string OutputError(const std::string& path, const std::string& reason) {
  return fmt::format("cannot write output '{}': {}", path, reason);
}

class H5OutputImpl : public H5Output {
 public:
  H5OutputImpl(std::string final_path, std::string temp_path, const H5Settings& settings,
               Handle file)
      : final_path_(std::move(final_path)), temp_path_(std::move(temp_path)),
        settings_(settings), file_(std::move(file)) {}

  ~H5OutputImpl() override {
    if (committed_) return;
    QuietHdf5();
    for (auto& set : sets_) set->Abandon();
    file_.Close();
    unlink(temp_path_.c_str());
  }

  void WriteProvenance(const RunProvenance& p) override {
    QuietHdf5();
    RequireOpen("WriteProvenance");
    if (p.is_shard() && !(p.shard_begin < p.shard_end && p.shard_end <= p.shard_run_episodes)) {
      throw std::invalid_argument(fmt::format(
          "{}: shard range [{}, {}) of a run of {} episodes is not 0 <= A < B <= E", final_path_,
          p.shard_begin, p.shard_end, p.shard_run_episodes));
    }
    const std::string what = "group '/'";
    Handle root(CheckId(H5Gopen2(file_.get(), "/", H5P_DEFAULT), final_path_, what, "H5Gopen2"),
                H5Gclose);
    const hid_t g = root.get();
    WriteStringAttribute(g, final_path_, "/", "version", p.version);
    WriteStringAttribute(g, final_path_, "/", "git_commit", p.git_commit);
    WriteStringAttribute(g, final_path_, "/", "config", p.config_text);
    WriteStringAttribute(g, final_path_, "/", "library_versions", p.library_versions);
    WriteAttribute(g, final_path_, "/", "seed", H5T_STD_U64LE, H5T_NATIVE_UINT64, &p.seed);
    WriteStringAttribute(g, final_path_, "/", "compiler", p.compiler);
    WriteStringAttribute(g, final_path_, "/", "compile_flags", p.compile_flags);
    WriteStringAttribute(g, final_path_, "/", "isa", p.isa);
    WriteIntAttribute(g, final_path_, "/", "format_version", kH5FormatVersion);
    if (p.is_shard()) {
      SetIntArrayAttr("/", kShardRangeAttr, {p.shard_begin, p.shard_end});
      WriteAttribute(g, final_path_, "/", kShardRunEpisodesAttr, H5T_STD_I64LE,
                     H5T_NATIVE_INT64, &p.shard_run_episodes);
    }
  }

  std::unique_ptr<EpisodeSetWriter> BeginSet(const std::string& group,
                                             const EpisodeSetInfo& info) override {
    QuietHdf5();
    RequireOpen("BeginSet");
    const std::string name = NormalizeGroup(group);
    const auto n = static_cast<size_t>(std::max(info.num_agents, 0));
    const auto h = static_cast<size_t>(std::max(info.horizon, 0));
    if (info.num_agents < 1 || info.horizon < 1 || info.q.size() != n * h ||
        info.uses_cp.size() != n || info.first_episode_index < 0) {
      throw std::invalid_argument(fmt::format(
          "{}: episode set '{}': need N >= 1, H >= 1, q of N*H and uses_cp of N values and a "
          "first episode index >= 0; got N = {}, H = {}, {} q values, {} uses_cp values, first "
          "index {}",
          final_path_, name, info.num_agents, info.horizon, info.q.size(), info.uses_cp.size(),
          info.first_episode_index));
    }
    auto core = std::make_shared<SetCore>(file_.get(), final_path_, name, info, settings_);
    sets_.push_back(core);
    return std::make_unique<H5SetWriter>(std::move(core));
  }

  void WriteDoubles(const std::string& path, const std::vector<int64_t>& dims,
                    const std::vector<double>& values) override {
    WriteArray(path, dims, values.size(), H5T_IEEE_F64LE, H5T_NATIVE_DOUBLE, values.data());
  }
  void WriteInts(const std::string& path, const std::vector<int64_t>& dims,
                 const std::vector<int64_t>& values) override {
    WriteArray(path, dims, values.size(), H5T_STD_I64LE, H5T_NATIVE_INT64, values.data());
  }
  void WriteStrings(const std::string& path, const std::vector<std::string>& values) override {
    size_t width = 0;
    Handle type = FixedStringType(values, final_path_, DatasetWhat(path), &width);
    const std::string packed = PackStrings(values, width);
    WriteArray(path, {static_cast<int64_t>(values.size())}, values.size(), type.get(), type.get(),
               packed.data());
    const std::string full = NormalizeGroup(path);
    const size_t slash = full.rfind('/');
    Handle g = Group(slash == 0 ? "/" : full.substr(0, slash));
    MarkEncoding(g.get(), final_path_, full, full.substr(slash + 1).c_str(), type.get());
  }
  void MarkScale(const std::string& path) override {
    Handle dset = OpenDataset(path);
    const std::string full = NormalizeGroup(path);
    MakeScale(dset.get(), final_path_, full, full.substr(full.rfind('/') + 1).c_str(), true);
  }
  void DescribeArray(const std::string& path, const std::string& units,
                     const std::string& long_name,
                     const std::vector<std::string>& scale_paths) override {
    Handle dset = OpenDataset(path);
    const std::string full = NormalizeGroup(path);
    DescribeDataset(dset.get(), final_path_, full, units.c_str(), long_name.c_str());
    std::vector<Handle> scales;
    std::vector<hid_t> ids;
    for (const std::string& s : scale_paths) {
      scales.push_back(OpenDataset(s));
      ids.push_back(scales.back().get());
    }
    AttachScales(dset.get(), final_path_, full, ids);
  }
  void SetStringAttr(const std::string& group, const std::string& name,
                     const std::string& value) override {
    Handle g = Group(group);
    WriteStringAttribute(g.get(), final_path_, group, name.c_str(), value);
  }
  void SetDoubleAttr(const std::string& group, const std::string& name, double value) override {
    Handle g = Group(group);
    WriteAttribute(g.get(), final_path_, group, name.c_str(), H5T_IEEE_F64LE, H5T_NATIVE_DOUBLE,
                   &value);
  }
  void SetIntAttr(const std::string& group, const std::string& name, int64_t value) override {
    Handle g = Group(group);
    WriteAttribute(g.get(), final_path_, group, name.c_str(), H5T_STD_I64LE, H5T_NATIVE_INT64,
                   &value);
  }
  void SetIntArrayAttr(const std::string& group, const std::string& name,
                       const std::vector<int64_t>& values) override {
    Handle g = Group(group);
    const std::string what = fmt::format("attribute '{}' of '{}'", name, group);
    const htri_t exists = H5Aexists(g.get(), name.c_str());
    CheckOk(exists < 0 ? -1 : 0, final_path_, what, "H5Aexists");
    if (exists > 0) CheckOk(H5Adelete(g.get(), name.c_str()), final_path_, what, "H5Adelete");
    const hsize_t n = values.size();
    Handle space(CheckId(n > 0 ? H5Screate_simple(1, &n, nullptr) : H5Screate(H5S_NULL),
                         final_path_, what, "H5Screate"),
                 H5Sclose);
    Handle attr(CheckId(H5Acreate2(g.get(), name.c_str(), H5T_STD_I64LE, space.get(),
                                   H5P_DEFAULT, H5P_DEFAULT),
                        final_path_, what, "H5Acreate2"),
                H5Aclose);
    if (n > 0)
      CheckOk(H5Awrite(attr.get(), H5T_NATIVE_INT64, values.data()), final_path_, what, "H5Awrite");
    CheckOk(attr.Close(), final_path_, what, "H5Aclose");
  }
  void CopyGroup(const std::string& src_file, const std::string& src_group,
                 const std::string& dst_group) override {
    const std::string full = NormalizeGroup(dst_group);
    const size_t slash = full.rfind('/');
    if (full == "/" || slash == std::string::npos)
      throw std::invalid_argument(fmt::format("{}: cannot copy onto '{}'", final_path_, full));
    Handle parent = Group(slash == 0 ? "/" : full.substr(0, slash));
    const std::string what = fmt::format("copy of '{}:{}' to '{}'", src_file, src_group, full);
    Handle src(CheckId(H5Fopen(src_file.c_str(), H5F_ACC_RDONLY, H5P_DEFAULT), final_path_, what,
                       "H5Fopen"),
               H5Fclose);
    RequireRoomFor(src_file, what);
    CheckOk(H5Ocopy(src.get(), src_group.c_str(), parent.get(), full.substr(slash + 1).c_str(),
                    H5P_DEFAULT, H5P_DEFAULT),
            final_path_, what, "H5Ocopy");
    // An episode set's dimension scales are attached again, to the copies.
    Handle copied = Group(full);
    const htri_t is_set = H5Lexists(copied.get(), kOffsetSpec.name, H5P_DEFAULT);
    CheckOk(is_set < 0 ? -1 : 0, final_path_, what, "H5Lexists");
    if (is_set > 0) AttachSetScales(copied.get(), final_path_, full, true);
  }

  void WithGroup(const std::string& path, const std::function<void(int64_t)>& write) override {
    Handle g = Group(path);
    write(static_cast<int64_t>(g.get()));
  }

  void Commit() override {
    QuietHdf5();
    RequireOpen("Commit");
    for (auto& set : sets_) {
      if (!set->finished()) set->Finish();
    }
    const std::string what = fmt::format("file '{}'", temp_path_);
    CheckOk(H5Fflush(file_.get(), H5F_SCOPE_GLOBAL), final_path_, what, "H5Fflush");
    CheckOk(file_.Close(), final_path_, what, "H5Fclose");
    h5::ThrowIfWriteRefused(temp_path_, final_path_, what, "H5Fclose");
    const std::string failure = CommitAtomically(temp_path_, final_path_, &committed_);
    if (!failure.empty()) throw std::runtime_error(OutputError(final_path_, failure));
  }

  const std::string& temp_path() const override { return temp_path_; }

 private:
  // libhdf5 1.10.8 crashes (SIGSEGV in H5T_close_real, from H5D__chunk_copy's cleanup)
  // when a write inside H5Ocopy fails, so a copy starts only when the copied file's size
  // (an upper bound: chunks are copied as they are, metadata is rewritten more compactly)
  // fits both under the file-size limit and in the free space; otherwise it is refused
  // here as the write failure it would become.
  void RequireRoomFor(const std::string& src_file, const std::string& what) {
    struct stat st {};
    if (stat(src_file.c_str(), &st) != 0) return;  // H5Fopen has just read it; let H5Ocopy report
    hsize_t now = 0;  // the output's current size
    if (H5Fget_filesize(file_.get(), &now) < 0) now = 0;
    const uint64_t need = static_cast<uint64_t>(st.st_size) + kCopySlack;
    const uint64_t end = now + need;
    int err = 0;
    rlimit lim{};
    struct statvfs fs {};
    if (getrlimit(RLIMIT_FSIZE, &lim) == 0 && lim.rlim_cur != RLIM_INFINITY && end > lim.rlim_cur)
      err = EFBIG;
    else if (statvfs(temp_path_.c_str(), &fs) == 0 &&
             static_cast<uint64_t>(fs.f_bavail) * fs.f_frsize < need)
      err = ENOSPC;
    if (err != 0)
      throw WriteFailure(fmt::format("cannot write '{}' ({}, reserving {} bytes for H5Ocopy): {}",
                                     final_path_, what, need, DescribeWriteErrno(err)));
  }
  static constexpr uint64_t kCopySlack = 64 * 1024;  // [bytes] metadata beyond the source's

  Handle Group(const std::string& path) {
    QuietHdf5();
    RequireOpen("writing run content");
    const std::string name = NormalizeGroup(path);
    return OpenOrCreateGroup(file_.get(), final_path_, name, fmt::format("group '{}'", name));
  }

  Handle OpenDataset(const std::string& path) {
    QuietHdf5();
    RequireOpen("writing run content");
    const std::string full = NormalizeGroup(path);
    return Handle(CheckId(H5Dopen2(file_.get(), full.c_str(), H5P_DEFAULT), final_path_,
                          DatasetWhat(full), "H5Dopen2"),
                  H5Dclose);
  }

  void WriteArray(const std::string& path, const std::vector<int64_t>& dims, size_t count,
                  hid_t file_type, hid_t mem_type, const void* data) {
    const std::string full = NormalizeGroup(path);
    const size_t slash = full.rfind('/');
    const std::string parent = slash == 0 ? "/" : full.substr(0, slash);
    const std::string leaf = full.substr(slash + 1);
    std::vector<hsize_t> hdims;
    size_t expected = 1;
    for (int64_t d : dims) {
      if (d < 0) throw std::invalid_argument(fmt::format("{}: {}: negative dimension", final_path_, full));
      hdims.push_back(static_cast<hsize_t>(d));
      expected *= static_cast<size_t>(d);
    }
    if (leaf.empty() || expected != count) {
      throw std::invalid_argument(fmt::format("{}: dataset '{}': {} values do not fill {}",
                                              final_path_, full, count, DescribeShape(hdims)));
    }
    Handle g = Group(parent);
    WriteFixedDataset(g.get(), final_path_, full, leaf.c_str(), file_type, mem_type, hdims, data,
                      settings_.checksum);
  }

  void RequireOpen(const char* op) const {
    if (committed_ || !file_.valid()) {
      throw std::logic_error(
          fmt::format("{}: {} called after Commit or a failed Commit", final_path_, op));
    }
  }

  std::string final_path_;
  std::string temp_path_;
  H5Settings settings_;
  Handle file_;
  std::vector<std::shared_ptr<SetCore>> sets_;
  bool committed_ = false;
};

// H5Output::Create: checks the settings and the directory, then creates the temporary file.
std::unique_ptr<H5Output> CreateOutput(const std::string& final_path,
                                       const H5Settings& settings) {
  QuietHdf5();
  if (settings.chunk_rows < 1 || settings.chunk_rows > kMaxChunkRows ||
      settings.deflate_level < 0 || settings.deflate_level > 9) {
    throw std::invalid_argument(fmt::format(
        "{}: H5Settings need chunk_rows 1..65536 and deflate_level 0..9, got {} and {}", final_path,
        settings.chunk_rows, settings.deflate_level));
  }
  if (final_path.empty()) throw OutputRefused(OutputError(final_path, "empty path"));
  const std::string dir = ParentDirectory(final_path);

  // Checked up front so a bad path fails before any simulation runs, with a plain reason
  // rather than HDF5's error stack.
  struct stat st {};
  if (stat(dir.c_str(), &st) != 0) {
    throw OutputRefused(OutputError(
        final_path, fmt::format("directory '{}' does not exist ({})", dir, std::strerror(errno))));
  }
  if (!S_ISDIR(st.st_mode)) {
    throw OutputRefused(OutputError(final_path, fmt::format("'{}' is not a directory", dir)));
  }
  if (access(dir.c_str(), W_OK | X_OK) != 0) {
    throw OutputRefused(OutputError(
        final_path, fmt::format("directory '{}' is not writable ({})", dir, std::strerror(errno))));
  }
  const std::string target = OutputTargetProblem(final_path);
  if (!target.empty()) throw OutputRefused(OutputError(final_path, target));

  const std::string temp_path = TemporaryPathFor(final_path);
  const std::string what = fmt::format("file '{}'", temp_path);
  Handle fcpl(CheckId(H5Pcreate(H5P_FILE_CREATE), final_path, what, "H5Pcreate"), H5Pclose);
  // The file creation list is also the root group's creation list.
  CheckOk(H5Pset_obj_track_times(fcpl.get(), 0), final_path, what, "H5Pset_obj_track_times");
  CheckOk(h5::SetCompactMetadata(fcpl.get(), true) ? 0 : -1, final_path, what, "H5Pset_*_phase_change");
  Handle fapl = MakeFapl(final_path, what, true);
  // Exclusive: the fresh name must not exist, and nothing planted there is followed.
  Handle file(H5Fcreate(temp_path.c_str(), H5F_ACC_EXCL, fcpl.get(), fapl.get()), H5Fclose);
  if (!file.valid()) {
    const std::string detail = TakeHdf5Error();
    const size_t at = detail.find("errno = ");
    const int err = at == std::string::npos ? 0 : std::atoi(detail.c_str() + at + 8);
    if (!DescribeWriteErrno(err).empty()) {
      throw WriteFailure(fmt::format("cannot write '{}' (creating '{}'): {}", final_path,
                                     temp_path, DescribeWriteErrno(err)));
    }
    if (err != 0) throw OutputRefused(UnwritableOutputMessage(final_path, temp_path, err));
    throw OutputRefused(OutputError(final_path, fmt::format("cannot create '{}': {}", temp_path, detail)));
  }
  return std::make_unique<H5OutputImpl>(final_path, temp_path, settings, std::move(file));
}

}  // namespace
}  // namespace endocp::h5_detail

namespace endocp {

std::unique_ptr<H5Output> H5Output::Create(const std::string& final_path,
                                           const H5Settings& settings) {
  return h5_detail::CreateOutput(final_path, settings);
}

namespace {

class GroupContent final : public H5Content {
 public:
  GroupContent(H5Content& base, std::string group) : base_(base), group_(std::move(group)) {}
  std::unique_ptr<EpisodeSetWriter> BeginSet(const std::string& group,
                                             const EpisodeSetInfo& info) override {
    return base_.BeginSet(In(group), info);
  }
  void WriteDoubles(const std::string& path, const std::vector<int64_t>& dims,
                    const std::vector<double>& values) override {
    base_.WriteDoubles(In(path), dims, values);
  }
  void WriteInts(const std::string& path, const std::vector<int64_t>& dims,
                 const std::vector<int64_t>& values) override {
    base_.WriteInts(In(path), dims, values);
  }
  void WriteStrings(const std::string& path, const std::vector<std::string>& values) override {
    base_.WriteStrings(In(path), values);
  }
  void MarkScale(const std::string& path) override { base_.MarkScale(In(path)); }
  void DescribeArray(const std::string& path, const std::string& units,
                     const std::string& long_name,
                     const std::vector<std::string>& scale_paths) override {
    std::vector<std::string> scales;
    for (const std::string& p : scale_paths) scales.push_back(In(p));
    base_.DescribeArray(In(path), units, long_name, scales);
  }
  void SetStringAttr(const std::string& group, const std::string& name,
                     const std::string& value) override {
    base_.SetStringAttr(In(group), name, value);
  }
  void SetDoubleAttr(const std::string& group, const std::string& name, double value) override {
    base_.SetDoubleAttr(In(group), name, value);
  }
  void SetIntAttr(const std::string& group, const std::string& name, int64_t value) override {
    base_.SetIntAttr(In(group), name, value);
  }
  void SetIntArrayAttr(const std::string& group, const std::string& name,
                       const std::vector<int64_t>& values) override {
    base_.SetIntArrayAttr(In(group), name, values);
  }
  void WithGroup(const std::string& path, const std::function<void(int64_t)>& write) override {
    base_.WithGroup(In(path), write);
  }
  void CopyGroup(const std::string& src_file, const std::string& src_group,
                 const std::string& dst_group) override {
    base_.CopyGroup(src_file, src_group, In(dst_group));
  }

 private:
  std::string In(const std::string& path) const {
    if (path.empty() || path[0] != '/')
      throw std::invalid_argument("GroupView: path '" + path + "' is not absolute");
    return path == "/" ? group_ : group_ + path;
  }
  H5Content& base_;
  std::string group_;
};

}  // namespace

std::unique_ptr<H5Content> GroupView(H5Content& base, const std::string& group) {
  return std::make_unique<GroupContent>(base, group);
}

void DisableHdf5CloseAtExit() { H5dont_atexit(); }

std::string Hdf5Version() {
  unsigned major = 0, minor = 0, release = 0;
  H5get_libversion(&major, &minor, &release);
  return fmt::format("{}.{}.{}", major, minor, release);
}

}  // namespace endocp
