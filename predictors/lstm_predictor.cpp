// Inference only: this translation unit is also compiled into
// tests/predictors/test_lstm_nomalloc.cpp under EIGEN_RUNTIME_NO_MALLOC, so it must hold
// nothing but the LstmPredictor and the cell kernels (docs/predictor.md, "No allocation").
#include "predictors/lstm_predictor.h"

#include <stdexcept>
#include <utility>

#include "predictors/lstm_cell.h"

namespace endocp {

void LstmState::Reset(int layers, int hidden) {
  for (int l = 0; l < layers; ++l) {
    h[l].setZero(hidden);
    c[l].setZero(hidden);
  }
}

void LstmCellStep(const LstmModel& model, int layer, const double* x, LstmHiddenVector& h,
                  LstmHiddenVector& c, LstmGateVector& gates) {
  const int n = model.hidden();
  gates.resize(4 * n);
  const Eigen::Map<const Eigen::VectorXd> xin(x, model.layer_input(layer));
  gates.noalias() = model.W(layer) * xin;
  gates.noalias() += model.U(layer) * h;
  gates += model.B(layer);
  LstmCellGates(gates, c, c, LstmNoTanhC{}, h);  // c in place
}

void LstmForwardStep(const LstmModel& model, const double* x_normalised, LstmState& state,
                     LstmGateVector& gates, double* y) {
  const double* in = x_normalised;
  for (int l = 0; l < model.num_layers(); ++l) {
    LstmCellStep(model, l, in, state.h[l], state.c[l], gates);
    in = state.h[l].data();
  }
  const int top = model.num_layers() - 1;
  Eigen::Map<Eigen::Vector2d> out(y);
  out.noalias() = model.Wout() * state.h[top];
  out += model.Bout();
}

LstmPredictor::LstmPredictor(std::shared_ptr<const LstmModel> model) : model_(std::move(model)) {
  if (!model_) throw std::invalid_argument("LstmPredictor: no model");
  last_.setZero();
  gates_.setZero(4 * model_->hidden());
  x_.setZero(model_->num_features());
}

void LstmPredictor::Reset(int num_agents, int horizon) {
  if (num_agents < 1 || num_agents > kMaxPredictedAgents)
    throw std::invalid_argument("LstmPredictor: num_agents out of range");
  if (horizon < 1 || horizon > kMaxPredictionHorizon)
    throw std::invalid_argument("LstmPredictor: horizon out of range");
  num_agents_ = num_agents;
  horizon_ = horizon;
  observed_ = 0;
  for (int i = 0; i < num_agents; ++i) state_[i].Reset(model_->num_layers(), model_->hidden());
  rollout_.Reset(model_->num_layers(), model_->hidden());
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
                                       int num_others) {
  const LstmNormalization& nz = model_->normalization;
  const int f = model_->num_features();
  int slots[kLstmMaxNeighbours];
  BuildLstmFeatures(self.px, self.py, self.dx, self.dy, others, num_others,
                    model_->config().neighbours, x_.data(), slots);
  for (int i = 0; i < f; ++i) x_[i] = (x_[i] - nz.input_mean[i]) / nz.input_std[i];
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
  const LstmNormalization& nz = model_->normalization;
  FramePoint others[kMaxPredictedAgents];
  for (int i = 0; i < num_agents_; ++i) {
    self_[i] = ToAgentFrame(frame_cos_[i], frame_sin_[i], last_.col(i).data(), dt);
    const int m = OthersInFrame(i, others);
    NormalisedFeatures(self_[i], others, m);
    double y[kLstmOutputs];
    LstmForwardStep(*model_, x_.data(), state_[i], gates_, y);
    next_[i][0] = self_[i].dx + (nz.output_mean[0] + nz.output_std[0] * y[0]);
    next_[i][1] = self_[i].dy + (nz.output_mean[1] + nz.output_std[1] * y[1]);
  }
  ++observed_;
}

bool LstmPredictor::Predict(int agent, PredictedTrack& out) {
  if (observed_ == 0 || agent < 0 || agent >= num_agents_) return false;
  const LstmNormalization& nz = model_->normalization;
  const double c0 = frame_cos_[agent], s0 = frame_sin_[agent];
  FramePoint others[kMaxPredictedAgents];
  FramePoint shifted[kMaxPredictedAgents];
  const int m = OthersInFrame(agent, others);

  // Ŷ_1 = P_t + d_t is kinematic; d̂_1 came from Observe's cell step at t.
  const FramePoint& self = self_[agent];
  double yx = self.px + self.dx, yy = self.py + self.dy;  // Ŷ_k
  double dx = next_[agent][0], dy = next_[agent][1];      // d̂_k
  FromAgentFrame(c0, s0, yx, yy, &out(0, 0), &out(1, 0));
  for (int l = 0; l < model_->num_layers(); ++l) {
    rollout_.h[l] = state_[agent].h[l];
    rollout_.c[l] = state_[agent].c[l];
  }
  for (int k = 1; k < horizon_; ++k) {
    const double px = yx, py = yy, pdx = dx, pdy = dy;  // Ŷ_k, d̂_k
    yx = px + pdx;                                      // Ŷ_{k+1} = Ŷ_k + d̂_k
    yy = py + pdy;
    FromAgentFrame(c0, s0, yx, yy, &out(0, k), &out(1, k));
    if (k + 1 < horizon_) {
      // Feed the prediction back: x̂_{t+k} from (Ŷ_k, d̂_k) and the others' constant-velocity
      // extrapolation, one cell step, d̂_{k+1} = d̂_k + (μ_y + σ_y ⊙ ỹ).
      for (int j = 0; j < m; ++j) shifted[j] = ExtrapolateConstantVelocity(others[j], k);
      NormalisedFeatures(FramePoint{px, py, pdx, pdy}, shifted, m);
      double y[kLstmOutputs];
      LstmForwardStep(*model_, x_.data(), rollout_, gates_, y);
      dx = pdx + (nz.output_mean[0] + nz.output_std[0] * y[0]);
      dy = pdy + (nz.output_mean[1] + nz.output_std[1] * y[1]);
    }
  }
  return out.leftCols(horizon_).allFinite();
}

}  // namespace endocp
