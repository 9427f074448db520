// The trajectory predictor interface (TrajPred in the paper). A predictor instance is
// per-thread state for one episode at a time: Reset at the start, Observe once per time
// step with the joint state of all agents, then Predict each agent's next H positions.
// Implementations roll out recursively (each predicted step feeds the next).
#pragma once

#include <memory>
#include <string>

#include <Eigen/Core>

namespace endocp {

inline constexpr int kMaxPredictionHorizon = 30;
inline constexpr int kMaxPredictedAgents = 8;

// (N, 4) joint state rows (x, y, θ, v), fixed maximum size: no heap allocation.
using JointState =
    Eigen::Matrix<double, Eigen::Dynamic, 4, Eigen::RowMajor, kMaxPredictedAgents, 4>;
// (2, H) predicted positions, column k−1 is Ŷ_{t+k|t}.
using PredictedTrack = Eigen::Matrix<double, 2, kMaxPredictionHorizon>;

class TrajectoryPredictor {
 public:
  virtual ~TrajectoryPredictor() = default;
  // Starts a new episode with `num_agents` agents and prediction horizon `horizon`.
  virtual void Reset(int num_agents, int horizon) = 0;
  // Appends the joint state at the next time step (t = 0, 1, 2, …).
  virtual void Observe(const JointState& joint) = 0;
  // Predicts agent `agent`'s positions at t+1..t+H from everything observed so far.
  // Returns false if the prediction is not finite (the caller must not use it).
  virtual bool Predict(int agent, PredictedTrack& out) = 0;
  virtual std::string Name() const = 0;
};

// Constant velocity: the last observed displacement per step is repeated,
// Ŷ_{t+k} = p_t + k (p_t − p_{t−1}); at t = 0 the agent is predicted to stay put.
class ConstantVelocityPredictor final : public TrajectoryPredictor {
 public:
  void Reset(int num_agents, int horizon) override;
  void Observe(const JointState& joint) override;
  bool Predict(int agent, PredictedTrack& out) override;
  std::string Name() const override { return "cv"; }

 private:
  int num_agents_ = 0;
  int horizon_ = 0;
  int observed_ = 0;
  Eigen::Matrix<double, 2, kMaxPredictedAgents> last_;      // (2, N) p_t
  Eigen::Matrix<double, 2, kMaxPredictedAgents> previous_;  // (2, N) p_{t−1}
};

// Constant velocity from the state's speed and heading, Ŷ_{t+k} = p_t + k Δ v_t (cos θ_t,
// sin θ_t): the kinematic first step of the LSTM, without anything learned. A baseline.
class KinematicVelocityPredictor final : public TrajectoryPredictor {
 public:
  explicit KinematicVelocityPredictor(double dt) : dt_(dt) {}
  void Reset(int num_agents, int horizon) override;
  void Observe(const JointState& joint) override;
  bool Predict(int agent, PredictedTrack& out) override;
  std::string Name() const override { return "cv-kinematic"; }

 private:
  double dt_;
  int num_agents_ = 0, horizon_ = 0;
  JointState last_;
};

enum class PredictorKind { kConstantVelocity, kLstm };
const char* ToString(PredictorKind k);
PredictorKind ParsePredictorKind(const std::string& name);  // throws std::invalid_argument

class LstmModel;

struct PredictorSettings {
  PredictorKind kind = PredictorKind::kConstantVelocity;
  std::string model_path;  // HDF5 model file for lstm (docs/predictor.md)
  // Immutable lstm weights shared by every per-thread instance; LoadPredictorModel fills
  // it once from model_path. If null, each MakePredictor call loads model_path itself.
  std::shared_ptr<const LstmModel> lstm_model;
};

// For kind lstm without a loaded model: loads model_path into lstm_model, so the workers
// share one copy. Throws std::invalid_argument if model_path is empty, std::runtime_error
// naming the file and dataset if the file is bad. Does nothing for other kinds.
void LoadPredictorModel(PredictorSettings& settings);

// Builds one per-thread instance (throws as LoadPredictorModel).
std::unique_ptr<TrajectoryPredictor> MakePredictor(const PredictorSettings& settings);

}  // namespace endocp
