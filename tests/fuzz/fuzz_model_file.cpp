// Fuzz target: LSTM model files as `endocp simulate --predictor lstm --model F` and
// `LoadLstmModel(path, group)` (run files) read them.
//
// The first input byte selects the mode (mod 3), as in fuzz_episode_set.cpp:
//   0  recipe: the rest is a ModelRecipe (model_file_recipe.h) built with the raw HDF5 API;
//   1  raw: the rest is the file;
//   2  patch: the canonical valid model with a u16 truncation and (u24, u8) overwrites.
// Then LoadLstmModel(path) and, for a recipe naming a group, LoadLstmModel(path, group).
// Oracle (fuzz_common.h): errors are std::exceptions naming the file; a model that loads
// passes LstmModel::Validate (the reader let nothing invalid through); no HDF5 id is left
// open.
#include <hdf5.h>

#include <cstdint>
#include <string>
#include <vector>

#include "predictors/lstm_model.h"
#include "tests/fuzz/fuzz_common.h"
#include "tests/fuzz/model_file_recipe.h"

namespace {

using namespace endocp;
using namespace endocp::fuzz;

void CheckModel(const std::shared_ptr<const LstmModel>& model) {
  try {
    model->Validate("fuzz");
  } catch (const std::exception& e) {
    Finding(std::string("LoadLstmModel returned an invalid model: ") + e.what());
  }
}

// Bumped when libhdf5 could not close a built file, so the next input uses a fresh name.
int& Generation() {
  static int generation = 0;
  return generation;
}

Scratch& TheScratch() {
  static Scratch scratch;
  return scratch;
}

const std::vector<uint8_t>& ValidFile() {
  static const std::vector<uint8_t> bytes = [] {
    const std::string path = TheScratch().File("valid", ".h5");
    BuildModelFile(path, ModelRecipe{});
    return ReadBytes(path);
  }();
  return bytes;
}

}  // namespace

extern "C" int LLVMFuzzerTestOneInput(const uint8_t* data, size_t size) {
  H5Eset_auto2(H5E_DEFAULT, nullptr, nullptr);
  const std::string path =
      TheScratch().File("model" + (Generation() == 0 ? "" : std::to_string(Generation())), ".h5");
  const uint8_t mode = size > 0 ? data[0] % 3 : 0;
  const uint8_t* body = size > 0 ? data + 1 : data;
  const size_t body_size = size > 0 ? size - 1 : 0;
  std::string group = "/";
  if (mode == 0) {
    group = BuildModelFile(path, ParseModelRecipe(body, body_size));
  } else if (mode == 1) {
    WriteBytes(path, body, body_size);
  } else {
    std::vector<uint8_t> bytes = ValidFile();
    ByteReader in(body, body_size);
    uint16_t keep = 0;
    in.Field(keep);
    for (size_t at = 2; at + 4 <= body_size; at += 4) {
      const uint32_t pos = static_cast<uint32_t>(body[at]) |
                           static_cast<uint32_t>(body[at + 1]) << 8 |
                           static_cast<uint32_t>(body[at + 2]) << 16;
      bytes[pos % bytes.size()] = body[at + 3];
    }
    if (keep != 0) bytes.resize(bytes.size() * keep / 65536);
    WriteBytes(path, bytes.data(), bytes.size());
  }
  if (!h5b::OpenObjects(false).empty()) {
    // libhdf5 failed to close the file it built (not a reader's doing): skip this input and
    // build the next one under another name, since this one stays open inside HDF5.
    if (Verbose()) std::fprintf(stderr, "  (the recipe's file could not be closed; skipped)\n");
    ++Generation();
    return 0;
  }
  MaybeSave(path);
  ExpectCleanOutcome("LoadLstmModel(path)", path, [&] { CheckModel(LoadLstmModel(path)); });
  if (group != "/") {
    ExpectCleanOutcome("LoadLstmModel(path, group)", path,
                       [&] { CheckModel(LoadLstmModel(path, group)); });
  }
  const std::string left = h5b::OpenObjects(true);
  if (!left.empty()) Finding("LoadLstmModel left HDF5 objects open: " + left);
  return 0;
}
