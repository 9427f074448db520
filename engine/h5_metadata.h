// What an episode-set file says about itself: written by H5Output, read by EpisodeSetReader.
// Plain values, no HDF5 types; the layout is in docs/file_format.md.
#pragma once

#include <cstdint>
#include <string>
#include <vector>

namespace endocp {

// The root `format` attribute of a run file (docs/file_format.md, "Run files").
inline constexpr char kRunFileFormat[] = "endocp-run";

// The file layout version written as the `format_version` attribute of the root and of
// every set group. Version 2 added the per-episode `scores` and `predictor_failures`;
// version 3 the self-description (units and long_name on every dataset, dimension scales,
// the CF ragged-array `row_size`). Readers accept exactly this version and say what an
// older one lacks.
inline constexpr int kH5FormatVersion = 3;

// Root attributes (strings unless noted).
struct RunProvenance {
  std::string version;           // endocp version
  std::string git_commit;        // source commit the binary was built from, "-dirty" if changed
  std::string config_text;       // effective configuration (TOML), thread count excluded
  std::string library_versions;  // "tbb=…, eigen=…, ipopt=…, hdf5=…, fmt=…"
  uint64_t seed = 0;             // run seed (uint64 attribute)
  std::string compiler;          // compiler of the binary, e.g. "GNU 12.2.0"
  std::string compile_flags;     // flags it compiled every source with
  std::string isa;               // instruction-set level (CMake option ENDOCP_ISA)
  // A shard of a sharded run (`simulate --episode-range A:B`): it holds episodes
  // [shard_begin, shard_end) of a run of shard_run_episodes episodes. Written as the int64
  // attributes `episode_range` [A, B] and `run_episodes` only when shard_begin >= 0, so a
  // whole run's file has neither (and a merge of shards is byte-identical to it).
  int64_t shard_begin = -1;
  int64_t shard_end = -1;
  int64_t shard_run_episodes = -1;

  bool is_shard() const { return shard_begin >= 0; }
};

// Per-set static description, written as datasets/attributes of the set's group.
struct EpisodeSetInfo {
  int num_agents = 0;                 // N
  int horizon = 0;                    // H
  double dt = 0.1;                    // Δ [s]
  std::vector<double> q;              // (N, H): radius per predicted agent and step [m]
  std::vector<int8_t> uses_cp;        // (N): agent i plans with q (1) or with q = 0 (0)
  std::string description;            // free text attribute
  // The radii came from ACI online (EpisodeSettings::aci): the set holds the per-episode
  // aci_* columns (kAciSpecs) after the others. Sets without ACI have none of them.
  bool aci = false;
  // Global index of the set's first episode: episodes arrive at the writer as first,
  // first + 1, … and keep these indices in `episode_index`. Above 0 only in a shard of a
  // sharded run; not an attribute (the reader leaves it 0).
  int64_t first_episode_index = 0;
};

}  // namespace endocp
