// A recipe for an episode-set file (docs/file_format.md) built with the raw HDF5 C API,
// independently of engine/episode_set_writer.cpp: every field is a small integer choosing
// one variant, and the all-zero recipe is a valid two-episode set at "/". The fuzz target
// reads a recipe from its input bytes; the corpus generator and the hostile-input tests
// write recipes for the named cases (E = 10^9, NaN contents, wrong dtypes, ...).
#pragma once

#include <hdf5.h>

#include <algorithm>
#include <cmath>
#include <cstdint>
#include <string>
#include <vector>

#include "engine/h5_metadata.h"  // kH5FormatVersion, the one number taken from the code
#include "tests/fuzz/fuzz_common.h"
#include "tests/fuzz/h5_build.h"

namespace endocp::fuzz {

// Datasets of a set, in this order (the recipe's `datasets` array).
enum EpisodeSetDataset {
  kDsState, kDsControl, kDsPrediction, kDsSolveStatus, kDsSolveIterations, kDsSlack,
  kDsCollided, kDsReachedGoal, kDsSuccess, kDsNavTime, kDsDeviation, kDsSolverFailures,
  kDsSolves, kDsMinDistance, kDsStatus, kDsEpisodeIndex, kDsStart, kDsGoal, kDsScores,
  kDsEpisodeOffset, kDsQ, kDsUsesCp,
  kDsPredictorFailures,  // added to the format later: new datasets go last, so the
                         // committed recipes keep their meaning
  kNumEpisodeSetDatasets
};
inline constexpr const char* kEpisodeSetDatasetNames[kNumEpisodeSetDatasets] = {
    "state", "control", "prediction", "solve_status", "solve_iterations", "slack",
    "collided", "reached_goal", "success", "nav_time", "deviation", "solver_failures",
    "solves", "min_distance", "status", "episode_index", "start", "goal", "scores",
    "episode_offset", "q", "uses_cp", "predictor_failures"};

enum SetAttr { kAttrFormatVersion, kAttrNumAgents, kAttrHorizon, kAttrDt, kAttrDescription,
               kNumSetAttrs };
enum RootAttr { kRootVersion, kRootGitCommit, kRootConfig, kRootLibraryVersions, kRootSeed,
                kNumRootAttrs };

struct DatasetVariant {
  uint8_t presence = 0;  // 0 present, 1 missing, 2 a group, 3 dangling soft link, 4 link to 'state'
  uint8_t type = 0;      // h5b::FileType variant
  uint8_t shape = 0;     // h5b::ShapeDims variant
  uint8_t layout = 0;    // h5b::CreateDataset layout
  uint8_t values = 0;    // h5b::ApplyValueVariant
};

struct EpisodeSetRecipe {
  uint8_t agents = 0;    // N: 2, 1, 3, 8, 0, -1, 9, 4096, 2^20, 2^31 - 1
  uint8_t horizon = 0;   // H: 3, 1, 10, 0, -5, 2^20, 2^31 - 1, 100000, 50
  uint8_t episodes = 0;  // E: 2, 0, 1, 5, 10^9 (declared; only a prefix is written), 40, 3
  uint8_t rows = 0;      // rows of episode e: 1 + r % 6 + e % 3; 60: all 1, 61: episode 0
                         // has 10^9 rows, 62: episode 0 has 2^31 + 1 rows, 63: 300
  uint8_t group = 0;     // where the set is and which group the readers are given (Group())
  uint8_t offsets = 0;   // episode_offset corruption (Offsets())
  uint8_t libver = 0;    // h5b::CreateFile libver
  uint8_t format = 0;    // h5b::CreateFile format bits
  uint8_t extras = 0;    // bits: 1 non-UTF-8 dataset name, 2 non-UTF-8 attribute name,
                         // 4 200 extra groups, 8 dense (indexed) links, 16 dense attributes
  uint8_t seed = 0;      // values
  uint8_t dt = 0;        // 0.1, NaN, 0, −0.1, +Inf, 1e-300
  uint8_t version = 0;   // format_version: kH5FormatVersion, 1 (older), one newer, 0
  uint8_t set_attr[kNumSetAttrs] = {};    // h5b::NumberAttr / StringAttr variants
  uint8_t root_attr[kNumRootAttrs] = {};  // provenance, same
  DatasetVariant datasets[kNumEpisodeSetDatasets];
  uint16_t truncate = 0;  // keep truncate / 65536 of the file; 0 = all of it
  uint32_t poke_at = 0;   // then set poke_count bytes from poke_at (mod size) to poke_value
  uint8_t poke_value = 0;
  uint8_t poke_count = 0;
};

// The recipe's fields in serialisation order (fuzz input = these, little-endian).
template <class R, class F>
void VisitFields(R& r, F&& f) {
  f(r.agents); f(r.horizon); f(r.episodes); f(r.rows); f(r.group); f(r.offsets);
  f(r.libver); f(r.format); f(r.extras); f(r.seed); f(r.dt); f(r.version);
  for (auto& a : r.set_attr) f(a);
  for (auto& a : r.root_attr) f(a);
  f(r.truncate); f(r.poke_at); f(r.poke_value); f(r.poke_count);
  for (auto& d : r.datasets) {  // last, so datasets added to the format extend the end
    f(d.presence); f(d.type); f(d.shape); f(d.layout); f(d.values);
  }
}

inline EpisodeSetRecipe ParseEpisodeSetRecipe(const uint8_t* data, size_t size) {
  EpisodeSetRecipe r;
  ByteReader in(data, size);
  VisitFields(r, [&](auto& field) { in.Field(field); });
  return r;
}

inline std::vector<uint8_t> EncodeEpisodeSetRecipe(EpisodeSetRecipe r) {
  ByteWriter out;
  VisitFields(r, [&](auto& field) { out.Field(field); });
  return out.Trimmed();
}

inline int64_t RecipeAgents(uint8_t c) {
  static const int64_t t[] = {2, 1, 3, 8, 0, -1, 9, 4096, 1 << 20, 2147483647};
  return t[c % 10];
}
inline int64_t RecipeHorizon(uint8_t c) {
  static const int64_t t[] = {3, 1, 10, 0, -5, 1 << 20, 2147483647, 100000, 50};
  return t[c % 9];
}
inline int64_t RecipeEpisodes(uint8_t c) {
  static const int64_t t[] = {2, 0, 1, 5, 1000000000, 40, 3};
  return t[c % 7];
}
inline double RecipeDt(uint8_t c) {
  static const double t[] = {0.1, h5b::kNaN, 0.0, -0.1, h5b::kInf, 1e-300};
  return t[c % 6];
}

// Where the set lives and which group name the readers get.
struct GroupChoice {
  std::string set;   // group holding the set ("/" = root)
  std::string read;  // group passed to the readers
};
inline GroupChoice Group(uint8_t c) {
  switch (c % 12) {
    case 0: return {"/", "/"};
    case 1: return {"/train", "/train"};
    case 2: return {"/\xff\xfe", "/\xff\xfe"};                 // not UTF-8
    case 3: return {"/calibration/train", "/calibration/train"};
    case 4: return {"/", "/absent"};
    case 5: return {"/", "/state"};                            // a dataset, not a group
    case 6: return {"/sets/a b\n", "/sets/a b\n"};
    case 7: return {"/real", "/alias"};                        // soft link to the set
    case 8: return {"/", "/ext"};                              // external link, missing file
    case 9: return {"/", "/self"};                             // external link to this file
    case 10: return {"/", "/loop"};                            // soft link to itself
    default: return {"/", "/calibration/absent/deeper"};
  }
}

inline uint64_t Mix(uint64_t a, uint64_t b) {
  uint64_t x = a * 0x9E3779B97F4A7C15ULL ^ (b + 0x7F4A7C159E3779B9ULL + (a << 6) + (a >> 2));
  x ^= x >> 31;
  x *= 0xBF58476D1CE4E5B9ULL;
  x ^= x >> 27;
  return x;
}
inline double Unit(uint64_t a, uint64_t b) {
  return static_cast<double>(Mix(a, b) >> 11) * 0x1.0p-53;
}

// Builds the file at `path`; returns the group the readers should be given.
inline std::string BuildEpisodeSet(const std::string& path, const EpisodeSetRecipe& r) {
  namespace b = h5b;
  H5Eset_auto2(H5E_DEFAULT, nullptr, nullptr);
  const int64_t n_attr = RecipeAgents(r.agents), h_attr = RecipeHorizon(r.horizon);
  const auto n = static_cast<hsize_t>(std::max<int64_t>(n_attr, 1));
  const auto h = static_cast<hsize_t>(std::max<int64_t>(h_attr, 1));
  const auto e_count = static_cast<uint64_t>(RecipeEpisodes(r.episodes));
  const uint8_t rows_mode = r.rows % 64;
  auto rows_of = [&](uint64_t e) -> uint64_t {
    if (rows_mode == 60) return 1;
    if (rows_mode == 61 && e == 0) return b::kBillion;
    if (rows_mode == 62 && e == 0) return (uint64_t{1} << 31) + 1;
    if (rows_mode == 63) return 300;
    return 1 + rows_mode % 6 + e % 3;
  };
  // Offsets of the first episodes (all of them unless E is huge); S in closed form.
  const uint64_t prefix = std::min<uint64_t>(e_count + 1, b::kMaxWriteBytes / 8);
  std::vector<int64_t> offsets(prefix, 0);
  for (uint64_t e = 1; e < prefix; ++e) offsets[e] = offsets[e - 1] + static_cast<int64_t>(rows_of(e - 1));
  uint64_t s_rows = 0;
  if (prefix == e_count + 1) {
    s_rows = static_cast<uint64_t>(offsets.back());
  } else {
    const uint64_t base = 1 + rows_mode % 6;
    s_rows = base * e_count + (e_count / 3) * 3 + (e_count % 3 == 2 ? 1 : 0);
  }
  const std::vector<int64_t> valid_offsets = offsets;
  if (!offsets.empty()) {
    const size_t last = offsets.size() - 1;
    const bool has_end = prefix == e_count + 1;
    switch (r.offsets % 11) {
      case 1: offsets[0] = 1; break;
      case 2: if (last >= 1) offsets[1] = offsets[0]; break;
      case 3: if (has_end) offsets[last] = static_cast<int64_t>(s_rows) - 1; break;
      case 4: if (has_end) offsets[last] = static_cast<int64_t>(s_rows) + 1; break;
      case 5: offsets[last / 2] = -5; break;
      case 6: if (has_end) offsets[last] = INT64_MAX; break;
      case 7: if (last >= 1) offsets[1] = INT64_MIN; break;
      case 8: if (last >= 2) offsets[last - 1] = offsets[last] + 1; break;
      case 9: std::fill(offsets.begin(), offsets.end(), 0); break;
      case 10: if (last >= 1) offsets[1] = (int64_t{1} << 31) + 7; break;
      default: break;
    }
  }
  auto is_last_row = [&](uint64_t row) {
    return std::binary_search(valid_offsets.begin() + (valid_offsets.empty() ? 0 : 1),
                              valid_offsets.end(), static_cast<int64_t>(row + 1));
  };

  b::Id file = b::CreateFile(path, r.libver, r.format);
  if (!file.ok()) Finding("cannot create the recipe file " + path);
  const GroupChoice where = Group(r.group);
  b::Id root(H5Gopen2(file.get(), "/", H5P_DEFAULT), H5Gclose);

  // Provenance at the root (the readers' ReadRunProvenance).
  b::StringAttr(root.get(), "version", "0.1.0", r.root_attr[kRootVersion]);
  b::StringAttr(root.get(), "git_commit", "fuzz", r.root_attr[kRootGitCommit]);
  b::StringAttr(root.get(), "config", "[simulate]\nagents = 2\n", r.root_attr[kRootConfig]);
  b::StringAttr(root.get(), "library_versions", "hdf5=fuzz", r.root_attr[kRootLibraryVersions]);
  b::NumberAttr(root.get(), "seed", H5T_STD_U64LE, 7, r.root_attr[kRootSeed]);
  const int versions[] = {kH5FormatVersion, 1, kH5FormatVersion + 1, 0};
  const int version = versions[r.version % 4];
  b::NumberAttr(root.get(), "format_version", H5T_STD_I32LE, version, 0);

  b::Id group;
  if (where.set == "/") {
    group = b::Id(H5Gopen2(file.get(), "/", H5P_DEFAULT), H5Gclose);
  } else {
    const size_t slash = where.set.find_last_of('/');
    b::Id parent = b::MakeGroups(file.get(), where.set.substr(0, slash));
    b::Id gcpl = b::Plist(H5Pcreate(H5P_GROUP_CREATE));
    H5Pset_obj_track_times(gcpl.get(), 0);
    if (r.extras & 8) {
      H5Pset_link_creation_order(gcpl.get(), H5P_CRT_ORDER_TRACKED | H5P_CRT_ORDER_INDEXED);
      H5Pset_link_phase_change(gcpl.get(), 0, 0);
    }
    if (r.extras & 16) H5Pset_attr_phase_change(gcpl.get(), 0, 0);
    group = b::Id(H5Gcreate2(parent.get(), where.set.substr(slash + 1).c_str(), H5P_DEFAULT,
                             gcpl.get(), H5P_DEFAULT),
                  H5Gclose);
    if (!group.ok()) Finding("cannot create the recipe group " + where.set);
  }
  const hid_t g = group.get();
  b::NumberAttr(g, "format_version", H5T_STD_I32LE, version, r.set_attr[kAttrFormatVersion]);
  b::NumberAttr(g, "num_agents", H5T_STD_I32LE, static_cast<double>(n_attr),
                r.set_attr[kAttrNumAgents]);
  b::NumberAttr(g, "horizon", H5T_STD_I32LE, static_cast<double>(h_attr), r.set_attr[kAttrHorizon]);
  b::NumberAttr(g, "dt", H5T_IEEE_F64LE, RecipeDt(r.dt), r.set_attr[kAttrDt]);
  b::StringAttr(g, "description", "fuzz set", r.set_attr[kAttrDescription]);

  const uint64_t seed = r.seed;
  for (int d = 0; d < kNumEpisodeSetDatasets; ++d) {
    const DatasetVariant& v = r.datasets[d];
    const char* name = kEpisodeSetDatasetNames[d];
    switch (v.presence % 5) {
      case 1: continue;
      case 2: b::Id(H5Gcreate2(g, name, H5P_DEFAULT, H5P_DEFAULT, H5P_DEFAULT), H5Gclose); continue;
      case 3: H5Lcreate_soft("/no/such/object", g, name, H5P_DEFAULT, H5P_DEFAULT); continue;
      case 4:
        if (d != kDsState) {
          H5Lcreate_hard(g, "state", g, name, H5P_DEFAULT, H5P_DEFAULT);
          continue;
        }
        break;
      default: break;
    }
    b::DatasetPlan p;
    p.name = name;
    p.type = v.type;
    p.shape = v.shape;
    p.layout = v.layout;
    p.values = v.values;
    p.seed = Mix(seed, static_cast<uint64_t>(d));
    const uint64_t salt = Mix(seed + 1, static_cast<uint64_t>(d));
    auto u = [salt](uint64_t i) { return Unit(salt, i); };
    const hsize_t s_dim = s_rows, e_dim = e_count;
    switch (d) {
      case kDsState:
        p.dims = {s_dim, n, 4};
        p.value = [u](uint64_t i) {
          const uint64_t c = i % 4;
          return c < 2 ? 10 * u(i) - 5 : c == 2 ? 6.28 * u(i) - 3.14 : 2 * u(i);
        };
        break;
      case kDsControl:
        p.dims = {s_dim, n, 2};
        p.value = [u, n, is_last_row](uint64_t i) {
          return is_last_row(i / (n * 2)) ? b::kNaN : 2 * u(i) - 1;
        };
        break;
      case kDsPrediction:
        p.dims = {s_dim, n, h, 2};
        p.value = [u, n, h, is_last_row](uint64_t i) {
          return is_last_row(i / (n * h * 2)) ? b::kNaN : 10 * u(i) - 5;
        };
        break;
      case kDsSolveStatus:
        p.base = b::Base::kSolveStatus;
        p.dims = {s_dim, n};
        p.value = [u, n, is_last_row](uint64_t i) {
          return is_last_row(i / n) ? 5.0 : std::floor(5 * u(i));
        };
        break;
      case kDsSolveIterations:
        p.base = b::Base::kI16;
        p.dims = {s_dim, n};
        p.value = [u](uint64_t i) { return std::floor(40 * u(i)); };
        break;
      case kDsSlack: p.dims = {s_dim, n}; p.value = [u](uint64_t i) { return 0.1 * u(i); }; break;
      case kDsCollided:
      case kDsReachedGoal:
        p.base = b::Base::kI8;
        p.dims = {e_dim, n};
        p.value = [u](uint64_t i) { return std::floor(2 * u(i)); };
        break;
      case kDsSuccess:
        p.base = b::Base::kI8;
        p.dims = {e_dim};
        p.value = [u](uint64_t i) { return std::floor(2 * u(i)); };
        break;
      case kDsNavTime:
        p.dims = {e_dim, n};
        p.value = [u](uint64_t i) { return u(i) < 0.3 ? b::kNaN : 10 * u(i); };
        break;
      case kDsDeviation:
      case kDsMinDistance:
        p.dims = d == kDsDeviation ? std::vector<hsize_t>{e_dim, n} : std::vector<hsize_t>{e_dim};
        p.value = [u](uint64_t i) { return 3 * u(i); };
        break;
      case kDsSolverFailures:
      case kDsSolves:
      case kDsPredictorFailures:
        p.base = b::Base::kI32;
        p.dims = {e_dim, n};
        p.value = [u](uint64_t i) { return std::floor(30 * u(i)); };
        break;
      case kDsStatus:
        p.base = b::Base::kEpisodeStatus;
        p.dims = {e_dim};
        p.value = [u](uint64_t i) { return std::floor(4 * u(i)); };
        break;
      case kDsEpisodeIndex:
        p.base = b::Base::kI64;
        p.dims = {e_dim};
        p.value = [](uint64_t i) { return static_cast<double>(i); };
        break;
      case kDsStart:
      case kDsGoal:
        p.dims = {e_dim, n, 2};
        p.value = [u](uint64_t i) { return 10 * u(i) - 5; };
        break;
      case kDsScores:
        p.dims = {e_dim, n, h};
        p.value = [u](uint64_t i) { return u(i); };
        break;
      case kDsEpisodeOffset:
        p.base = b::Base::kI64;
        p.dims = {e_dim + 1};
        p.value = [&offsets](uint64_t i) {
          return i < offsets.size() ? static_cast<double>(offsets[i]) : 0.0;
        };
        break;
      case kDsQ:
        p.dims = {n, h};
        p.extendible = false;
        p.value = [u](uint64_t i) { return 0.5 * u(i); };
        break;
      default:  // uses_cp
        p.base = b::Base::kI8;
        p.dims = {n};
        p.extendible = false;
        p.value = [](uint64_t i) { return i == 0 ? 1.0 : 0.0; };
        break;
    }
    b::CreateDataset(g, p);
  }

  if (r.extras & 1) {
    b::DatasetPlan junk;
    junk.name = "\xff\xfe-junk";
    junk.dims = {3};
    junk.value = [](uint64_t i) { return static_cast<double>(i); };
    b::CreateDataset(g, junk);
  }
  if (r.extras & 2) b::PutString(g, "\xc3\x28-attr", "not utf-8 name");
  if (r.extras & 4) {
    for (int i = 0; i < 200; ++i) {
      const std::string name = "extra_" + std::to_string(i);
      b::Id(H5Gcreate2(g, name.c_str(), H5P_DEFAULT, H5P_DEFAULT, H5P_DEFAULT), H5Gclose);
    }
  }
  // Links the GroupChoice refers to.
  switch (r.group % 12) {
    case 7: H5Lcreate_soft("/real", root.get(), "alias", H5P_DEFAULT, H5P_DEFAULT); break;
    case 8:
      H5Lcreate_external("missing-\xff-file.h5", "/", root.get(), "ext", H5P_DEFAULT, H5P_DEFAULT);
      break;
    case 9: {
      const size_t slash = path.find_last_of('/');
      const std::string base = slash == std::string::npos ? path : path.substr(slash + 1);
      H5Lcreate_external(base.c_str(), "/", root.get(), "self", H5P_DEFAULT, H5P_DEFAULT);
      break;
    }
    case 10: H5Lcreate_soft("/loop", root.get(), "loop", H5P_DEFAULT, H5P_DEFAULT); break;
    default: break;
  }
  H5Eclear2(H5E_DEFAULT);
  group.Reset();
  root.Reset();
  file.Reset();
  b::Damage(path, r.truncate, r.poke_at, r.poke_value, r.poke_count);
  return where.read;
}

}  // namespace endocp::fuzz
