// LSTM training graph: backprop against central finite differences, float against double,
// truncated against full BPTT.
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

// ---------------------------------------------------------------------------------------
// Backprop vs central differences

void GradientCheck(int agents, int layers, int hidden, int neighbours, int horizon, int stride) {
  auto model = RandomModel(layers, hidden, neighbours, 7 + agents + layers);
  const Trajectory tr = MakeEpisode(agents, 24, 3);
  AgentSequence seq;
  MakeAgentSequence(tr, 0, kDt, seq);
  LstmSequenceGraph graph;
  const int64_t np = model->num_params();
  Eigen::VectorXd grad = Eigen::VectorXd::Zero(np);
  const double scale = 0.7;
  graph.Run(*model, seq, horizon, 0, stride, scale, grad.data());

  Eigen::VectorXd fd(np);
  // Central differences: truncation O(h²) against rounding O(ε L / h); the smallest
  // blocks (|g| ~ 1e-5 next to a loss ~ 1) need h near 5e-5 to stay well under 1e-6.
  const double h = 5e-5;
  for (int64_t i = 0; i < np; ++i) {
    const double keep = model->params()[i];
    model->params()[i] = keep + h;
    const double lp = graph.Run(*model, seq, horizon, 0, stride, 1.0, nullptr);
    model->params()[i] = keep - h;
    const double lm = graph.Run(*model, seq, horizon, 0, stride, 1.0, nullptr);
    model->params()[i] = keep;
    fd[i] = scale * (lp - lm) / (2 * h);
  }
  struct BlockRange {
    std::string name;
    int64_t begin, end;
  };
  std::vector<BlockRange> blocks;
  for (int l = 0; l < layers; ++l) {
    blocks.push_back({"W" + std::to_string(l), model->w_offset(l), model->u_offset(l)});
    blocks.push_back({"U" + std::to_string(l), model->u_offset(l), model->b_offset(l)});
    blocks.push_back({"b" + std::to_string(l), model->b_offset(l), model->b_offset(l) + 4 * hidden});
  }
  blocks.push_back({"W_out", model->out_w_offset(), model->out_b_offset()});
  blocks.push_back({"b_out", model->out_b_offset(), np});
  for (const BlockRange& b : blocks) {
    const Eigen::VectorXd g = grad.segment(b.begin, b.end - b.begin);
    const Eigen::VectorXd f = fd.segment(b.begin, b.end - b.begin);
    ASSERT_GT(f.norm(), 1e-8) << b.name << ": the check needs a non-zero gradient";
    const double rel = (g - f).norm() / std::max(g.norm(), f.norm());
    EXPECT_LT(rel, 1e-6) << b.name << ": |g| = " << g.norm() << ", |fd| = " << f.norm();
  }
}

TEST(LstmGradient, MatchesFiniteDifferencesTwoLayersOneNeighbour) { GradientCheck(2, 2, 5, 1, 6, 1); }

TEST(LstmGradient, MatchesFiniteDifferencesThreeLayersSortedNeighbours) {
  GradientCheck(3, 3, 3, 2, 5, 2);
}

TEST(LstmGradient, MatchesFiniteDifferencesShortHorizons) {
  GradientCheck(2, 1, 4, 1, 2, 1);  // H = 2: only the prefix output is learned
  GradientCheck(2, 1, 4, 1, 3, 3);  // H = 3: one roll-out step
}

// The float graph (what training runs) against the double graph, itself checked against
// finite differences above: the same loss and gradient up to float rounding.
TEST(LstmGradient, FloatGraphAgreesWithTheDoubleGraph) {
  auto model = RandomModel(2, 8, 2, 31);
  const Trajectory tr = MakeEpisode(3, 40, 6);
  AgentSequence seq;
  MakeAgentSequence(tr, 1, kDt, seq);
  const int64_t np = model->num_params();
  Eigen::VectorXd grad_d = Eigen::VectorXd::Zero(np);
  Eigen::VectorXf grad_f = Eigen::VectorXf::Zero(np);
  const Eigen::VectorXf params_f = model->params().cast<float>();
  LstmSequenceGraph graph_d;
  LstmSequenceGraphF graph_f;
  const double loss_d = graph_d.Run(*model, seq, 10, 0, 1, 0.5, grad_d.data());
  const double loss_f = graph_f.Run(*model, params_f.data(), seq, 10, 0, 1, 0.5, grad_f.data());
  EXPECT_NEAR(loss_f, loss_d, 1e-5 * loss_d);
  const Eigen::VectorXd g = grad_f.cast<double>();
  EXPECT_LT((g - grad_d).norm(), 1e-4 * grad_d.norm()) << "|g| = " << grad_d.norm();
  EXPECT_GT(grad_d.norm(), 1e-3);
}

TEST(LstmGradient, TruncationLongerThanTheEpisodeIsFullBptt) {
  auto model = RandomModel(2, 4, 1, 11);
  const Trajectory tr = MakeEpisode(2, 30, 5);
  AgentSequence seq;
  MakeAgentSequence(tr, 1, kDt, seq);
  LstmSequenceGraph graph;
  Eigen::VectorXd full = Eigen::VectorXd::Zero(model->num_params()), trunc = full, short_t = full;
  graph.Run(*model, seq, 5, 0, 1, 1.0, full.data());
  graph.Run(*model, seq, 5, 1000, 1, 1.0, trunc.data());
  graph.Run(*model, seq, 5, 4, 1, 1.0, short_t.data());
  EXPECT_EQ(full, trunc);
  EXPECT_GT((full - short_t).norm(), 1e-9 * full.norm());  // truncation does cut something
}

}  // namespace
}  // namespace endocp
