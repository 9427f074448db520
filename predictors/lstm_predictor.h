// LSTM trajectory predictor (TrajPred in the paper), inference side. Per agent the
// recurrent state is advanced once per Observe (one cell step per layer); Predict copies
// it and rolls out recursively, each predicted increment fed back as the next input.
// Everything is sized to compile-time maxima, so Observe and Predict allocate nothing
// (tests/predictors/test_lstm_nomalloc.cpp). Features and roll-out: docs/predictor.md.
#pragma once

#include <memory>
#include <string>

#include <Eigen/Core>

#include "predictors/lstm_model.h"
#include "predictors/predictor.h"

namespace endocp {

using LstmHiddenVector = Eigen::Matrix<double, Eigen::Dynamic, 1, 0, kLstmMaxHidden, 1>;
using LstmGateVector = Eigen::Matrix<double, Eigen::Dynamic, 1, 0, 4 * kLstmMaxHidden, 1>;
using LstmFeatureVector = Eigen::Matrix<double, Eigen::Dynamic, 1, 0, kLstmMaxFeatures, 1>;

// Recurrent state of one agent: h and c per layer, each (H).
struct LstmState {
  LstmHiddenVector h[kLstmMaxLayers];
  LstmHiddenVector c[kLstmMaxLayers];
  void Reset(int layers, int hidden);  // zero state of the given size
};

// One cell step of layer l with input x (in_l):
//   z = W_l x + U_l h + b_l;  i, f, o = σ(z_i, z_f, z_o), g = tanh(z_g)
//   c ← f ⊙ c + i ⊙ g;  h ← o ⊙ tanh(c).
// `gates` is scratch (4H). The gate arithmetic is LstmCellGates (lstm_cell.h), the same
// code training runs.
void LstmCellStep(const LstmModel& model, int layer, const double* x, LstmHiddenVector& h,
                  LstmHiddenVector& c, LstmGateVector& gates);

// All layers with normalised input x̃ (F), then the output ỹ = W_out h_top + b_out (2).
void LstmForwardStep(const LstmModel& model, const double* x_normalised, LstmState& state,
                     LstmGateVector& gates, double* y);

class LstmPredictor final : public TrajectoryPredictor {
 public:
  // Throws std::invalid_argument if `model` is null.
  explicit LstmPredictor(std::shared_ptr<const LstmModel> model);

  void Reset(int num_agents, int horizon) override;
  void Observe(const JointState& joint) override;
  bool Predict(int agent, PredictedTrack& out) override;
  std::string Name() const override { return "lstm"; }

  const LstmModel& model() const { return *model_; }

 private:
  // The other agents' points at the last observation, in agent i's frame; returns count.
  int OthersInFrame(int agent, FramePoint* others) const;
  // x̃ (F) for agent i at own point `self` with the others given.
  void NormalisedFeatures(const FramePoint& self, const FramePoint* others, int num_others);

  std::shared_ptr<const LstmModel> model_;
  int num_agents_ = 0;
  int horizon_ = 0;
  int observed_ = 0;
  double frame_cos_[kMaxPredictedAgents] = {};  // cos θ_i(0): agent i's frame
  double frame_sin_[kMaxPredictedAgents] = {};  // sin θ_i(0)
  Eigen::Matrix<double, 4, kMaxPredictedAgents> last_;  // (4, N) last observed (x, y, θ, v)
  FramePoint self_[kMaxPredictedAgents] = {};           // agent i's (P, d) at t, own frame
  double next_[kMaxPredictedAgents][2] = {};            // d̂_{t+1} of agent i, own frame
  LstmState state_[kMaxPredictedAgents];                // advanced by Observe
  LstmState rollout_;                                   // Predict's working copy
  LstmGateVector gates_;                                // (4H) scratch
  LstmFeatureVector x_;                                 // (F) scratch, normalised
};

}  // namespace endocp
