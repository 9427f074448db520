// Training of the LSTM predictor: BPTT through the recursive roll-out (lstm_sequence_graph.h),
// Adam, mini-batches, gradient-norm clipping, a seeded train/validation split and early
// stopping. The batch gradient is computed data-parallel with TBB over a fixed partition of
// the batch, and the partial gradients are summed in partition order, so a seed gives
// bit-identical weights whatever the thread count. Algorithm and determinism scheme: docs/predictor.md.
//
// The data come through TrajectorySource, one episode at a time, so memory is bounded by
// one mini-batch; engine/training_data.h reads them from `endocp simulate` files.
#pragma once

#include <atomic>
#include <cstdint>
#include <functional>
#include <memory>
#include <string>
#include <vector>

#include <Eigen/Core>

#include "common/bounds.h"
#include "common/collective.h"
#include "predictors/lstm_features.h"
#include "predictors/lstm_model.h"
#include "predictors/predictor.h"
#include "predictors/trajectory_source.h"

namespace endocp {

struct LstmTrainSettings {
  LstmConfig model;                  // architecture; dt is replaced by the data's Δ
  int horizon = 10;                  // H in the roll-out loss and the evaluation [steps]
  int history = 0;                   // TBPTT segment length [steps]; 0 = whole episode
  int window_stride = 1;             // training prediction times every s steps [steps]
  int epochs = 40;                   // maximum passes over the training split
  int batch_size = 16;               // agent-episodes per mini-batch (at most the split's)
  double learning_rate = 3e-3;       // Adam step size α in the first epoch
  double learning_rate_decay = 0.93; // α is multiplied by this after every epoch
  double beta1 = 0.9;                // Adam first-moment decay β₁
  double beta2 = 0.999;              // Adam second-moment decay β₂
  double adam_epsilon = 1e-8;        // Adam denominator guard ε
  double clip_norm = 1.0;            // max global L2 norm of a batch gradient; 0 = off
  double validation_fraction = 0.1;  // share of episodes held out for early stopping
  int patience = 6;                  // epochs without validation improvement before stopping
  uint64_t seed = 1;                 // initialisation, split and shuffling
  int threads = 0;                   // TBB threads; 0 = all cores, at most MaxWorkerThreads() (results do not depend on it)
  int gradient_chunks = 8;           // fixed partition of each batch (the determinism unit)
  bool single_precision = true;      // network arithmetic in float (weights stay double); false = double

  // Ranges of the fields above that the command line sets (Validate checks them).
  static constexpr Bounds kHorizonBounds = Bounds::Closed(1, kMaxPredictionHorizon);
  static constexpr Bounds kHistoryBounds = Bounds::AtLeast(0);
  static constexpr Bounds kWindowStrideBounds = Bounds::Above(0);
  static constexpr Bounds kEpochsBounds = Bounds::AtLeast(0);
  static constexpr Bounds kBatchSizeBounds = Bounds::Above(0);
  static constexpr Bounds kLearningRateBounds = Bounds::Above(0);
  static constexpr Bounds kLearningRateDecayBounds = Bounds::OpenClosed(0, 1);
  static constexpr Bounds kClipNormBounds = Bounds::AtLeast(0);
  static constexpr Bounds kValidationFractionBounds = Bounds::ClosedOpen(0, 1);
  static constexpr Bounds kPatienceBounds = Bounds::Above(0);
  static constexpr Bounds kThreadsBounds = Bounds::AtLeast(0);
  // More chunks than batch_size are allowed: the trainer uses min(chunks, batch_size).
  static constexpr Bounds kGradientChunksBounds = Bounds::Above(0);

  void Validate() const;  // throws std::invalid_argument naming the field
};

// Training state: split, normalisation, model, Adam moments.
class LstmTrainer {
 public:
  // Splits the episodes (seeded), fits the normalisation on the training split and
  // initialises the weights. Throws std::invalid_argument for bad settings or no data.
  // With `processes` (several MPI ranks, each constructing its trainer on the same data and
  // settings), every batch gradient and validation loss is computed data-parallel over
  // them: each computes its block of the chunks, and all add every chunk in chunk order, so
  // the weights are bit-identical to one process's. Every call below is then collective.
  LstmTrainer(TrajectorySource& source, const LstmTrainSettings& settings,
              Collective* processes = nullptr);
  ~LstmTrainer();

