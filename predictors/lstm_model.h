// The LSTM trajectory predictor's immutable model: configuration, normalisation and one
// flat parameter vector with typed views, plus its HDF5 form: a model file or a group of a
// larger file (docs/predictor.md).
// A loaded model is shared read-only (std::shared_ptr<const LstmModel>) by every
// per-thread LstmPredictor.
#pragma once

#include <cstdint>
#include <memory>
#include <string>

#include <Eigen/Core>

#include "common/bounds.h"
#include "predictors/lstm_features.h"

namespace endocp {

inline constexpr int kLstmMaxLayers = 3;
inline constexpr int kLstmMaxHidden = 128;
inline constexpr int kLstmMaxNeighbours = 7;
inline constexpr int kLstmMaxFeatures = kLstmOwnFeatures + kLstmNeighbourFeatures * kLstmMaxNeighbours;
inline constexpr int kLstmOutputs = 2;  // change of the next position increment (x, y)

// Model file layout version written to and required from the `format_version` attribute.
inline constexpr int kLstmModelFormatVersion = 1;
inline constexpr const char* kLstmModelFormat = "endocp-lstm-model";

struct LstmConfig {
  int num_layers = 2;   // stacked LSTM layers d, 1..kLstmMaxLayers
  int hidden = 64;      // hidden units per layer, 1..kLstmMaxHidden
  int neighbours = 1;   // K nearest other agents in the input features, 0..kLstmMaxNeighbours
  double dt = 0.1;      // Δ the kinematic features assume [s] (the training data's dt)

  static constexpr Bounds kNumLayersBounds = Bounds::Closed(1, kLstmMaxLayers);
  static constexpr Bounds kHiddenBounds = Bounds::Closed(1, kLstmMaxHidden);
  static constexpr Bounds kNeighboursBounds = Bounds::Closed(0, kLstmMaxNeighbours);

  int num_features() const { return LstmNumFeatures(neighbours); }  // F = 4 + 5K
  void Validate() const;  // throws std::invalid_argument naming the field
  void ValidateArchitecture() const;  // the same without dt
};

// Inputs: x̃ = (x − input_mean) / input_std. Output: the network's ỹ (2) is the change of
// the agent's position increment, d̂_{τ+1} = d_τ + output_mean + output_std ⊙ ỹ [m/step].
struct LstmNormalization {
  Eigen::VectorXd input_mean;   // (F) [feature units]
  Eigen::VectorXd input_std;    // (F) > 0
  Eigen::VectorXd output_mean;  // (2) [m/step]
  Eigen::VectorXd output_std;   // (2) > 0 [m/step]
};

class LstmModel {
 public:
  // Zero parameters and identity normalisation; throws std::invalid_argument.
  explicit LstmModel(const LstmConfig& config);

  const LstmConfig& config() const { return config_; }
  int num_features() const { return config_.num_features(); }
  int hidden() const { return config_.hidden; }
  int num_layers() const { return config_.num_layers; }
  int layer_input(int l) const { return l == 0 ? num_features() : config_.hidden; }

  // θ, all weights in one vector. Per layer l: W_l (4H, in_l), U_l (4H, H), b_l (4H); then
  // W_out (2, H), b_out (2). Matrices are column-major; gate rows are ordered i, f, g, o.
  Eigen::VectorXd& params() { return params_; }
  const Eigen::VectorXd& params() const { return params_; }
  int64_t num_params() const { return params_.size(); }

  int64_t w_offset(int l) const { return layer_offset_[l]; }
  int64_t u_offset(int l) const { return w_offset(l) + 4LL * hidden() * layer_input(l); }
  int64_t b_offset(int l) const { return u_offset(l) + 4LL * hidden() * hidden(); }
  int64_t out_w_offset() const { return layer_offset_[num_layers()]; }
  int64_t out_b_offset() const { return out_w_offset() + kLstmOutputs * hidden(); }

  const double* w(int l) const { return params_.data() + w_offset(l); }
  const double* u(int l) const { return params_.data() + u_offset(l); }
  const double* b(int l) const { return params_.data() + b_offset(l); }
  const double* out_w() const { return params_.data() + out_w_offset(); }
  const double* out_b() const { return params_.data() + out_b_offset(); }

  Eigen::Map<const Eigen::MatrixXd> W(int l) const {
    return {w(l), 4 * hidden(), layer_input(l)};
  }
  Eigen::Map<const Eigen::MatrixXd> U(int l) const { return {u(l), 4 * hidden(), hidden()}; }
  Eigen::Map<const Eigen::VectorXd> B(int l) const { return {b(l), 4 * hidden()}; }
  Eigen::Map<const Eigen::MatrixXd> Wout() const { return {out_w(), kLstmOutputs, hidden()}; }
  Eigen::Map<const Eigen::VectorXd> Bout() const { return {out_b(), kLstmOutputs}; }

  LstmNormalization normalization;
  std::string training_info;  // free text (the training configuration), stored in the file

  // Throws std::invalid_argument if a size disagrees with the config or a value is not
  // finite (or a std not > 0); `what` prefixes the message.
  void Validate(const std::string& what) const;

 private:
  LstmConfig config_;
  int64_t layer_offset_[kLstmMaxLayers + 1] = {};
  Eigen::VectorXd params_;
};

// A model is a set of attributes and datasets (docs/predictor.md) at an HDF5 location: the
// root of a model file, or a group of a larger file (e.g. /predictors/bcp of a run file).
// Locations are hid_t values, passed as int64_t so this header does not include hdf5.h.

// Writes the model's attributes and datasets into the existing, empty HDF5 group or file
// `location`; `label` names the place in error messages, e.g. "run.h5:/predictors/bcp".
// Every object it creates has no timestamps; for byte-reproducible output the caller must
// create the file with H5Pset_obj_track_times(fcpl, 0) (and any groups it creates, such as
// `location` itself, with a gcpl doing the same). Throws std::invalid_argument for an
// invalid model, std::runtime_error "<label>: <object>: <what failed>" on HDF5 failure.
// `checksum` stores each weight dataset as one chunk with the Fletcher-32 filter, so that a
// damaged model fails to load (h5::DamagedData) instead of predicting with wrong weights.
void WriteLstmModel(const LstmModel& model, int64_t location, const std::string& label,
                    bool checksum = true);

// Reads and validates a model from a group or file written by WriteLstmModel or
// SaveLstmModel, with the same checks and messages as LoadLstmModel (`label` in place of
// the file name; object names are relative to `location`, e.g. '/lstm/layer_0/w_input').
std::shared_ptr<const LstmModel> ReadLstmModel(int64_t location, const std::string& label);

// Writes the model to `path` atomically (a temporary file beside it, fsync, rename) with
// WriteLstmModel at the file root. Throws std::invalid_argument for an invalid model,
// std::runtime_error naming the file for an I/O failure.
void SaveLstmModel(const LstmModel& model, const std::string& path, bool checksum = true);

// Reads and validates a model file. Any problem (not HDF5, truncated, other format or
// version, missing dataset, wrong shape or feature count, non-finite value) throws
// std::runtime_error "<path>: <object>: <what is wrong>".
std::shared_ptr<const LstmModel> LoadLstmModel(const std::string& path);

// Opens `path` read-only and reads the model in group `group` ("/" = the file root, i.e. a
// model file, exactly LoadLstmModel(path)). Errors are labelled "<path>:<group>"; a missing
// group throws std::runtime_error, an empty `group` std::invalid_argument.
std::shared_ptr<const LstmModel> LoadLstmModel(const std::string& path, const std::string& group);

}  // namespace endocp
