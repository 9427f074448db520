// LSTM training: overfitting, checkpoints, thread-count determinism, precision, beating
// constant velocity, bad settings.
#include <sys/stat.h>
#include <unistd.h>

#include <cerrno>
#include <cmath>
#include <limits>
#include <cstdint>
#include <cstring>
#include <fstream>
#include <string>
#include <vector>

#include <gmock/gmock.h>
#include <gtest/gtest.h>
#include <hdf5.h>

#include "common/atomic_file.h"
#include "predictors/evaluate.h"
#include "predictors/lstm_model.h"
#include "predictors/lstm_predictor.h"
#include "predictors/lstm_sequence_graph.h"
#include "predictors/lstm_trainer.h"
#include "predictors/predictor.h"
#include "predictors/trajectory_source.h"
#include "tests/predictors/lstm_test_data.h"

namespace endocp {
namespace {

using namespace lstm_test;

LstmTrainHooks Hooks(std::function<void(const LstmTrainCheckpoint&)> on_checkpoint) {
  LstmTrainHooks h;
  h.on_checkpoint = std::move(on_checkpoint);
  return h;
}

LstmTrainHooks ResumeFrom(const LstmTrainCheckpoint& state) {
  LstmTrainHooks h;
  h.resume_from = &state;
  return h;
}

// ---------------------------------------------------------------------------------------
// Training

TEST(LstmTraining, OverfitsATinyDataset) {
  std::vector<Trajectory> eps{MakeEpisode(2, 36, 1)};
  InMemoryTrajectorySource source(eps, kDt);
  LstmTrainSettings s;
  s.model.num_layers = 1;
  s.model.hidden = 16;
  s.horizon = 8;
  s.batch_size = 2;
  s.learning_rate = 1e-2;
  s.learning_rate_decay = 1.0;  // constant step for the long overfitting run
  s.validation_fraction = 0.0;
  s.threads = 1;
  LstmTrainer trainer(source, s);
  // Reference: the untrained loss and kinematic constant velocity on the same windows.
  const double first = trainer.TrainEpoch();
  double loss = first;
  for (int e = 0; e < 400; ++e) loss = trainer.TrainEpoch();
  KinematicVelocityPredictor cv(kDt);
  const double cv_loss = (PredictorLoss(cv, eps[0], 0, 8) + PredictorLoss(cv, eps[0], 1, 8)) /
                         (2.0 * NumWindows(36, 8, 1));
  EXPECT_LT(loss, 1e-3 * first) << "first " << first << " last " << loss;
  EXPECT_LT(loss, 1e-3 * cv_loss) << "cv " << cv_loss << " last " << loss;
  EXPECT_LT(loss, 1e-5);  // [m²]: a few mm over the horizon
}

LstmTrainSettings SmallSettings(int threads) {
  LstmTrainSettings s;
  s.model.num_layers = 2;
  s.model.hidden = 8;
  s.horizon = 6;
  s.epochs = 2;
  s.batch_size = 5;
  s.gradient_chunks = 3;
  s.validation_fraction = 0.25;
  s.seed = 42;
  s.threads = threads;
  return s;
}

TEST(LstmTraining, ACheckpointedRunContinuesBitIdentically) {
  std::vector<Trajectory> eps;
  for (int e = 0; e < 8; ++e) eps.push_back(MakeEpisode(2, 25 + 3 * e, 100 + e));
  InMemoryTrajectorySource source(eps, kDt);
  LstmTrainSettings s = SmallSettings(2);
  s.epochs = 5;
  s.patience = 100;
  std::vector<LstmTrainCheckpoint> saved;
  const LstmTrainResult whole =
      TrainLstm(source, s, Hooks([&](const LstmTrainCheckpoint& c) { saved.push_back(c); }));
  ASSERT_EQ(saved.size(), 5u);
  for (int stop : {1, 3}) {
    // As if killed after epoch `stop`: a fresh process resumes from that checkpoint.
    const LstmTrainResult rest = TrainLstm(source, s, ResumeFrom(saved[stop - 1]));
    ASSERT_EQ(rest.model->num_params(), whole.model->num_params());
    EXPECT_EQ(0, std::memcmp(rest.model->params().data(), whole.model->params().data(),
                             sizeof(double) * whole.model->num_params()))
        << "resumed after epoch " << stop;
    EXPECT_EQ(rest.best_epoch, whole.best_epoch);
    EXPECT_EQ(rest.best_validation_loss, whole.best_validation_loss);
    ASSERT_EQ(rest.epochs.size(), whole.epochs.size());
    for (size_t i = 0; i < whole.epochs.size(); ++i)
      EXPECT_EQ(rest.epochs[i].train_loss, whole.epochs[i].train_loss);
  }
  // A checkpoint of another architecture is refused.
  LstmTrainSettings other = s;
  other.model.hidden = 4;
  EXPECT_THROW(TrainLstm(source, other, ResumeFrom(saved[0])), std::invalid_argument);
}

TEST(LstmTraining, SameSeedGivesBitIdenticalWeightsAtOneAndTwoThreads) {
  std::vector<Trajectory> eps;
  for (int e = 0; e < 8; ++e) eps.push_back(MakeEpisode(2, 25 + 3 * e, 100 + e));
  InMemoryTrajectorySource source(eps, kDt);
  const LstmTrainResult one = TrainLstm(source, SmallSettings(1));
  const LstmTrainResult two = TrainLstm(source, SmallSettings(2));
  const LstmTrainResult two_again = TrainLstm(source, SmallSettings(2));
  ASSERT_EQ(one.model->num_params(), two.model->num_params());
  EXPECT_EQ(0, std::memcmp(one.model->params().data(), two.model->params().data(),
                           sizeof(double) * one.model->num_params()));
  EXPECT_EQ(0, std::memcmp(two.model->params().data(), two_again.model->params().data(),
                           sizeof(double) * two.model->num_params()));
  ASSERT_EQ(one.epochs.size(), two.epochs.size());
  for (size_t i = 0; i < one.epochs.size(); ++i) {
    EXPECT_EQ(one.epochs[i].train_loss, two.epochs[i].train_loss);
    EXPECT_EQ(one.epochs[i].validation_loss, two.epochs[i].validation_loss);
  }
  // Another seed is another model (the seed is really used).
  LstmTrainSettings other = SmallSettings(2);
  other.seed = 43;
  EXPECT_NE(TrainLstm(source, other).model->params(), one.model->params());
  EXPECT_EQ(one.validation_episodes, two.validation_episodes);
  EXPECT_EQ(one.validation_episodes.size(), 2u);
}

// single_precision chooses the arithmetic: both train, to nearly the same weights, and the
// flag really changes the computation.
TEST(LstmTraining, SingleAndDoublePrecisionTrainToNearlyTheSameWeights) {
  std::vector<Trajectory> eps;
  for (int e = 0; e < 8; ++e) eps.push_back(MakeEpisode(2, 25 + 3 * e, 200 + e));
  InMemoryTrajectorySource source(eps, kDt);
  LstmTrainSettings s = SmallSettings(1);
  const LstmTrainResult single = TrainLstm(source, s);
  s.single_precision = false;
  const LstmTrainResult twice = TrainLstm(source, s);
  const Eigen::VectorXd& a = single.model->params();
  const Eigen::VectorXd& b = twice.model->params();
  EXPECT_NE(a, b);
  EXPECT_LT((a - b).cwiseAbs().maxCoeff(), 1e-4);
  ASSERT_EQ(single.epochs.size(), twice.epochs.size());
  for (size_t i = 0; i < single.epochs.size(); ++i)
    EXPECT_NEAR(single.epochs[i].train_loss, twice.epochs[i].train_loss, 1e-4 * twice.epochs[i].train_loss);
}

TEST(LstmTraining, LearnsToBeatConstantVelocityOnHeldOutEpisodes) {
  std::vector<Trajectory> train, test;
  for (int e = 0; e < 24; ++e) train.push_back(MakeEpisode(2, 50, 1000 + e));
  for (int e = 0; e < 6; ++e) test.push_back(MakeEpisode(2, 50, 5000 + e));
  InMemoryTrajectorySource train_src(train, kDt), test_src(test, kDt);
  LstmTrainSettings s;
  s.model.num_layers = 1;
  s.model.hidden = 16;
  s.horizon = 10;
  s.epochs = 25;
  s.batch_size = 8;
  s.learning_rate = 5e-3;
  s.threads = 2;
  const LstmTrainResult r = TrainLstm(train_src, s);
  std::vector<int64_t> all{0, 1, 2, 3, 4, 5};
  PredictorSettings lstm;
  lstm.kind = PredictorKind::kLstm;
  lstm.lstm_model = r.model;
  const DisplacementErrors e_lstm =
      EvaluatePredictor([&] { return MakePredictor(lstm); }, test_src, all, 10, 2);
  const DisplacementErrors e_cv =
      EvaluatePredictor([] { return MakePredictor(PredictorSettings{}); }, test_src, all, 10, 2);
  EXPECT_EQ(e_lstm.windows, 6 * 2 * (50 - 10));
  EXPECT_LT(e_lstm.ade, 0.7 * e_cv.ade) << "cv " << e_cv.ade << " lstm " << e_lstm.ade;
  EXPECT_LT(e_lstm.fde, 0.7 * e_cv.fde) << "cv " << e_cv.fde << " lstm " << e_lstm.fde;
}

TEST(LstmTraining, RejectsBadSettingsAndEmptyData) {
  std::vector<Trajectory> eps{MakeEpisode(2, 8, 1)};
  InMemoryTrajectorySource source(eps, kDt);
  LstmTrainSettings s;
  s.horizon = 10;  // longer than the episode: no window
  EXPECT_THROW(LstmTrainer(source, s), std::invalid_argument);
  s.horizon = 3;
  s.model.hidden = kLstmMaxHidden + 1;
  EXPECT_THROW(LstmTrainer(source, s), std::invalid_argument);
  s.model.hidden = 8;
  s.batch_size = 0;
  EXPECT_THROW(LstmTrainer(source, s), std::invalid_argument);
}

}  // namespace
}  // namespace endocp
