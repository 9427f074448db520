// corruption_sweep: flips the metadata bytes of an endocp file one at a time and asks, of
// each damaged copy, whether `verify` and a reader (calibrate for an episode set, the model
// loader for a model file) notice. Every case runs in a child process of its own, so a
// crash or a hang is counted, not suffered.
//
//   corruption_sweep FILE {set|model} [--stride S] [--first B] [--last B] [--list]
//
// Metadata is every byte that is not a dataset's stored data (the chunks and contiguous
// blocks libhdf5 reports): the superblock, object headers, B-trees, heaps, free space. The
// data bytes are covered by their Fletcher-32 checksums (tests/cli/test_checksum.cpp).
//
// For each flipped byte (XOR 0xFF):
//   verify:  detected (a problem reported), harmless (OK, and the file's content is the
//            original's), silent (OK, but the content differs or cannot be read), crash,
//            hang (60 s: a real hang never ends; a loaded machine may take seconds).
//   reader:  refused (an error), same (the result is the original's), silent (a different
//            result), crash, hang.
// "Content" is an independent fingerprint of everything a generic HDF5 reader sees: every
// object's name and kind, every attribute's name, datatype and value, every dataset's
// datatype, extent and values, and every dimension-scale attachment.
//
// Prints one summary line per side and, with --list, one line per case that was silent, a
// crash or a hang. Exits 0 when no case was silent, 1 otherwise, 2 on bad usage.
#include <fcntl.h>
#include <hdf5.h>
#include <hdf5_hl.h>
#include <signal.h>
#include <sys/wait.h>
#include <unistd.h>

#include <algorithm>
#include <cstdint>
#include <cstdio>
#include <cstdlib>
#include <cstring>
#include <fstream>
#include <iterator>
#include <map>
#include <string>
#include <utility>
#include <vector>

#include "common/random.h"
#include "engine/calibration_reduce.h"
#include "engine/file_check.h"
#include "predictors/lstm_model.h"

