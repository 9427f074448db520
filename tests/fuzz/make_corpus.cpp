// Writes the seed corpus of the three fuzz targets (docs/fuzzing.md):
//
//   cmake --build build --target fuzz_make_corpus
//   ./build/tests/fuzz/fuzz_make_corpus tests/fuzz/corpus [path/to/endocp]
//
// corpus/episode_set and corpus/model_file get recipes (mode byte 0) for the valid
// minimal files and every hostile case named in the issue, the files the real writers
// produce (mode byte 1: raw bytes), truncated and damaged copies, and patches of the
// canonical file (mode byte 2). corpus/config gets the shipped configs/*.toml, the
// --print-config output of each command (when the endocp binary is given) and hostile
// TOML. Files are named seed-*; inputs found while fuzzing keep libFuzzer's names.
#include <sys/stat.h>
#include <unistd.h>

#include <algorithm>
#include <cstdint>
#include <cstdio>
#include <filesystem>
#include <fstream>
#include <functional>
#include <iterator>
#include <string>
#include <vector>

#include "engine/episode_record.h"
#include "engine/h5_output.h"
#include "predictors/lstm_model.h"
#include "tests/fuzz/episode_set_recipe.h"
#include "tests/fuzz/fuzz_common.h"
#include "tests/fuzz/model_file_recipe.h"

