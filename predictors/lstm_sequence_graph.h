// The training graph of one agent-episode: the teacher-forced prefix, the recursive
// roll-out from every window's prediction time (the roll-out of lstm_predictor.h, batched
// over windows), the roll-out loss and BPTT through all of it (docs/predictor.md,
// "Training"). The cell arithmetic is lstm_cell.h, the same code inference runs.
#pragma once

#include <cstdint>
#include <vector>

#include <Eigen/Core>

#include "predictors/lstm_features.h"
#include "predictors/lstm_model.h"
#include "predictors/trajectory_source.h"

namespace endocp {

// One agent of one episode in that agent's frame (lstm_features.h).
struct AgentSequence {
  int rows = 0;
  int num_others = 0;
  std::vector<FramePoint> self;    // (rows)
  std::vector<FramePoint> others;  // (rows, num_others), the other agents in index order
};
void MakeAgentSequence(const Trajectory& trajectory, int agent, double dt, AgentSequence& out);

// Prediction times of a sequence: t = 0, s, 2s, … with t + H ≤ rows − 1.
int NumWindows(int rows, int horizon, int stride);

// Forward (and optionally backward) pass over every window of one agent-episode: the
// teacher-forced prefix t = 0 … t_last (the state the hot loop carries), then from each
// window's t the roll-out of lstm_predictor.h. Per-thread workspace, reused across calls;
// one instance is used by one thread at a time.
//
// T is the arithmetic of the network and the roll-out (weights, gates, states, positions):
// double for the reference and the gradient tests, float for training (twice the SIMD
// width; docs/predictor.md, "Precision"). Features are built in double, then rounded to
// T; losses are summed in double.
template <class T>
class LstmSequenceGraphT {
 public:
  using Matrix = Eigen::Matrix<T, Eigen::Dynamic, Eigen::Dynamic>;
  using Vector = Eigen::Matrix<T, Eigen::Dynamic, 1>;
  using Matrix2X = Eigen::Matrix<T, 2, Eigen::Dynamic>;

  // Returns Σ_windows (1/H) Σ_{k=1..H} ‖Ŷ_{t+k|t} − p_{t+k}‖² [m²] with the parameters
  // `params` (num_params values laid out as model.params()). If `grad` is not null, adds
  // scale · ∂(that sum)/∂θ into it (num_params values). history > 0 truncates BPTT: no
  // gradient flows from a step t with t % history == 0 into t − 1.
  double Run(const LstmModel& model, const T* params, const AgentSequence& sequence, int horizon,
             int history, int stride, double scale, T* grad);
  // The same with the model's own (double) parameters; T = double only.
  double Run(const LstmModel& model, const AgentSequence& sequence, int horizon, int history,
             int stride, double scale, T* grad);

 private:
  struct Layer {
    Matrix gates;  // (4H, cols) activated i, f, g, o
    Matrix c;      // (H, cols)
    Matrix tc;     // (H, cols) tanh c
    Matrix h;      // (H, cols)
  };
  // The teacher-forced prefix t = 0 … Tp − 1.
  struct Prefix {
    Matrix x;                   // (F, Tp) normalised inputs
    std::vector<Layer> layers;  // [layer]
  };
  // The roll-outs of one block of M windows, advanced together.
  struct RollOut {
    std::vector<Matrix> x;                     // [k] (F, M) normalised inputs
    std::vector<Layer> layers;                 // [k · layers + l], k = 0 (prefix state) … H − 2
    std::vector<std::vector<int8_t>> present;  // [k] (K, M) neighbour slot in use
    std::vector<Matrix2X> y, d;  // [k] (2, M): Ŷ_k (k = 1..H), d̂_k (k = 0..H−1)
  };
  // What the roll-outs' backward passes hand to the prefix at their roots t.
  struct PrefixGradient {
    std::vector<Matrix> dh, dc;  // [layer] (H, Tp)
    Matrix dy;                   // (2, Tp) on the prefix output ỹ_t
  };
  // Scratch of the roll-outs' backward pass, kept to avoid reallocation.
  struct BackwardScratch {
    Matrix2X gY, gYk, gD, gD_next, gout;  // (2, M)
    std::vector<Matrix> carry_h, carry_c;  // [layer] (H, M)
    Matrix dh, dc, din;
  };

  void ForwardPrefix(const LstmModel& m, const T* p, const AgentSequence& s, int steps,
                     Prefix& out);
  // The windows at prediction times `times` (count M) from the prefix state there.
  void RollOutBlock(const LstmModel& m, const T* p, const AgentSequence& s, const int* times,
                    int count, int horizon, const Prefix& prefix, RollOut& out);
  // Σ_w (1/H) Σ_k ‖Ŷ_k − p_{t+k}‖² of one block [m²].
  static double BlockLoss(const AgentSequence& s, const int* times, int count, int horizon,
                          const RollOut& rollout);
  // Adds scale · ∂(BlockLoss)/∂θ of the roll-outs into grad and their gradient at the roots
  // into `into`.
  void BackwardRollOut(const LstmModel& m, const T* p, const AgentSequence& s, const int* times,
                       int count, int horizon, double scale, const RollOut& rollout,
                       PrefixGradient& into, T* grad);
  // Adds the prefix's share, given what the roll-outs handed it, into grad.
  void BackwardPrefix(const LstmModel& m, const T* p, int steps, int history,
                      const Prefix& prefix, const PrefixGradient& from_rollouts, T* grad);

  Prefix prefix_;
  RollOut rollout_;
  PrefixGradient root_;
  BackwardScratch back_;
  Matrix htop_, dz_, dh_ext_, tmp_;  // scratch
  Matrix2X out0_;                    // (2, M) scratch
};

using LstmSequenceGraph = LstmSequenceGraphT<double>;
using LstmSequenceGraphF = LstmSequenceGraphT<float>;

}  // namespace endocp