namespace {

using endocp::HashChain;

// ----------------------------------------------------------------- the fingerprint

struct Hasher {
  uint64_t h = HashChain(0x5eed);
  void Bytes(const void* data, size_t n) {
    const auto* p = static_cast<const unsigned char*>(data);
    h = HashChain(h, n);
    for (size_t i = 0; i < n; i += 8) {
      uint64_t w = 0;
      for (size_t b = 0; b < 8 && i + b < n; ++b) w |= static_cast<uint64_t>(p[i + b]) << (8 * b);
      h = HashChain(h, w);
    }
  }
  void Text(const std::string& s) { Bytes(s.data(), s.size()); }
  void Word(uint64_t w) { h = HashChain(h, w); }
};

bool HasVlenOrReference(hid_t type) {
  switch (H5Tget_class(type)) {
    case H5T_VLEN:
    case H5T_REFERENCE:
      return true;
    case H5T_STRING:
      return H5Tis_variable_str(type) > 0;
    case H5T_COMPOUND: {
      const int n = H5Tget_nmembers(type);
      for (int i = 0; i < n; ++i) {
        const hid_t m = H5Tget_member_type(type, static_cast<unsigned>(i));
        const bool v = HasVlenOrReference(m);
        H5Tclose(m);
        if (v) return true;
      }
      return false;
    }
    case H5T_ARRAY: {
      const hid_t b = H5Tget_super(type);
      const bool v = HasVlenOrReference(b);
      H5Tclose(b);
      return v;
    }
    default:
      return false;
  }
}

// The datatype's encoding, its extent and its values; false when any of it cannot be read.
bool HashType(hid_t type, Hasher& h) {
  size_t n = 0;
  if (H5Tencode(type, nullptr, &n) < 0) return false;
  std::vector<unsigned char> buf(n);
  if (H5Tencode(type, buf.data(), &n) < 0) return false;
  h.Bytes(buf.data(), n);
  return true;
}

bool HashSpace(hid_t space, Hasher& h, hssize_t* points) {
  const int rank = H5Sget_simple_extent_ndims(space);
  if (rank < 0 || rank > 32) return false;
  hsize_t dims[32] = {}, max[32] = {};
  if (rank > 0 && H5Sget_simple_extent_dims(space, dims, max) < 0) return false;
  h.Word(static_cast<uint64_t>(rank));
  for (int i = 0; i < rank; ++i) {
    h.Word(dims[i]);
    h.Word(max[i]);
  }
  *points = H5Sget_simple_extent_npoints(space);
  return *points >= 0;
}

// Variable-length strings (the only variable-length values endocp's files may hold besides
// the dimension lists, which are hashed through the scale API): each value's text.
bool HashVlenStrings(hid_t obj, bool attribute, hid_t space, hssize_t points, Hasher& h) {
  const hid_t mem = H5Tcopy(H5T_C_S1);
  H5Tset_size(mem, H5T_VARIABLE);
  std::vector<char*> values(static_cast<size_t>(points), nullptr);
  const herr_t rc = attribute ? H5Aread(obj, mem, values.data())
                              : H5Dread(obj, mem, H5S_ALL, H5S_ALL, H5P_DEFAULT, values.data());
  if (rc >= 0) {
    for (char* v : values) h.Text(v == nullptr ? std::string("\x01null") : std::string(v));
    H5Dvlen_reclaim(mem, space, H5P_DEFAULT, values.data());
  }
  H5Tclose(mem);
  return rc >= 0;
}

struct Walk {
  Hasher h;
  bool ok = true;
};

bool HashValues(hid_t obj, bool attribute, Hasher& h) {
  const hid_t type = attribute ? H5Aget_type(obj) : H5Dget_type(obj);
  const hid_t space = attribute ? H5Aget_space(obj) : H5Dget_space(obj);
  bool ok = type >= 0 && space >= 0;
  hssize_t points = 0;
  ok = ok && HashType(type, h) && HashSpace(space, h, &points);
  if (ok && points > 0 && points < (hssize_t{1} << 31)) {
    if (H5Tget_class(type) == H5T_STRING && H5Tis_variable_str(type) > 0) {
      ok = HashVlenStrings(obj, attribute, space, points, h);
    } else if (!HasVlenOrReference(type)) {
      const size_t size = H5Tget_size(type);
      std::vector<unsigned char> buf(static_cast<size_t>(points) * size);
      ok = (attribute ? H5Aread(obj, type, buf.data())
                      : H5Dread(obj, type, H5S_ALL, H5S_ALL, H5P_DEFAULT, buf.data())) >= 0;
      if (ok) h.Bytes(buf.data(), buf.size());
    }
  }
  if (type >= 0) H5Tclose(type);
  if (space >= 0) H5Sclose(space);
  return ok;
}

herr_t HashAttribute(hid_t loc, const char* name, const H5A_info_t*, void* data) {
  auto* w = static_cast<Walk*>(data);
  w->h.Text(name);
  // The dimension lists are references into the global heap: compared through the scale
  // API below, by name, not by their addresses.
  if (std::strcmp(name, "DIMENSION_LIST") == 0 || std::strcmp(name, "REFERENCE_LIST") == 0)
    return 0;
  const hid_t a = H5Aopen(loc, name, H5P_DEFAULT);
  if (a < 0 || !HashValues(a, true, w->h)) w->ok = false;
  if (a >= 0) H5Aclose(a);
  return 0;
}

std::string NameOf(hid_t obj) {
  const ssize_t n = H5Iget_name(obj, nullptr, 0);
  if (n <= 0) return "?";
  std::string s(static_cast<size_t>(n) + 1, '\0');
  H5Iget_name(obj, s.data(), s.size());
  s.resize(static_cast<size_t>(n));
  return s;
}

void HashScales(hid_t dset, Walk& w) {
  const hid_t space = H5Dget_space(dset);
  const int rank = space >= 0 ? H5Sget_simple_extent_ndims(space) : -1;
  if (space >= 0) H5Sclose(space);
  if (H5Aexists(dset, "DIMENSION_LIST") <= 0) return;
  for (int d = 0; d < rank; ++d) {
    const int n = H5DSget_num_scales(dset, static_cast<unsigned>(d));
    if (n < 0) {
      w.ok = false;
      continue;
    }
    w.h.Word(static_cast<uint64_t>(n));
    auto visit = [](hid_t did, unsigned dim, hid_t scale, void* data) -> herr_t {
      auto* walk = static_cast<Walk*>(data);
      walk->h.Text(NameOf(scale));
      if (H5DSis_attached(did, scale, dim) <= 0) walk->ok = false;
      return 0;
    };
    int idx = 0;
    for (int s = 0; s < n; ++s) {
      if (H5DSiterate_scales(dset, static_cast<unsigned>(d), &idx, visit, &w) < 0) {
        w.ok = false;
        break;
      }
      ++idx;
    }
  }
}

herr_t HashObject(hid_t root, const char* name, const H5O_info_t* info, void* data) {
  auto* w = static_cast<Walk*>(data);
  w->h.Text(name);
  w->h.Word(static_cast<uint64_t>(info->type));
  const hid_t obj = H5Oopen(root, name, H5P_DEFAULT);
  if (obj < 0) {
    w->ok = false;
    return 0;
  }
  if (H5Aiterate2(obj, H5_INDEX_NAME, H5_ITER_INC, nullptr, HashAttribute, w) < 0) w->ok = false;
  if (info->type == H5O_TYPE_DATASET) {
    if (!HashValues(obj, false, w->h)) w->ok = false;
    HashScales(obj, *w);
  }
  H5Oclose(obj);
  return 0;
}

// The fingerprint of the whole file's content; `ok` false when some of it cannot be read.
std::pair<uint64_t, bool> Fingerprint(const std::string& path) {
  Walk w;
  const hid_t file = H5Fopen(path.c_str(), H5F_ACC_RDONLY, H5P_DEFAULT);
  if (file < 0) return {0, false};
  if (H5Ovisit2(file, H5_INDEX_NAME, H5_ITER_INC, HashObject, &w, H5O_INFO_BASIC) < 0) w.ok = false;
  H5Fclose(file);
  H5Eclear2(H5E_DEFAULT);
  return {w.h.h, w.ok};
}

// ----------------------------------------------------------------- the reader's result

// What the reader of the file's kind makes of it, as a hash; `ok` false when it refused.
std::pair<uint64_t, bool> ReaderResult(const std::string& path, bool model) {
  Hasher h;
  try {
    if (model) {
      const auto m = endocp::LoadLstmModel(path);
      h.Bytes(m->params().data(), sizeof(double) * static_cast<size_t>(m->params().size()));
      for (const Eigen::VectorXd* v : {&m->normalization.input_mean, &m->normalization.input_std,
                                       &m->normalization.output_mean, &m->normalization.output_std})
        h.Bytes(v->data(), sizeof(double) * static_cast<size_t>(v->size()));
      const endocp::LstmConfig& c = m->config();
      h.Word(static_cast<uint64_t>(c.hidden));
      h.Word(static_cast<uint64_t>(c.num_layers));
      h.Word(static_cast<uint64_t>(c.neighbours));
      h.Bytes(&c.dt, sizeof c.dt);
    } else {
      endocp::ConformalSettings s;
      s.epsilon = 0.15;
      s.delta = 0.01;
      const endocp::CalibrationResult r =
          endocp::CalibrateFromFiles({path}, "/", s, endocp::ScoreMode::kPerAgent);
      h.Word(static_cast<uint64_t>(r.rank.k));
      h.Bytes(r.q.data(), sizeof(double) * r.q.size());
      h.Bytes(r.scores.data(), sizeof(double) * r.scores.size());
    }
  } catch (const std::exception&) {
    return {0, false};
  }
  return {h.h, true};
}

// ----------------------------------------------------------------- the sweep

// The byte ranges of stored data (chunks, contiguous blocks).
herr_t CollectData(hid_t root, const char* name, const H5O_info_t* info, void* data) {
  if (info->type != H5O_TYPE_DATASET) return 0;
  auto* ranges = static_cast<std::vector<std::pair<uint64_t, uint64_t>>*>(data);
  const hid_t d = H5Dopen2(root, name, H5P_DEFAULT);
  if (d < 0) return 0;
  const hid_t dcpl = H5Dget_create_plist(d);
  if (H5Pget_layout(dcpl) == H5D_CHUNKED) {
    const hid_t space = H5Dget_space(d);
    hsize_t n = 0;
    H5Dget_num_chunks(d, space, &n);
    for (hsize_t i = 0; i < n; ++i) {
      hsize_t offset[32];
      unsigned mask = 0;
      haddr_t addr = 0;
      hsize_t size = 0;
      if (H5Dget_chunk_info(d, space, i, offset, &mask, &addr, &size) >= 0)
        ranges->emplace_back(addr, addr + size);
    }
    H5Sclose(space);
  } else if (H5Pget_layout(dcpl) == H5D_CONTIGUOUS) {
    const haddr_t addr = H5Dget_offset(d);
    if (addr != HADDR_UNDEF) ranges->emplace_back(addr, addr + H5Dget_storage_size(d));
  }
  H5Pclose(dcpl);
  H5Dclose(d);
  return 0;
}

enum Outcome : char {
  kDetected = 'D', kHarmless = 'H', kSilent = 'S', kCrash = 'C', kHang = 'T',
};

// Runs `body(out)` in a child, which writes outcome bytes to descriptor `out`: the last one
// written is the outcome. A child that dies before writing any is a crash or a hang; one
// that dies after writing 'V' (its reader accepted the file) is silent: what the reader
// accepted cannot be read back.
template <class Body>
std::pair<char, int> InChild(const Body& body) {
  int fds[2];
  if (pipe(fds) != 0) std::abort();
  const pid_t pid = fork();
  if (pid == 0) {
    close(fds[0]);
    alarm(60);
    const char c = body(fds[1]);
    if (write(fds[1], &c, 1) != 1) _exit(3);
    _exit(0);
  }
  close(fds[1]);
  char buf[8];
  char last = 0;
  ssize_t got;
  while ((got = read(fds[0], buf, sizeof buf)) > 0) last = buf[got - 1];
  close(fds[0]);
  int status = 0;
  waitpid(pid, &status, 0);
  if (WIFSIGNALED(status)) {
    if (last == 'V') return {kSilent, WTERMSIG(status)};
    return {WTERMSIG(status) == SIGALRM ? kHang : kCrash, WTERMSIG(status)};
  }
  if (last == 0 || last == 'V') return {kCrash, 0};
  return {last, 0};
}

struct Tally {
  std::map<char, int> count;
  std::vector<std::string> listed;
};

}  // namespace

