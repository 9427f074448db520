// LSTM trajectory predictor (TrajPred in the paper), inference side. Per agent the
// recurrent state is advanced once per Observe (one cell step per layer); the first
// Predict after an Observe rolls out every agent at once, each predicted increment fed
// back as the next input, and later Predicts return those roll-outs. All agents of an
// episode go through one matrix–matrix gate product per layer and step (N columns), in
// float (docs/predictor.md, "Precision"). Everything is sized at construction or to
// compile-time maxima, so Observe and Predict allocate nothing
// (tests/predictors/test_lstm_nomalloc.cpp). Features and roll-out: docs/predictor.md.
#pragma once

#include <memory>
#include <string>
#include <vector>

#include <Eigen/Core>

#include "predictors/lstm_kernels.h"
#include "predictors/lstm_model.h"
#include "predictors/predictor.h"

namespace endocp {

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
  using StateMatrix =
      Eigen::Matrix<float, Eigen::Dynamic, Eigen::Dynamic, 0, kLstmMaxHidden, kMaxPredictedAgents>;
  using InputMatrix = Eigen::Matrix<float, Eigen::Dynamic, Eigen::Dynamic, 0,
                                    2 * kLstmMaxHidden, kMaxPredictedAgents>;
  using GateMatrix = Eigen::Matrix<float, Eigen::Dynamic, Eigen::Dynamic, 0,
                                   4 * kLstmMaxHidden, kMaxPredictedAgents>;

  // The other agents' points at the last observation, in agent i's frame; returns count.
  int OthersInFrame(int agent, FramePoint* others) const;
  // Writes x̃ (F) of column `col` of in_ for an agent at own point `self`, others given.
  void NormalisedFeatures(const FramePoint& self, const FramePoint* others, int num_others,
                          int col);
  // Every layer on the N columns of in_ (features already in place), state h, c updated;
  // then d̂_next = d + μ_y + σ_y ⊙ (W_out h_top + b_out) per column, from d (2, N).
  void StepAllAgents(StateMatrix* h, StateMatrix* c, const double (*d)[2], double (*d_next)[2]);
  // The roll-outs of every agent from the state at t into track_.
  void RollOutAll();

  std::shared_ptr<const LstmModel> model_;
  LstmInferenceWeights weights_;
  int num_agents_ = 0;
  int horizon_ = 0;
  int observed_ = 0;
  bool rolled_out_ = false;                     // track_ holds the roll-outs from t
  double frame_cos_[kMaxPredictedAgents] = {};  // cos θ_i(0): agent i's frame
  double frame_sin_[kMaxPredictedAgents] = {};  // sin θ_i(0)
  Eigen::Matrix<double, 4, kMaxPredictedAgents> last_;  // (4, N) last observed (x, y, θ, v)
  FramePoint self_[kMaxPredictedAgents] = {};           // agent i's (P, d) at t, own frame
  double next_[kMaxPredictedAgents][2] = {};            // d̂_{t+1} of agent i, own frame
  StateMatrix h_[kLstmMaxLayers], c_[kLstmMaxLayers];  // (H, N) per layer, advanced by Observe
  StateMatrix roll_h_[kLstmMaxLayers], roll_c_[kLstmMaxLayers];  // (H, N) the roll-outs' copies
  InputMatrix in_;  // [x; h_prev] (in_l + H, N) scratch, read with leading dimension in_l + H
  GateMatrix z_;                                        // (rows, N) scratch
  PredictedTrack track_[kMaxPredictedAgents];           // roll-out of agent i from t (world)
};

}  // namespace endocp
