// Inference only: this translation unit is also compiled into
// tests/predictors/test_lstm_nomalloc.cpp under EIGEN_RUNTIME_NO_MALLOC (with the kernels,
// lstm_kernels.cpp), so it must hold nothing but the LstmPredictor (docs/predictor.md,
// "No allocation").
#include "predictors/lstm_predictor.h"

#include <algorithm>
#include <cstddef>
#include <cstring>
#include <stdexcept>
#include <utility>

namespace endocp {
namespace {

std::shared_ptr<const LstmModel> NonNull(std::shared_ptr<const LstmModel> model) {
  if (!model) throw std::invalid_argument("LstmPredictor: no model");
  return model;
}

}  // namespace

LstmPredictor::LstmPredictor(std::shared_ptr<const LstmModel> model)
    : model_(NonNull(std::move(model))), weights_(*model_) {
  last_.setZero();
  const int n = model_->hidden();
  for (int l = 0; l < model_->num_layers(); ++l) {
    h_[l].setZero(n, kMaxPredictedAgents);
    c_[l].setZero(n, kMaxPredictedAgents);
    roll_h_[l].setZero(n, kMaxPredictedAgents);
    roll_c_[l].setZero(n, kMaxPredictedAgents);
  }
  // Layer l reads (in_l + H, N) with leading dimension in_l + H; the largest is in_.
  in_.setZero(std::max(model_->num_features(), n) + n, kMaxPredictedAgents);
  z_.setZero(weights_.rows(), kMaxPredictedAgents);
}

void LstmPredictor::Reset(int num_agents, int horizon) {
  if (num_agents < 1 || num_agents > kMaxPredictedAgents)
    throw std::invalid_argument("LstmPredictor: num_agents out of range");
  if (horizon < 1 || horizon > kMaxPredictionHorizon)
    throw std::invalid_argument("LstmPredictor: horizon out of range");
  num_agents_ = num_agents;
  horizon_ = horizon;
  observed_ = 0;
  rolled_out_ = false;
  for (int l = 0; l < model_->num_layers(); ++l) {
    h_[l].setZero();
    c_[l].setZero();
  }
}

int LstmPredictor::OthersInFrame(int agent, FramePoint* others) const {
  const double dt = model_->config().dt;
  int m = 0;
  for (int j = 0; j < num_agents_; ++j) {
    if (j == agent) continue;
    others[m++] = ToAgentFrame(frame_cos_[agent], frame_sin_[agent], last_.col(j).data(), dt);
  }
  return m;
}

void LstmPredictor::NormalisedFeatures(const FramePoint& self, const FramePoint* others,
                                       int num_others, int col) {
  const LstmNormalization& nz = model_->normalization;
  const int f = model_->num_features();
  int slots[kLstmMaxNeighbours];
  double x[kLstmMaxFeatures];
  BuildLstmFeatures(self.px, self.py, self.dx, self.dy, others, num_others,
                    model_->config().neighbours, x, slots);
  const int depth = weights_.depth(0);
  float* dst = in_.data() + static_cast<size_t>(col) * depth;
  for (int i = 0; i < f; ++i) dst[i] = static_cast<float>((x[i] - nz.input_mean[i]) / nz.input_std[i]);
}

void LstmPredictor::StepAllAgents(StateMatrix* h, StateMatrix* c, const double (*d)[2],
                                  double (*d_next)[2]) {
  const int n = model_->hidden(), layers = model_->num_layers(), cols = num_agents_;
  for (int l = 0; l < layers; ++l) {
    const int depth = weights_.depth(l), in = depth - n;
    // [x; h_prev] per column: x is in place for layer 0; above, x is this step's h of the
    // layer below (written by the previous iteration).
    for (int col = 0; col < cols; ++col) {
      float* dst = in_.data() + static_cast<size_t>(col) * depth;
      if (l > 0) std::copy_n(h[l - 1].data() + static_cast<size_t>(col) * n, in, dst);
      std::copy_n(h[l].data() + static_cast<size_t>(col) * n, n, dst + in);
    }
    LstmCellStepBatch(weights_, n, l, in_.data(), cols, z_.data(), c[l].data(), h[l].data());
  }
  const LstmNormalization& nz = model_->normalization;
  const float* wo = weights_.out_w();
  const float* top = h[layers - 1].data();
  for (int col = 0; col < cols; ++col) {
    float y0 = weights_.out_b()[0], y1 = weights_.out_b()[1];
    const float* hc = top + static_cast<size_t>(col) * n;
    for (int k = 0; k < n; ++k) {
      y0 += wo[2 * k] * hc[k];
      y1 += wo[2 * k + 1] * hc[k];
    }
    d_next[col][0] = d[col][0] + (nz.output_mean[0] + nz.output_std[0] * static_cast<double>(y0));
    d_next[col][1] = d[col][1] + (nz.output_mean[1] + nz.output_std[1] * static_cast<double>(y1));
  }
}

void LstmPredictor::Observe(const JointState& joint) {
  const double dt = model_->config().dt;
  for (int j = 0; j < num_agents_; ++j) last_.col(j) = joint.row(j).transpose();
  if (observed_ == 0) {
    // Each agent's frame is fixed by its heading at the first observation.
    for (int i = 0; i < num_agents_; ++i) {
      frame_cos_[i] = std::cos(last_(2, i));
      frame_sin_[i] = std::sin(last_(2, i));
    }
  }
  FramePoint others[kMaxPredictedAgents];
  double d[kMaxPredictedAgents][2];
  for (int i = 0; i < num_agents_; ++i) {
    self_[i] = ToAgentFrame(frame_cos_[i], frame_sin_[i], last_.col(i).data(), dt);
    const int m = OthersInFrame(i, others);
    NormalisedFeatures(self_[i], others, m, i);
    d[i][0] = self_[i].dx;
    d[i][1] = self_[i].dy;
  }
  StepAllAgents(h_, c_, d, next_);
  ++observed_;
  rolled_out_ = false;
}

void LstmPredictor::RollOutAll() {
  const int agents = num_agents_, H = horizon_;
  FramePoint others[kMaxPredictedAgents][kMaxPredictedAgents];
  FramePoint shifted[kMaxPredictedAgents];
  int num_others[kMaxPredictedAgents];
  double y[kMaxPredictedAgents][2], d[kMaxPredictedAgents][2], d_next[kMaxPredictedAgents][2];
  for (int i = 0; i < agents; ++i) {
    num_others[i] = OthersInFrame(i, others[i]);
    // Ŷ_1 = P_t + d_t is kinematic; d̂_1 came from Observe's cell step at t.
    const FramePoint& self = self_[i];
    y[i][0] = self.px + self.dx;
    y[i][1] = self.py + self.dy;
    d[i][0] = next_[i][0];
    d[i][1] = next_[i][1];
    FromAgentFrame(frame_cos_[i], frame_sin_[i], y[i][0], y[i][1], &track_[i](0, 0),
                   &track_[i](1, 0));
  }
  for (int l = 0; l < model_->num_layers(); ++l) {
    roll_h_[l] = h_[l];
    roll_c_[l] = c_[l];
  }
  for (int k = 1; k < H; ++k) {
    const bool step = k + 1 < H;
    for (int i = 0; i < agents; ++i) {
      const double px = y[i][0], py = y[i][1];  // Ŷ_k
      y[i][0] = px + d[i][0];                   // Ŷ_{k+1} = Ŷ_k + d̂_k
      y[i][1] = py + d[i][1];
      FromAgentFrame(frame_cos_[i], frame_sin_[i], y[i][0], y[i][1], &track_[i](0, k),
                     &track_[i](1, k));
      if (step) {
        // Feed the prediction back: x̂_{t+k} from (Ŷ_k, d̂_k) and the others'
        // constant-velocity extrapolation.
        for (int j = 0; j < num_others[i]; ++j)
          shifted[j] = ExtrapolateConstantVelocity(others[i][j], k);
        NormalisedFeatures(FramePoint{px, py, d[i][0], d[i][1]}, shifted, num_others[i], i);
      }
    }
    if (!step) break;
    // One cell step of every agent's roll-out, d̂_{k+1} = d̂_k + (μ_y + σ_y ⊙ ỹ).
    StepAllAgents(roll_h_, roll_c_, d, d_next);
    std::copy_n(&d_next[0][0], 2 * agents, &d[0][0]);
  }
  rolled_out_ = true;
}

bool LstmPredictor::Predict(int agent, PredictedTrack& out) {
  if (observed_ == 0 || agent < 0 || agent >= num_agents_) return false;
  if (!rolled_out_) RollOutAll();
  out.leftCols(horizon_) = track_[agent].leftCols(horizon_);
  return out.leftCols(horizon_).allFinite();
}

}  // namespace endocp