int main(int argc, char** argv) {
  if (argc < 3) {
    std::fprintf(stderr, "usage: corruption_sweep FILE {set|model} [--stride S] [--first B] "
                         "[--last B] [--list]\n");
    return 2;
  }
  const std::string path = argv[1];
  const bool model = std::string(argv[2]) == "model";
  if (!model && std::string(argv[2]) != "set") return 2;
  long stride = 1, first = 0, last = -1;
  bool list = false;
  for (int i = 3; i < argc; ++i) {
    const std::string a = argv[i];
    if (a == "--stride" && i + 1 < argc) stride = std::max(1L, std::atol(argv[++i]));
    else if (a == "--first" && i + 1 < argc) first = std::atol(argv[++i]);
    else if (a == "--last" && i + 1 < argc) last = std::atol(argv[++i]);
    else if (a == "--list") list = true;
    else return 2;
  }
  H5Eset_auto2(H5E_DEFAULT, nullptr, nullptr);
  std::ifstream in(path, std::ios::binary);
  const std::string original{std::istreambuf_iterator<char>(in), std::istreambuf_iterator<char>()};
  if (original.empty()) {
    std::fprintf(stderr, "corruption_sweep: cannot read %s\n", path.c_str());
    return 2;
  }
  std::vector<std::pair<uint64_t, uint64_t>> data;
  {
    const hid_t file = H5Fopen(path.c_str(), H5F_ACC_RDONLY, H5P_DEFAULT);
    if (file < 0) return 2;
    H5Ovisit2(file, H5_INDEX_NAME, H5_ITER_INC, CollectData, &data, H5O_INFO_BASIC);
    H5Fclose(file);
  }
  std::vector<bool> is_data(original.size(), false);
  for (const auto& [a, b] : data)
    for (uint64_t i = a; i < b && i < original.size(); ++i) is_data[i] = true;
  const std::pair<uint64_t, bool> want_content = Fingerprint(path);
  const std::pair<uint64_t, bool> want_result = ReaderResult(path, model);
  const endocp::FileCheck clean = endocp::VerifyFile(path);
  if (!want_content.second || !want_result.second || !clean.problems.empty()) {
    std::fprintf(stderr, "corruption_sweep: the original %s is not clean\n", path.c_str());
    return 2;
  }

  const std::string damaged = path + ".sweep";
  Tally verify, reader;
  long metadata = 0, cases = 0;
  const long end = last < 0 ? static_cast<long>(original.size()) - 1
                            : std::min(last, static_cast<long>(original.size()) - 1);
  for (long b = 0; b <= end; ++b) {
    if (is_data[static_cast<size_t>(b)]) continue;
    if (metadata++ % stride != 0 || b < first) continue;
    ++cases;
    std::string bytes = original;
    bytes[static_cast<size_t>(b)] = static_cast<char>(bytes[static_cast<size_t>(b)] ^ 0xFF);
    {
      std::ofstream out(damaged, std::ios::binary | std::ios::trunc);
      out.write(bytes.data(), static_cast<std::streamsize>(bytes.size()));
    }
    const auto v = InChild([&](int out) -> char {
      const endocp::FileCheck check = endocp::VerifyFile(damaged);
      if (!check.problems.empty()) return kDetected;
      if (write(out, "V", 1) != 1) _exit(3);
      const auto content = Fingerprint(damaged);
      return content.second && content.first == want_content.first ? kHarmless : kSilent;
    });
    const auto r = InChild([&](int) -> char {
      const auto result = ReaderResult(damaged, model);
      if (!result.second) return kDetected;
      return result.first == want_result.first ? kHarmless : kSilent;
    });
    if (cases % 2000 == 0) {
      std::fprintf(stderr, "[progress] byte %ld of %zu, %ld cases\n", b, original.size(), cases);
    }
    ++verify.count[v.first];
    ++reader.count[r.first];
    if (v.first == kSilent || v.first == kCrash || v.first == kHang || r.first == kSilent ||
        r.first == kCrash || r.first == kHang) {
      char line[160];
      std::snprintf(line, sizeof line, "byte %ld (0x%02x): verify %c%s, reader %c%s", b,
                    static_cast<unsigned char>(original[static_cast<size_t>(b)]), v.first,
                    v.second ? (" signal " + std::to_string(v.second)).c_str() : "", r.first,
                    r.second ? (" signal " + std::to_string(r.second)).c_str() : "");
      verify.listed.push_back(line);
    }
  }
  std::remove(damaged.c_str());
  std::printf("%s: %zu bytes, %ld of metadata, %ld flipped (stride %ld)\n", path.c_str(),
              original.size(), metadata, cases, stride);
  const auto show = [](const char* side, Tally& t, const char* refused) {
    std::printf("  %-9s %s %d, harmless %d, silent %d, crash %d, hang %d\n", side, refused,
                t.count['D'], t.count['H'], t.count['S'], t.count['C'], t.count['T']);
  };
  show("verify:", verify, "detected");
  show(model ? "loader:" : "calibrate:", reader, "refused");
  if (list)
    for (const std::string& l : verify.listed) std::printf("  %s\n", l.c_str());
  return verify.count['S'] + reader.count['S'] == 0 ? 0 : 1;
}