  // One pass over the training split in a seeded order; returns the mean window loss
  // [m²]. `progress(done, total)` counts agent-episodes; stops early if *cancel.
  double TrainEpoch(const std::function<void(int64_t, int64_t)>& progress = {},
                    const std::atomic<bool>* cancel = nullptr);
  double ValidationLoss();  // mean window loss on the validation split [m²] (stride 1)
  // Whether *cancel is set on any of the processes (false for a null cancel everywhere).
  bool Cancelled(const std::atomic<bool>* cancel);

  const LstmModel& model() const { return *model_; }
  LstmModel& mutable_model() { return *model_; }
  const std::vector<int64_t>& train_episodes() const { return train_; }
  const std::vector<int64_t>& validation_episodes() const { return validation_; }
  int64_t train_windows() const { return train_windows_; }  // per epoch
  int epochs_done() const { return epoch_; }
  // The optimiser state between epochs (weights, Adam moments and step, epochs done), to
  // checkpoint a run and continue it bit-identically.
  struct OptimizerState {
    int epoch = 0;
    Eigen::VectorXd params, adam_m, adam_v;
    int64_t adam_step = 0;
  };
  OptimizerState SaveState() const;
  void RestoreState(const OptimizerState& state);  // throws std::invalid_argument on a size mismatch

 private:
  struct Impl;
  std::unique_ptr<Impl> impl_;
  std::shared_ptr<LstmModel> model_;
  std::vector<int64_t> train_, validation_;
  int64_t train_windows_ = 0;
  int epoch_ = 0;
};

struct LstmEpochReport {
  int epoch = 0;              // 1-based
  double train_loss = 0.0;    // mean window loss [m²]
  double validation_loss = 0.0;
  bool improved = false;      // new best validation loss (its weights are kept)
  double seconds = 0.0;       // wall time of the epoch
  double windows_per_second = 0.0;
};

struct LstmTrainResult {
  std::shared_ptr<LstmModel> model;  // weights of the best validation epoch
  std::vector<LstmEpochReport> epochs;
  int best_epoch = 0;
  double best_validation_loss = 0.0;
  bool cancelled = false;
  bool stopped_early = false;
  double seconds = 0.0;
  std::vector<int64_t> validation_episodes;
};

// Everything the training loop carries from one epoch to the next. Restoring it continues
// a run exactly as if it had never stopped (`endocp train --resume`).
struct LstmTrainCheckpoint {
  LstmTrainer::OptimizerState optimizer;
  Eigen::VectorXd best;             // weights of the best epoch so far
  double best_loss = 0.0;           // +inf before the first epoch
  int best_epoch = 0;
  int since_best = 0;               // epochs without improvement
  std::vector<LstmEpochReport> epochs;
};

// How a caller follows and steers a training run; every member may be left empty.
struct LstmTrainHooks {
  std::function<void(const LstmEpochReport&)> on_epoch;       // after each epoch
  std::function<void(int64_t, int64_t)> on_batch;             // as in TrainEpoch
  const std::atomic<bool>* cancel = nullptr;                  // set: stop after the batch
  const LstmTrainCheckpoint* resume_from = nullptr;           // continue from this state
  std::function<void(const LstmTrainCheckpoint&)> on_checkpoint;  // after each epoch
  Collective* processes = nullptr;                            // data-parallel over these
};

// The loop: epochs with early stopping on the validation loss (patience), keeping the
// best weights. With hooks.resume_from, training continues from that checkpoint (made with
// the same data and settings); on_checkpoint receives the state after every completed
// epoch. With hooks.processes, the training is data-parallel over them (LstmTrainer),
// every process gets the same result, and each must call TrainLstm alike.
LstmTrainResult TrainLstm(TrajectorySource& source, const LstmTrainSettings& settings,
                          const LstmTrainHooks& hooks = {});

}  // namespace endocp
