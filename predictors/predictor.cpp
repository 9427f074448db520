#include "predictors/predictor.h"

#include <cmath>
#include <stdexcept>

#include "common/enum_names.h"
#include "predictors/lstm_model.h"
#include "predictors/lstm_predictor.h"

namespace endocp {

void ConstantVelocityPredictor::Reset(int num_agents, int horizon) {
  if (num_agents < 1 || num_agents > kMaxPredictedAgents)
    throw std::invalid_argument("ConstantVelocityPredictor: num_agents out of range");
  if (horizon < 1 || horizon > kMaxPredictionHorizon)
    throw std::invalid_argument("ConstantVelocityPredictor: horizon out of range");
  num_agents_ = num_agents;
  horizon_ = horizon;
  observed_ = 0;
  last_.setZero();
  previous_.setZero();
}

void ConstantVelocityPredictor::Observe(const JointState& joint) {
  previous_ = last_;
  for (int j = 0; j < num_agents_; ++j) {
    last_(0, j) = joint(j, 0);
    last_(1, j) = joint(j, 1);
  }
  if (observed_ == 0) previous_ = last_;
  ++observed_;
}

bool ConstantVelocityPredictor::Predict(int agent, PredictedTrack& out) {
  const Eigen::Vector2d p = last_.col(agent);
  const Eigen::Vector2d step = p - previous_.col(agent);
  Eigen::Vector2d y = p;
  for (int k = 0; k < horizon_; ++k) {
    y += step;  // recursive roll-out: Ŷ_{t+k+1} = Ŷ_{t+k} + (p_t − p_{t−1})
    out.col(k) = y;
  }
  return out.leftCols(horizon_).allFinite();
}

void KinematicVelocityPredictor::Reset(int num_agents, int horizon) {
  if (num_agents < 1 || num_agents > kMaxPredictedAgents || horizon < 1 ||
      horizon > kMaxPredictionHorizon)
    throw std::invalid_argument("KinematicVelocityPredictor: num_agents or horizon out of range");
  num_agents_ = num_agents;
  horizon_ = horizon;
  last_.setZero(num_agents, 4);
}

void KinematicVelocityPredictor::Observe(const JointState& joint) { last_ = joint; }

bool KinematicVelocityPredictor::Predict(int agent, PredictedTrack& out) {
  const double vx = dt_ * last_(agent, 3) * std::cos(last_(agent, 2));
  const double vy = dt_ * last_(agent, 3) * std::sin(last_(agent, 2));
  for (int k = 0; k < horizon_; ++k) {
    out(0, k) = last_(agent, 0) + (k + 1) * vx;
    out(1, k) = last_(agent, 1) + (k + 1) * vy;
  }
  return out.leftCols(horizon_).allFinite();
}

constexpr EnumName<PredictorKind> kPredictorNames[] = {{PredictorKind::kConstantVelocity, "cv"},
                                                        {PredictorKind::kLstm, "lstm"}};

const char* ToString(PredictorKind k) { return NameOf(k, kPredictorNames); }

PredictorKind ParsePredictorKind(const std::string& name) {
  return ValueNamed(name, kPredictorNames, "predictor");
}

void LoadPredictorModel(PredictorSettings& settings) {
  if (settings.kind != PredictorKind::kLstm || settings.lstm_model) return;
  if (settings.model_path.empty())
    throw std::invalid_argument("predictor 'lstm' needs a model file (model_path, --model)");
  settings.lstm_model = LoadLstmModel(settings.model_path);
}

std::unique_ptr<TrajectoryPredictor> MakePredictor(const PredictorSettings& settings) {
  switch (settings.kind) {
    case PredictorKind::kConstantVelocity: return std::make_unique<ConstantVelocityPredictor>();
    case PredictorKind::kLstm: {
      PredictorSettings s = settings;
      LoadPredictorModel(s);
      return std::make_unique<LstmPredictor>(s.lstm_model);
    }
  }
  throw std::invalid_argument("MakePredictor: unknown predictor kind");
}

}  // namespace endocp