namespace {

using namespace endocp;
using namespace endocp::fuzz;

using Bytes = std::vector<uint8_t>;

int g_written = 0;

void Put(const std::string& dir, const std::string& name, const Bytes& bytes) {
  WriteBytes(dir + "/" + name, bytes.data(), bytes.size());
  ++g_written;
}

Bytes WithMode(uint8_t mode, const Bytes& body) {
  Bytes out(body.size() + 1, mode);
  std::copy(body.begin(), body.end(), out.begin() + 1);
  return out;
}

Bytes Text(const std::string& s) { return Bytes(s.begin(), s.end()); }

// ---------------------------------------------------------------------------------------
// Episode sets

void all(EpisodeSetRecipe& r, const std::function<void(DatasetVariant&)>& edit) {
  for (DatasetVariant& d : r.datasets) edit(d);
}

void EpisodeSetSeeds(const std::string& dir, Scratch& scratch) {
  using R = EpisodeSetRecipe;
  auto recipe = [&](const std::string& name, const std::function<void(R&)>& edit) {
    R r;
    edit(r);
    Put(dir, "seed-recipe-" + name, WithMode(0, EncodeEpisodeSetRecipe(r)));
  };
  // Reproducers of the findings in docs/fuzzing.md.
  auto finding = [&](const std::string& name, const std::function<void(R&)>& edit) {
    R r;
    edit(r);
    Put(dir, "finding-" + name, WithMode(0, EncodeEpisodeSetRecipe(r)));
  };
  // Valid files.
  recipe("valid", [](R&) {});
  recipe("valid-group-train", [](R& r) { r.group = 1; });
  recipe("valid-group-not-utf8", [](R& r) { r.group = 2; });
  recipe("valid-group-nested", [](R& r) { r.group = 3; });
  recipe("valid-soft-link-group", [](R& r) { r.group = 7; });
  recipe("valid-e0", [](R& r) { r.episodes = 1; });
  recipe("valid-e1", [](R& r) { r.episodes = 2; });
  recipe("valid-e40", [](R& r) { r.episodes = 5; r.rows = 3; });
  recipe("valid-n1", [](R& r) { r.agents = 1; });
  recipe("valid-n8-h10", [](R& r) { r.agents = 3; r.horizon = 2; });
  recipe("valid-rows1", [](R& r) { r.rows = 60; });
  recipe("valid-long-episodes", [](R& r) { r.rows = 63; r.episodes = 3; });
  recipe("valid-libver-earliest", [](R& r) { r.libver = 1; });
  recipe("valid-libver-1.10", [](R& r) { r.libver = 2; });
  recipe("valid-userblock", [](R& r) { r.format = 1; });
  recipe("valid-4-byte-addresses", [](R& r) { r.format = 2; });
  recipe("valid-deep-btrees", [](R& r) { r.format = 4; all(r, [](DatasetVariant& d) { d.layout = 6; }); });
  recipe("valid-dense-links-attrs", [](R& r) { r.group = 1; r.extras = 8 | 16; });
  recipe("valid-not-utf8-names", [](R& r) { r.extras = 1 | 2; });
  recipe("valid-many-groups", [](R& r) { r.extras = 4; });
  recipe("valid-contiguous", [](R& r) { all(r, [](DatasetVariant& d) { d.layout = 1; }); });
  recipe("valid-compact", [](R& r) { all(r, [](DatasetVariant& d) { d.layout = 4; }); });
  recipe("valid-fletcher32", [](R& r) { all(r, [](DatasetVariant& d) { d.layout = 7; }); });
  recipe("valid-scaleoffset", [](R& r) { all(r, [](DatasetVariant& d) { d.layout = 8; }); });
  recipe("valid-nbit", [](R& r) { all(r, [](DatasetVariant& d) { d.layout = 12; }); });
  recipe("valid-big-endian", [](R& r) {
    for (int d : {kDsState, kDsControl, kDsPrediction, kDsSlack, kDsEpisodeOffset, kDsSolves})
      r.datasets[d].type = 3;
  });

  // E = 10^9 declared in the extents; only a prefix of the offsets is written.
  recipe("e1e9-prefix-written", [](R& r) { r.episodes = 4; });
  recipe("e1e9-no-chunk-written", [](R& r) {
    r.episodes = 4;
    all(r, [](DatasetVariant& d) { d.layout = 2; });
  });
  recipe("e1e9-contiguous-unwritten", [](R& r) {
    r.episodes = 4;
    all(r, [](DatasetVariant& d) { d.layout = 3; });
  });
  recipe("e1e9-giant-chunks", [](R& r) {
    r.episodes = 4;
    all(r, [](DatasetVariant& d) { d.layout = 5; });
  });
  recipe("e1e9-inflating-chunks", [](R& r) {
    r.episodes = 4;
    all(r, [](DatasetVariant& d) { d.layout = 13; });
  });
  recipe("inflating-chunk-offsets", [](R& r) { r.datasets[kDsEpisodeOffset].layout = 13; });
  recipe("inflating-chunk-state", [](R& r) { r.datasets[kDsState].layout = 13; });
  finding("F5-inflating-chunk-read-past-64k", [](R& r) {
    r.episodes = 5;  // 40 episodes of 300 rows: 768 000 bytes of state, 64 KiB inflated
    r.rows = 63;
    r.datasets[kDsState].layout = 13;
  });
  recipe("e1e9-offsets-only", [](R& r) { r.datasets[kDsEpisodeOffset].shape = 6; });
  recipe("e1e9-state-only", [](R& r) { r.datasets[kDsState].shape = 6; });
  recipe("s-2e62-rows", [](R& r) { r.datasets[kDsState].shape = 10; });
  // Absurd sizes elsewhere: one episode of 10^9 or 2^31 + 1 rows (two offsets), N and H.
  finding("F2-episode-of-1e9-rows", [](R& r) { r.rows = 61; r.episodes = 2; });
  recipe("episode-of-2e31-rows", [](R& r) { r.rows = 62; });
  finding("F1-n-2e20-accepted", [](R& r) { r.agents = 8; });
  finding("F1-n-4096-h-1e5", [](R& r) { r.agents = 7; r.horizon = 7; });
  finding("F1-num-agents-int-max", [](R& r) { r.agents = 9; });
  finding("F1-num-agents-int64-2e40", [](R& r) { r.set_attr[kAttrNumAgents] = 8; });
  finding("F1-horizon-int64-2e40", [](R& r) { r.set_attr[kAttrHorizon] = 8; });
  finding("F1-h-2e20-accepted", [](R& r) { r.horizon = 5; });
  finding("F1-horizon-int-max", [](R& r) { r.horizon = 6; });
  finding("F3-description-array-of-3-strings", [](R& r) { r.set_attr[kAttrDescription] = 3; });
  finding("F3-description-4gib-string-type", [](R& r) { r.set_attr[kAttrDescription] = 15; });
  finding("F3-description-vlen-utf8-as-h5py-writes", [](R& r) { r.set_attr[kAttrDescription] = 4; });
  finding("F3-config-array-of-3-strings", [](R& r) { r.root_attr[kRootConfig] = 3; });
  finding("F3-library-versions-array-of-3-strings", [](R& r) { r.root_attr[kRootLibraryVersions] = 3; });
  finding("F3-config-4gib-string-type", [](R& r) { r.root_attr[kRootConfig] = 15; });
  finding("F4-virtual-dataset-maps-itself", [](R& r) { r.datasets[kDsState].layout = 11; });
  finding("F4-external-storage-dev-zero", [](R& r) { r.datasets[kDsState].layout = 10; });
  finding("F6-nan-state-all-at-goal", [](R& r) {
    r.datasets[kDsState].values = 1;
    r.datasets[kDsStatus].values = 4;
  });
  finding("F6-inf-prediction", [](R& r) { r.episodes = 5; r.datasets[kDsPrediction].values = 2; });
  recipe("n0", [](R& r) { r.agents = 4; });
  recipe("n-negative", [](R& r) { r.agents = 5; });
  recipe("n9", [](R& r) { r.agents = 6; });
  recipe("h0", [](R& r) { r.horizon = 3; });
  recipe("h-negative", [](R& r) { r.horizon = 4; });

  // Per dataset: missing, a group, a dangling link, a hard link to 'state', wrong dtypes,
  // wrong shapes, NaN / Inf / random contents, odd layouts.
  for (int d = 0; d < kNumEpisodeSetDatasets; ++d) {
    const std::string n = kEpisodeSetDatasetNames[d];
    recipe("missing-" + n, [d](R& r) { r.datasets[d].presence = 1; });
    recipe("dtype-" + n, [d](R& r) { r.datasets[d].type = 1; });
    recipe("dtype2-" + n, [d](R& r) { r.datasets[d].type = 2; });
    recipe("shape-" + n, [d](R& r) { r.datasets[d].shape = 3; });
    recipe("shape-first-" + n, [d](R& r) { r.datasets[d].shape = 4; });
    recipe("nan-" + n, [d](R& r) { r.datasets[d].values = 1; });
    recipe("one-nan-" + n, [d](R& r) { r.datasets[d].values = 3; });
    recipe("random-bits-" + n, [d](R& r) { r.datasets[d].values = 5; });
  }
  for (int v = 2; v <= 4; ++v)
    recipe("presence" + std::to_string(v) + "-control", [v](R& r) { r.datasets[kDsControl].presence = static_cast<uint8_t>(v); });
  for (int t = 3; t < h5b::kNumTypeVariants; ++t) {
    recipe("dtype" + std::to_string(t) + "-state", [t](R& r) { r.datasets[kDsState].type = static_cast<uint8_t>(t); });
    recipe("dtype" + std::to_string(t) + "-status", [t](R& r) { r.datasets[kDsStatus].type = static_cast<uint8_t>(t); });
    recipe("dtype" + std::to_string(t) + "-offset", [t](R& r) { r.datasets[kDsEpisodeOffset].type = static_cast<uint8_t>(t); });
  }
  for (int s = 1; s < h5b::kNumShapeVariants; ++s) {
    recipe("shape" + std::to_string(s) + "-prediction", [s](R& r) { r.datasets[kDsPrediction].shape = static_cast<uint8_t>(s); });
    recipe("shape" + std::to_string(s) + "-offset", [s](R& r) { r.datasets[kDsEpisodeOffset].shape = static_cast<uint8_t>(s); });
    recipe("shape" + std::to_string(s) + "-q", [s](R& r) { r.datasets[kDsQ].shape = static_cast<uint8_t>(s); });
  }
  for (int l = 1; l < h5b::kNumLayoutVariants; ++l)
    if (l != 10 && l != 11) recipe("layout" + std::to_string(l) + "-state", [l](R& r) { r.datasets[kDsState].layout = static_cast<uint8_t>(l); });
  recipe("values-all-nan", [](R& r) { all(r, [](DatasetVariant& d) { d.values = 1; }); });
  recipe("values-all-inf", [](R& r) { all(r, [](DatasetVariant& d) { d.values = 2; }); });
  recipe("nan-fill-unwritten", [](R& r) { all(r, [](DatasetVariant& d) { d.layout = 2; d.values = 1; }); });
  recipe("half-written-nan-fill", [](R& r) { all(r, [](DatasetVariant& d) { d.layout = 9; }); });
  recipe("status-out-of-range", [](R& r) { r.datasets[kDsStatus].values = 1; });
  recipe("solve-status-out-of-range", [](R& r) { r.datasets[kDsSolveStatus].values = 3; });

  // Attributes of the set and the provenance.
  // (Variants that reproduce a finding are written once, as finding-*, above.)
  for (int a = 0; a < kNumSetAttrs; ++a) {
    const int variants = a == kAttrDescription ? h5b::kNumStringAttrVariants : h5b::kNumNumberAttrVariants;
    for (int v = 1; v < variants; ++v) {
      if ((a == kAttrNumAgents || a == kAttrHorizon) && v == 8) continue;
      if (a == kAttrDescription && (v == 3 || v == 4 || v == 15)) continue;
      recipe("attr" + std::to_string(a) + "-v" + std::to_string(v), [a, v](R& r) { r.set_attr[a] = static_cast<uint8_t>(v); });
    }
  }
  for (int a = 0; a < kNumRootAttrs; ++a) {
    for (int v : {1, 2, 5, 9})
      recipe("root" + std::to_string(a) + "-v" + std::to_string(v), [a, v](R& r) { r.root_attr[a] = static_cast<uint8_t>(v); });
  }
  for (int dt = 1; dt < 6; ++dt) recipe("dt" + std::to_string(dt), [dt](R& r) { r.dt = static_cast<uint8_t>(dt); });
  for (int v = 1; v < 4; ++v) recipe("version" + std::to_string(v), [v](R& r) { r.version = static_cast<uint8_t>(v); });
  for (int o = 1; o < 11; ++o) recipe("offsets" + std::to_string(o), [o](R& r) { r.offsets = static_cast<uint8_t>(o); r.episodes = 3; });
  for (int g = 4; g < 12; ++g) recipe("group" + std::to_string(g), [g](R& r) { r.group = static_cast<uint8_t>(g); });

  // Truncated and damaged recipe files.
  for (uint16_t keep : {uint16_t{0x0100}, uint16_t{0x4000}, uint16_t{0x8000}, uint16_t{0xF000}, uint16_t{0xFF00}})
    recipe("truncated-" + std::to_string(keep), [keep](R& r) { r.truncate = keep; });
  for (uint32_t at : {0u, 8u, 40u, 96u, 300u, 1000u, 4000u})
    recipe("poked-" + std::to_string(at), [at](R& r) { r.poke_at = at; r.poke_value = 0xff; r.poke_count = 4; });

  // Raw files: what the real writer produces, then truncated and damaged copies.
  const std::string real = scratch.File("real", ".h5");
  {
    EpisodeSetInfo info;
    info.num_agents = 2;
    info.horizon = 3;
    info.dt = 0.1;
    info.q = {0.1, 0.2, 0.3, 0.1, 0.2, 0.3};
    info.uses_cp = {1, 0};
    info.description = "seed corpus";
    H5Settings settings;
    settings.chunk_rows = 4;
    auto out = H5Output::Create(real, settings);
    RunProvenance p;
    p.version = "0.1.0";
    p.git_commit = "seed";
    p.config_text = "[simulate]\nagents = 2\n";
    p.library_versions = "hdf5=" + Hdf5Version();
    p.seed = 1;
    out->WriteProvenance(p);
    auto writer = out->BeginSet("/", info);
    for (int e = 0; e < 3; ++e) {
      EpisodeRecord rec;
      rec.Allocate(2, 3, 6);
      rec.episode_index = e;
      rec.num_rows = 3 + e;
      for (size_t i = 0; i < rec.state.size(); ++i) rec.state[i] = 0.01 * static_cast<double>(i);
      for (size_t i = 0; i < rec.prediction.size(); ++i) rec.prediction[i] = 0.02 * static_cast<double>(i);
      for (int8_t& s : rec.solve_status) s = 0;
      rec.status = EpisodeStatus::kAllAtGoal;
      writer->Append(rec);
    }
    writer->Finish();
    out->Commit();
  }
  const Bytes file = ReadBytes(real);
  Put(dir, "seed-raw-writer-output", WithMode(1, file));
  for (size_t keep : {size_t{0}, size_t{8}, size_t{96}, size_t{512}, file.size() / 4, file.size() / 2,
                      file.size() - 1})
    Put(dir, "seed-raw-truncated-" + std::to_string(keep),
        WithMode(1, Bytes(file.begin(), file.begin() + static_cast<long>(keep))));
  Put(dir, "seed-raw-empty", Bytes{1});
  Put(dir, "seed-raw-not-hdf5", WithMode(1, Text("not an HDF5 file\n")));
  Put(dir, "seed-raw-signature-only", WithMode(1, Bytes{0x89, 'H', 'D', 'F', '\r', '\n', 0x1a, '\n'}));
  Bytes sig_junk{0x89, 'H', 'D', 'F', '\r', '\n', 0x1a, '\n', 0, 0, 0, 0, 0, 8, 8, 0};
  sig_junk.resize(2048, 0xff);
  Put(dir, "seed-raw-signature-junk", WithMode(1, sig_junk));
  {
    EpisodeSetRecipe r;
    const std::string p = scratch.File("recipe-valid", ".h5");
    BuildEpisodeSet(p, r);
    Put(dir, "seed-raw-recipe-valid", WithMode(1, ReadBytes(p)));
  }
  // Patches of the canonical file: no-op, truncation, bytes in the superblock and beyond.
  Put(dir, "seed-patch-none", Bytes{2});
  Put(dir, "seed-patch-truncate-half", Bytes{2, 0x00, 0x80});
  Put(dir, "seed-patch-superblock", Bytes{2, 0, 0, 20, 0, 0, 0xff, 44, 0, 0, 0x7f});
  Put(dir, "seed-patch-deep", Bytes{2, 0, 0, 0x00, 0x10, 0, 0xff, 0x00, 0x20, 0, 0x00, 0x40, 0x30, 0, 0x13});
}

// ---------------------------------------------------------------------------------------
// Model files

void ModelSeeds(const std::string& dir, Scratch& scratch) {
  using R = ModelRecipe;
  auto recipe = [&](const std::string& name, const std::function<void(R&)>& edit) {
    R r;
    edit(r);
    Put(dir, "seed-recipe-" + name, WithMode(0, EncodeModelRecipe(r)));
  };
  recipe("valid", [](R&) {});
  recipe("valid-1-layer", [](R& r) { r.layers = 1; });
  recipe("valid-3-layers", [](R& r) { r.layers = 2; });
  recipe("valid-hidden-1", [](R& r) { r.hidden = 1; });
  recipe("valid-hidden-128", [](R& r) { r.hidden = 2; r.layers = 1; });
  recipe("valid-k0", [](R& r) { r.neighbours = 1; });
  recipe("valid-k7", [](R& r) { r.neighbours = 2; });
  recipe("valid-group", [](R& r) { r.location = 1; });
  recipe("valid-group-not-utf8", [](R& r) { r.location = 2; });
  recipe("valid-soft-link", [](R& r) { r.location = 5; });
  recipe("valid-relative-group", [](R& r) { r.location = 7; });
  recipe("valid-libver-1.10", [](R& r) { r.libver = 2; });
  recipe("valid-4-byte-addresses", [](R& r) { r.format = 2; });
  for (int l = 3; l < 8; ++l) recipe("layers-v" + std::to_string(l), [l](R& r) { r.layers = static_cast<uint8_t>(l); });
  for (int h = 3; h < 8; ++h) recipe("hidden-v" + std::to_string(h), [h](R& r) { r.hidden = static_cast<uint8_t>(h); });
  for (int k = 3; k < 6; ++k) recipe("neighbours-v" + std::to_string(k), [k](R& r) { r.neighbours = static_cast<uint8_t>(k); });
  for (int loc = 3; loc < 10; ++loc) recipe("location" + std::to_string(loc), [loc](R& r) { r.location = static_cast<uint8_t>(loc); });
  for (int dt = 1; dt < 6; ++dt) recipe("dt" + std::to_string(dt), [dt](R& r) { r.dt = static_cast<uint8_t>(dt); });
  recipe("extra-layer", [](R& r) { r.extra_layer = 1; });
  for (int bit = 0; bit < 6; ++bit) recipe("mismatch" + std::to_string(bit), [bit](R& r) { r.mismatch = static_cast<uint8_t>(1 << bit); });
  for (int a = 0; a < kNumModelAttrs; ++a) {
    const bool is_string = a == kMFormat || a == kMFeatureLayout || a == kMGateOrder || a == kMTraining;
    for (int v : is_string ? std::vector<int>{1, 2, 3, 4, 5, 6, 9, 10, 15} : std::vector<int>{1, 2, 3, 4, 6, 7, 8, 9, 13})
      recipe("attr" + std::to_string(a) + "-v" + std::to_string(v), [a, v](R& r) { r.attr[a] = static_cast<uint8_t>(v); });
  }
  for (int d = 0; d < kNumModelDatasets; ++d) {
    const std::string n = std::to_string(d);
    recipe("missing-ds" + n, [d](R& r) { r.datasets[d].presence = 1; });
    recipe("group-ds" + n, [d](R& r) { r.datasets[d].presence = 2; });
    recipe("dtype-ds" + n, [d](R& r) { r.datasets[d].type = 2; });
    recipe("half-ds" + n, [d](R& r) { r.datasets[d].type = 12; });
    recipe("shape-ds" + n, [d](R& r) { r.datasets[d].shape = 3; });
    recipe("rows-1e9-ds" + n, [d](R& r) { r.datasets[d].shape = 6; });
    recipe("nan-ds" + n, [d](R& r) { r.datasets[d].values = 3; });
    recipe("negative-ds" + n, [d](R& r) { r.datasets[d].values = 6; });
    recipe("unwritten-ds" + n, [d](R& r) { r.datasets[d].layout = 2; });
  }
  for (int t = 3; t < h5b::kNumTypeVariants; ++t)
    recipe("dtype" + std::to_string(t) + "-w_input", [t](R& r) { r.datasets[4].type = static_cast<uint8_t>(t); });
  for (int s = 1; s < h5b::kNumShapeVariants; ++s)
    recipe("shape" + std::to_string(s) + "-w_input", [s](R& r) { r.datasets[4].shape = static_cast<uint8_t>(s); });
  for (int l = 1; l < h5b::kNumLayoutVariants; ++l)
    recipe("layout" + std::to_string(l) + "-w_input", [l](R& r) { r.datasets[4].layout = static_cast<uint8_t>(l); });
  for (uint16_t keep : {uint16_t{0x0100}, uint16_t{0x8000}, uint16_t{0xF000}})
    recipe("truncated-" + std::to_string(keep), [keep](R& r) { r.truncate = keep; });
  for (uint32_t at : {0u, 8u, 40u, 96u, 700u, 3000u})
    recipe("poked-" + std::to_string(at), [at](R& r) { r.poke_at = at; r.poke_value = 0xff; r.poke_count = 4; });

  // The real writer's model files, raw, truncated and damaged.
  const std::string real = scratch.File("model", ".h5");
  for (int variant = 0; variant < 2; ++variant) {
    LstmConfig c;
    c.num_layers = variant == 0 ? 1 : 2;
    c.hidden = variant == 0 ? 2 : 4;
    c.neighbours = variant;
    c.dt = 0.1;
    LstmModel m(c);
    for (Eigen::Index i = 0; i < m.params().size(); ++i) m.params()[i] = 0.01 * static_cast<double>(i % 17);
    m.training_info = "[train]\nepochs = 1\n";
    SaveLstmModel(m, real);
    const Bytes file = ReadBytes(real);
    const std::string tag = variant == 0 ? "1x2-k0" : "2x4-k1";
    Put(dir, "seed-raw-writer-" + tag, WithMode(1, file));
    if (variant == 1) {
      for (size_t keep : {size_t{0}, size_t{100}, file.size() / 3, file.size() / 2, file.size() - 1})
        Put(dir, "seed-raw-truncated-" + std::to_string(keep),
            WithMode(1, Bytes(file.begin(), file.begin() + static_cast<long>(keep))));
    }
  }
  Put(dir, "seed-raw-empty", Bytes{1});
  Put(dir, "seed-raw-not-hdf5", WithMode(1, Text("not a model\n")));
  Put(dir, "seed-patch-none", Bytes{2});
  Put(dir, "seed-patch-truncate-half", Bytes{2, 0x00, 0x80});
  Put(dir, "seed-patch-bytes", Bytes{2, 0, 0, 0x00, 0x08, 0, 0xff, 0x80, 0x04, 0, 0x13});
}

// ---------------------------------------------------------------------------------------
// Configs

void ConfigSeeds(const std::string& dir, const std::string& source_dir, const std::string& endocp) {
  // Command bytes: 0 simulate, 1 train, 2 calibrate, 3 reproduce, 4 bench.
  auto put = [&](const std::string& name, uint8_t command, const std::string& text) {
    Put(dir, "seed-" + name, WithMode(command, Text(text)));
  };
  for (const auto& entry : std::filesystem::directory_iterator(source_dir + "/configs")) {
    if (entry.path().extension() != ".toml") continue;
    const Bytes b = ReadBytes(entry.path().string());
    const std::string text(b.begin(), b.end());
    const uint8_t command = text.find("[reproduce]") != std::string::npos ? 3 : 0;
    put("configs-" + entry.path().stem().string(), command, text);
  }
  if (!endocp.empty()) {
    const char* commands[] = {"simulate", "train", "calibrate", "reproduce", "bench"};
    for (uint8_t c : {0, 1, 3}) {
      const std::string cmd = "'" + endocp + "' " + commands[c] +
                              (c == 1 ? " --data run.h5" : "") + " --print-config";
      FILE* p = popen(cmd.c_str(), "r");
      if (p == nullptr) continue;
      std::string text;
      char buf[4096];
      size_t n;
      while ((n = fread(buf, 1, sizeof(buf), p)) > 0) text.append(buf, n);
      if (pclose(p) == 0) put(std::string("print-config-") + commands[c], c, text);
    }
  }
  put("calibrate", 2, "[calibrate]\nin = \"/etc/hostname\"\neps = 0.1\ndelta = 0.05\nscore = \"joint\"\njson = true\n");
  put("bench", 4, "[bench]\n");
  put("train", 1, "[train]\ndata = \"run.h5\"\nepisodes = \"0:100\"\ntest-episodes = \"100:\"\ngroup = [\"/\", \"/a\"]\nlayers = 1\nhidden = 8\n");
  put("empty", 0, "");
  put("section-only", 0, "[simulate]\n");
  put("wrong-section", 0, "[train]\nagents = 2\n");
  put("unknown-key", 0, "[simulate]\nagnets = 3\n");
  put("top-level-key", 0, "agents = 3\n");
  put("dotted-key", 0, "simulate.agents = 3\n");
  put("agents-string", 0, "[simulate]\nagents = \"two\"\n");
  put("agents-float", 0, "[simulate]\nagents = 2.5\n");
  put("agents-huge", 0, "[simulate]\nagents = 1e99\n");
  put("agents-out-of-range", 0, "[simulate]\nagents = 99\n");
  put("episodes-overflow", 0, "[simulate]\nepisodes = 9223372036854775808\n");
  put("seed-negative", 0, "[simulate]\nseed = -1\n");
  put("seed-overflow", 0, "[simulate]\nseed = 18446744073709551616\n");
  put("nan-values", 0, "[simulate]\ndiameter = nan\nmax-time = nan\nq = [nan]\n");
  put("inf-values", 0, "[simulate]\ndiameter = inf\ngoal-radius = -inf\n");
  put("q-list", 0, "[simulate]\nhorizon = 3\nq = [0.1, 0.2, 0.3]\nq-agent = [\"1=0.4\", \"1=0.1,0.2,0.3\"]\n");
  put("q-nested", 0, "[simulate]\nq = [[1, 2], [3]]\n");
  put("q-unterminated", 0, "[simulate]\nq = [1, 2\n");
  Put(dir, "finding-C4-unterminated-string", WithMode(0, Text("[simulate]\nout = \"abc\n")));
  Put(dir, "finding-C2-print-config-escapes",
      WithMode(0, Text("[simulate]\nout = \"a\\tb\\n\\\"c\\\\d\\u00e9\"\n")));
  put("string-control-chars", 0, std::string("[simulate]\nout = \"a\x01\x7f\rb\"\n"));
  put("string-not-utf8", 0, "[simulate]\nout = \"\xff\xfe\xc3\x28.h5\"\n");
  put("key-not-utf8", 0, "[simulate]\n\xff\xfe = 1\n");
  Put(dir, "finding-C2-print-config-doubles-backslashes",
      WithMode(0, Text("[simulate]\nout = 'C:\\path\\run.h5'\n")));
  Put(dir, "finding-C3-hash-inside-a-string", WithMode(0, Text("[simulate]\nout = \"run#1.h5\"\n")));
  put("multiline-string", 0, "[simulate]\nout = \"\"\"\nrun\n.h5\"\"\"\n");
  {
    static const char nul[] = "[simulate]\nagents = 2\0\nseed = 3\n";
    put("nul-bytes", 0, std::string(nul, sizeof(nul) - 1));
  }
  put("crlf", 0, "[simulate]\r\nagents = 3\r\nseed = 4\r\n");
  put("bom", 0, "\xef\xbb\xbf[simulate]\nagents = 3\n");
  put("comments", 0, "# c\n[simulate] # c\nagents = 3 # c\nout = \"a#b.h5\" # c\n");
  put("duplicate-keys", 0, "[simulate]\nagents = 3\nagents = 4\n");
  put("no-value", 0, "[simulate]\nagents =\n");
  put("no-key", 0, "[simulate]\n= 3\n");
  put("inline-table", 0, "[simulate]\nagents = {a = 1}\n");
  put("subsection", 0, "[simulate.sub]\nagents = 3\n");
  put("array-of-tables", 0, "[[simulate]]\nagents = 3\n");
  put("flag-values", 0, "[simulate]\nothers-use-q = 1\nignore-others = \"yes\"\nno-progress = true\n");
  put("print-config-key", 0, "[simulate]\nprint-config = false\nhelp = true\n");
  put("config-key", 0, "[simulate]\nconfig = \"other.toml\"\n");
  put("long-line", 0, "[simulate]\nout = \"" + std::string(60000, 'x') + ".h5\"\n");
  put("deep-array", 0, "[simulate]\nq = " + std::string(5000, '[') + "1" + std::string(5000, ']') + "\n");
  put("many-keys", 0, [] {
    std::string s = "[simulate]\n";
    for (int i = 0; i < 2000; ++i) s += "seed = " + std::to_string(i) + "\n";
    return s;
  }());
  put("train-ranges", 1, "[train]\nepisodes = \"5:3\"\ntest-episodes = \"x:y\"\ncache-mb = -1\n");
  put("calibrate-bad", 2, "[calibrate]\nin = \"/nonexistent/\xff.h5\"\neps = 0\ndelta = nan\nscore = \"median\"\n");
  put("reproduce-methods", 3, "[reproduce]\nmethods = [\"ncp\", \"xyz\"]\nagents = 3\n");
}

}  // namespace

int main(int argc, char** argv) {
  if (argc < 2) {
    std::fprintf(stderr, "usage: %s CORPUS_DIR [ENDOCP_BINARY]\n", argv[0]);
    return 2;
  }
  H5Eset_auto2(H5E_DEFAULT, nullptr, nullptr);
  const std::string root = argv[1];
  const std::string endocp = argc > 2 ? argv[2] : "";
  for (const char* sub : {"episode_set", "model_file", "config"})
    std::filesystem::create_directories(root + "/" + sub);
  Scratch scratch;
  EpisodeSetSeeds(root + "/episode_set", scratch);
  ModelSeeds(root + "/model_file", scratch);
  ConfigSeeds(root + "/config", ENDOCP_SOURCE_DIR, endocp);
  std::printf("wrote %d seed files under %s\n", g_written, root.c_str());
  return 0;
}
