// The --json documents of simulate, train and reproduce (docs/json.md), built from the
// results the commands print as tables. NaN and infinities become null.
#pragma once

#include <string>
#include <vector>

#include <nlohmann/json.hpp>

#include "engine/batch.h"
#include "engine/protocol.h"
#include "predictors/evaluate.h"
#include "predictors/lstm_trainer.h"

namespace endocp::cli {

// A number, or null when it is NaN or infinite.
nlohmann::ordered_json JsonNumber(double v);

// simulate: the run's shape, the metrics of every episode in the file and this
// invocation's throughput. `agents`, `solver` and `predictor` as configured.
nlohmann::ordered_json SimulateJson(const BatchResult& r, int agents, const std::string& solver,
                            const std::string& predictor, const std::string& out);

// One ADE/FDE table of train: `range` names its episodes ("validation split" or the
// --test-episodes range), `count` counts them; rows in order ("cv", "cv-kinematic", "lstm").
struct PredictorRow {
  std::string name;
  DisplacementErrors e;
};
nlohmann::ordered_json DisplacementTableJson(const std::string& range, int64_t count,
                                     const std::vector<PredictorRow>& rows);

// train: every epoch, the outcome and the model file; `tables` holds the validation and
// held-out tables (DisplacementTableJson) under "validation" and "test", null when absent.
nlohmann::ordered_json TrainJson(const LstmTrainResult& r, const std::string& model_file,
                         nlohmann::ordered_json tables);

// reproduce: every method's rows (metrics, radii, convergence) beside the paper's values
// where it has the row, and the run's totals.
nlohmann::ordered_json ReproduceJson(const ProtocolResult& r, const std::string& run_file);

}  // namespace endocp::cli
