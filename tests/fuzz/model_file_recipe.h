// A recipe for an LSTM model file (docs/predictor.md, "Model file") built with the raw
// HDF5 C API, independently of predictors/lstm_model.cpp. Every field chooses a variant;
// the all-zero recipe is a valid 2-layer, 4-hidden, 1-neighbour model at the file root.
#pragma once

#include <hdf5.h>

#include <algorithm>
#include <cstdint>
#include <string>
#include <vector>

#include "predictors/lstm_model.h"  // kLstmModelFormatVersion
#include "tests/fuzz/episode_set_recipe.h"
#include "tests/fuzz/fuzz_common.h"
#include "tests/fuzz/h5_build.h"

namespace endocp::fuzz {

enum ModelAttr { kMFormat, kMFormatVersion, kMNumLayers, kMHiddenSize, kMNeighbours,
                 kMNumFeatures, kMFeatureLayoutVersion, kMFeatureLayout, kMGateOrder, kMDt,
                 kMTraining, kNumModelAttrs };

// Datasets: 4 normalisation vectors, 3 per layer for layers 0..3 (layer 3 is one more than
// the largest allowed), then the output layer's weight and bias.
inline constexpr int kModelLayerSlots = 4;
inline constexpr int kNumModelDatasets = 4 + 3 * kModelLayerSlots + 2;

struct ModelRecipe {
  uint8_t layers = 0;      // 2, 1, 3, 0, 4, −1, 2^31 − 1, 2^40 (as int64)
  uint8_t hidden = 0;      // 4, 1, 128, 129, 0, −3, 2^20, 2^31 − 1
  uint8_t neighbours = 0;  // 1, 0, 7, 8, −1, 2^31 − 1
  uint8_t location = 0;    // ModelLocation()
  uint8_t libver = 0;      // h5b::CreateFile libver
  uint8_t format = 0;      // h5b::CreateFile format bits
  uint8_t seed = 0;
  uint8_t dt = 0;          // RecipeDt: 0.1, NaN, 0, −0.1, +Inf, 1e-300
  uint8_t extra_layer = 0; // 1: a layer group beyond num_layers
  uint8_t mismatch = 0;    // bits: 1 num_features + 1, 2 feature_layout for K + 1,
                           // 4 gate_order "i,g,f,o", 8 format "endocp-lstm-modeL",
                           // 16 format_version + 1, 32 feature_layout_version 2
  uint8_t attr[kNumModelAttrs] = {};  // h5b::NumberAttr / StringAttr variants
  DatasetVariant datasets[kNumModelDatasets];
  uint16_t truncate = 0;
  uint32_t poke_at = 0;
  uint8_t poke_value = 0;
  uint8_t poke_count = 0;
};

template <class R, class F>
void VisitModelFields(R& r, F&& f) {
  f(r.layers); f(r.hidden); f(r.neighbours); f(r.location); f(r.libver); f(r.format);
  f(r.seed); f(r.dt); f(r.extra_layer); f(r.mismatch);
  for (auto& a : r.attr) f(a);
  f(r.truncate); f(r.poke_at); f(r.poke_value); f(r.poke_count);
  for (auto& d : r.datasets) {  // last, so datasets added to the format extend the end
    f(d.presence); f(d.type); f(d.shape); f(d.layout); f(d.values);
  }
}

inline ModelRecipe ParseModelRecipe(const uint8_t* data, size_t size) {
  ModelRecipe r;
  ByteReader in(data, size);
  VisitModelFields(r, [&](auto& field) { in.Field(field); });
  return r;
}

inline std::vector<uint8_t> EncodeModelRecipe(ModelRecipe r) {
  ByteWriter out;
  VisitModelFields(r, [&](auto& field) { out.Field(field); });
  return out.Trimmed();
}

inline int64_t RecipeLayers(uint8_t c) {
  static const int64_t t[] = {2, 1, 3, 0, 4, -1, 2147483647, int64_t{1} << 40};
  return t[c % 8];
}
inline int64_t RecipeHidden(uint8_t c) {
  static const int64_t t[] = {4, 1, 128, 129, 0, -3, 1 << 20, 2147483647};
  return t[c % 8];
}
inline int64_t RecipeNeighbours(uint8_t c) {
  static const int64_t t[] = {1, 0, 7, 8, -1, 2147483647};
  return t[c % 6];
}

struct ModelLocation {
  std::string model;  // group holding the model ("/" = root)
  std::string load;   // group given to LoadLstmModel(path, group); "/" = LoadLstmModel(path)
};
inline ModelLocation ModelWhere(uint8_t c) {
  switch (c % 10) {
    case 0: return {"/", "/"};
    case 1: return {"/predictors/bcp", "/predictors/bcp"};
    case 2: return {"/\xff\xfe/m", "/\xff\xfe/m"};             // not UTF-8
    case 3: return {"/", "/normalization/input_mean"};          // a dataset
    case 4: return {"/", "/absent"};
    case 5: return {"/real", "/alias"};                         // soft link
    case 6: return {"/predictors/bcp", "/"};                    // root holds no model
    case 7: return {"/p/q", "p/q"};                             // relative name
    case 8: return {"/", "/ext"};                               // external link, missing file
    default: return {"/", "/self"};                             // external link to this file
  }
}

// docs/predictor.md's feature names for K neighbours.
inline std::string ModelFeatureLayout(int64_t k) {
  std::string s = "own_dx,own_dy,own_x,own_y";
  for (int64_t i = 0; i < k; ++i) {
    const std::string p = ",nb" + std::to_string(i) + "_";
    s += p + "rel_x" + p + "rel_y" + p + "dx" + p + "dy" + p + "present";
  }
  return s;
}

// Builds the file at `path`; returns the group to load ("/" = LoadLstmModel(path)).
inline std::string BuildModelFile(const std::string& path, const ModelRecipe& r) {
  namespace b = h5b;
  H5Eset_auto2(H5E_DEFAULT, nullptr, nullptr);
  const int64_t layers = RecipeLayers(r.layers), hidden = RecipeHidden(r.hidden),
                k = RecipeNeighbours(r.neighbours);
  const int64_t features = 4 + 5 * k;
  const auto hd = static_cast<hsize_t>(std::max<int64_t>(hidden, 1));
  const auto fd = static_cast<hsize_t>(std::max<int64_t>(features, 1));

  b::Id file = b::CreateFile(path, r.libver, r.format);
  if (!file.ok()) Finding("cannot create the recipe file " + path);
  const ModelLocation where = ModelWhere(r.location);
  b::Id root(H5Gopen2(file.get(), "/", H5P_DEFAULT), H5Gclose);
  b::Id loc = where.model == "/" ? b::Id(H5Gopen2(file.get(), "/", H5P_DEFAULT), H5Gclose)
                                 : b::MakeGroups(file.get(), where.model);
  const hid_t g = loc.get();

  const uint8_t m = r.mismatch;
  b::StringAttr(g, "format", m & 8 ? "endocp-lstm-modeL" : "endocp-lstm-model", r.attr[kMFormat]);
  b::NumberAttr(g, "format_version", H5T_STD_I32LE,
                kLstmModelFormatVersion + (m & 16 ? 1 : 0), r.attr[kMFormatVersion]);
  b::NumberAttr(g, "num_layers", H5T_STD_I32LE, static_cast<double>(layers), r.attr[kMNumLayers]);
  b::NumberAttr(g, "hidden_size", H5T_STD_I32LE, static_cast<double>(hidden), r.attr[kMHiddenSize]);
  b::NumberAttr(g, "neighbours", H5T_STD_I32LE, static_cast<double>(k), r.attr[kMNeighbours]);
  b::NumberAttr(g, "num_features", H5T_STD_I32LE, static_cast<double>(features + (m & 1 ? 1 : 0)),
                r.attr[kMNumFeatures]);
  b::NumberAttr(g, "feature_layout_version", H5T_STD_I32LE, m & 32 ? 2 : 1,
                r.attr[kMFeatureLayoutVersion]);
  const int64_t layout_k = std::clamp<int64_t>(k + (m & 2 ? 1 : 0), 0, 64);
  b::StringAttr(g, "feature_layout", ModelFeatureLayout(layout_k), r.attr[kMFeatureLayout]);
  b::StringAttr(g, "gate_order", m & 4 ? "i,g,f,o" : "i,f,g,o", r.attr[kMGateOrder]);
  b::NumberAttr(g, "dt", H5T_IEEE_F64LE, RecipeDt(r.dt), r.attr[kMDt]);
  b::StringAttr(g, "training", "[train]\nepochs = 1\n", r.attr[kMTraining]);

  const int64_t real_layers = std::clamp<int64_t>(layers, 0, kModelLayerSlots - 1);
  const int64_t made_layers = std::min<int64_t>(real_layers + (r.extra_layer & 1), kModelLayerSlots);
  for (int d = 0; d < kNumModelDatasets; ++d) {
    const DatasetVariant& v = r.datasets[d];
    b::DatasetPlan p;
    p.type = v.type;
    p.shape = v.shape;
    p.layout = v.layout;
    p.values = v.values;
    p.extendible = false;
    p.seed = Mix(r.seed, static_cast<uint64_t>(d));
    const uint64_t salt = Mix(r.seed + 7, static_cast<uint64_t>(d));
    p.value = [salt](uint64_t i) { return Unit(salt, i) - 0.5; };
    if (d < 4) {
      static const char* names[] = {"normalization/input_mean", "normalization/input_std",
                                    "normalization/output_mean", "normalization/output_std"};
      p.name = names[d];
      p.dims = {d < 2 ? fd : 2};
      if (d % 2 == 1) p.value = [salt](uint64_t i) { return 0.5 + Unit(salt, i); };
    } else if (d < 4 + 3 * kModelLayerSlots) {
      const int l = (d - 4) / 3, which = (d - 4) % 3;
      if (l >= made_layers) continue;
      const std::string grp = "lstm/layer_" + std::to_string(l);
      static const char* names[] = {"/w_input", "/w_recurrent", "/bias"};
      p.name = grp + names[which];
      const hsize_t in = l == 0 ? fd : hd;
      p.dims = which == 0 ? std::vector<hsize_t>{4 * hd, in}
               : which == 1 ? std::vector<hsize_t>{4 * hd, hd}
                            : std::vector<hsize_t>{4 * hd};
    } else {
      p.name = d == 4 + 3 * kModelLayerSlots ? "output/weight" : "output/bias";
      p.dims = d == 4 + 3 * kModelLayerSlots ? std::vector<hsize_t>{2, hd} : std::vector<hsize_t>{2};
    }
    // Parent groups ("normalization", "lstm/layer_1", ...), relative to the model's group.
    const size_t slash = p.name.find_last_of('/');
    std::string parent = where.model == "/" ? "" : where.model;
    parent += "/" + p.name.substr(0, slash);
    b::Id pg = b::MakeGroups(file.get(), parent);
    const std::string leaf = p.name.substr(slash + 1);
    switch (v.presence % 5) {
      case 1: continue;
      case 2: b::Id(H5Gcreate2(pg.get(), leaf.c_str(), H5P_DEFAULT, H5P_DEFAULT, H5P_DEFAULT), H5Gclose); continue;
      case 3: H5Lcreate_soft("/no/such/object", pg.get(), leaf.c_str(), H5P_DEFAULT, H5P_DEFAULT); continue;
      case 4: {
        const std::string target =
            (where.model == "/" ? "" : where.model) + "/normalization/input_mean";
        if (d != 0) {
          H5Lcreate_hard(file.get(), target.c_str(), pg.get(), leaf.c_str(), H5P_DEFAULT, H5P_DEFAULT);
          continue;
        }
        break;
      }
      default: break;
    }
    p.name = leaf;
    b::CreateDataset(pg.get(), p);
  }

  switch (r.location % 10) {
    case 5: H5Lcreate_soft("/real", root.get(), "alias", H5P_DEFAULT, H5P_DEFAULT); break;
    case 8:
      H5Lcreate_external("missing-\xff-model.h5", "/", root.get(), "ext", H5P_DEFAULT, H5P_DEFAULT);
      break;
    case 9: {
      const size_t slash = path.find_last_of('/');
      const std::string base = slash == std::string::npos ? path : path.substr(slash + 1);
      H5Lcreate_external(base.c_str(), "/", root.get(), "self", H5P_DEFAULT, H5P_DEFAULT);
      break;
    }
    default: break;
  }
  H5Eclear2(H5E_DEFAULT);
  loc.Reset();
  root.Reset();
  file.Reset();
  b::Damage(path, r.truncate, r.poke_at, r.poke_value, r.poke_count);
  return where.load;
}

}  // namespace endocp::fuzz
