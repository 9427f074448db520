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

}  // namespace

extern "C" int LLVMFuzzerTestOneInput(const uint8_t* data, size_t size) {
  const Hdf5Input in = MakeHdf5Input(
      "model", data, size,
      [](const std::string& path, const uint8_t* body, size_t n) {
        return BuildModelFile(path, ParseModelRecipe(body, n));
      },
      [](const std::string& path) { BuildModelFile(path, ModelRecipe{}); });
  if (!in.usable) return 0;
  const std::string& path = in.path;
  const std::string& group = in.group;
  ExpectCleanOutcome("LoadLstmModel(path)", path, [&] { CheckModel(LoadLstmModel(path)); });
  if (group != "/") {
    ExpectCleanOutcome("LoadLstmModel(path, group)", path,
                       [&] { CheckModel(LoadLstmModel(path, group)); });
  }
  const std::string left = h5b::OpenObjects(true);
  if (!left.empty()) Finding("LoadLstmModel left HDF5 objects open: " + left);
  return 0;
}
