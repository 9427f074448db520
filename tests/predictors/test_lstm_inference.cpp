// LSTM inference: agreement with the training graph, the batched cell step and its two
// gate kernels, saturation, analytic roll-outs, reset and non-finite input.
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
// Training graph vs the inference path, and analytic roll-outs

TEST(LstmInference, AgreesWithTheTrainingGraphOnEveryWindow) {
  // 6 agents: the predictor's gate product takes its columns (agents) 4 at a time.
  for (int agents : {2, 3, 6}) {
    auto model = RandomModel(2, 6, agents - 1, 21 + agents, 0.4);
    const Trajectory tr = MakeEpisode(agents, 40, 9);
    LstmPredictor predictor(model);
    LstmSequenceGraph graph;
    AgentSequence seq;
    for (int a = 0; a < agents; ++a) {
      MakeAgentSequence(tr, a, kDt, seq);
      const double train = graph.Run(*model, seq, 10, 0, 1, 1.0, nullptr);
      const double infer = PredictorLoss(predictor, tr, a, 10);
      // The predictor's network runs in float (docs/predictor.md, "Precision"): the two
      // agree to float rounding, far below what a wrong feature or state would change.
      EXPECT_NEAR(train, infer, 1e-4 * infer) << "agents " << agents << " agent " << a;
    }
  }
}

// One batched cell step of every layer against the LSTM equations in double, written
// out here from the model's W, U, b; hidden sizes that give one, several and a partly
// padded 32-row panel, and 1 to 8 columns (the kernel's 1-, 2-, 3- and 4-column blocks).
// With H a multiple of 8 (whole AVX packets per column), each column computed alone in
// the same buffers gives the same bits as in the batch: batching changes no agent's
// arithmetic. Otherwise the batch agrees to float rounding (the reference check).
TEST(LstmInference, BatchedCellStepMatchesTheEquationsAndEachColumnAlone) {
  for (int hidden : {5, 37, 64}) {
    auto model = RandomModel(2, hidden, 1, 70 + hidden, 0.4);
    const LstmInferenceWeights w(*model);
    const int rows = w.rows();
    EXPECT_EQ(rows % 32, 0);
    EXPECT_GE(rows, 4 * hidden);
    for (int l = 0; l < 2; ++l) {
      const int depth = w.depth(l), in = model->layer_input(l);
      for (int cols = 1; cols <= kMaxPredictedAgents; ++cols) {
        std::vector<float> x(static_cast<size_t>(depth) * cols), c0(hidden * cols);
        for (size_t i = 0; i < x.size(); ++i) x[i] = static_cast<float>(std::sin(0.7 * i + l + cols));
        for (size_t i = 0; i < c0.size(); ++i) c0[i] = static_cast<float>(std::cos(1.3 * i));
        std::vector<float> z(static_cast<size_t>(rows) * cols), c = c0, h(hidden * cols);
        LstmCellStepBatch(w, hidden, l, x.data(), cols, z.data(), c.data(), h.data());
        for (int col = 0; col < cols; ++col) {
          // The reference: z = W x + U h_prev + b; c' = σ(z_f) c + σ(z_i) tanh(z_g);
          // h' = σ(z_o) tanh(c').
          const float* xc = x.data() + static_cast<size_t>(col) * depth;
          for (int j = 0; j < hidden; ++j) {
            double g[4];
            for (int q = 0; q < 4; ++q) {
              const int r = q * hidden + j;
              double sum = model->b(l)[r];
              for (int k = 0; k < in; ++k) sum += model->W(l)(r, k) * xc[k];
              for (int k = 0; k < hidden; ++k) sum += model->U(l)(r, k) * xc[in + k];
              g[q] = sum;
            }
            auto sigmoid = [](double a) { return 1.0 / (1.0 + std::exp(-a)); };
            const double cn = sigmoid(g[1]) * c0[col * hidden + j] + sigmoid(g[0]) * std::tanh(g[2]);
            const double hn = sigmoid(g[3]) * std::tanh(cn);
            EXPECT_NEAR(c[col * hidden + j], cn, 2e-5 * (1 + std::abs(cn)))
                << "hidden " << hidden << " layer " << l << " cols " << cols << " col " << col;
            EXPECT_NEAR(h[col * hidden + j], hn, 2e-5)
                << "hidden " << hidden << " layer " << l << " cols " << cols << " col " << col;
          }
          // The same column alone gives the same bits: the gates do the same operations on
          // every element, whatever its place among the lanes.
          const std::vector<float> h_batch = h, c_batch = c;
          std::copy(c0.begin(), c0.end(), c.begin());
          LstmCellStepBatch(w, hidden, l, xc, 1, z.data() + static_cast<size_t>(col) * rows,
                            c.data() + col * hidden, h.data() + col * hidden);
          EXPECT_EQ(0, std::memcmp(h.data() + col * hidden, h_batch.data() + col * hidden,
                                   sizeof(float) * hidden))
              << "hidden " << hidden << " layer " << l << " cols " << cols << " col " << col;
          EXPECT_EQ(0, std::memcmp(c.data() + col * hidden, c_batch.data() + col * hidden,
                                   sizeof(float) * hidden));
          h = h_batch;
          c = c_batch;
        }
      }
    }
  }
}

// The two kernels give the same bits, gate product and gates (the results must not depend
// on whether the machine has AVX-512); the product equals the one summed in double to
// float accuracy.
// Skips the comparison where the CPU or the build has only the 8-lane kernel.
TEST(LstmInference, GateKernelsGiveTheSameBits) {
  ASSERT_TRUE(LstmGateKernelAvailable(LstmGateKernel::kVector8));
  const bool wide = LstmGateKernelAvailable(LstmGateKernel::kAvx512);
  EXPECT_EQ(LstmDefaultGateKernel(), wide ? LstmGateKernel::kAvx512 : LstmGateKernel::kVector8);
  // Hidden sizes whose padded row counts (32, 64, 160, 256, 512) take every panel block.
  for (int hidden : {5, 16, 37, 64, 128}) {
    auto model = RandomModel(2, hidden, 1, 90 + hidden, 0.4);
    const LstmInferenceWeights w(*model);
    const int rows = w.rows();
    for (int l = 0; l < 2; ++l) {
      const int depth = w.depth(l), in = model->layer_input(l);
      for (int cols = 1; cols <= kMaxPredictedAgents; ++cols) {
        std::vector<float> x(static_cast<size_t>(depth) * cols);
        for (size_t i = 0; i < x.size(); ++i) x[i] = static_cast<float>(std::sin(0.37 * i + l));
        std::vector<float> z8(static_cast<size_t>(rows) * cols), z16(z8.size());
        LstmGateProduct(LstmGateKernel::kVector8, w, l, x.data(), cols, z8.data());
        for (int col = 0; col < cols; ++col) {
          const float* xc = x.data() + static_cast<size_t>(col) * depth;
          for (int r = 0; r < 4 * hidden; ++r) {
            double sum = model->b(l)[r];
            for (int k = 0; k < in; ++k) sum += model->W(l)(r, k) * xc[k];
            for (int k = 0; k < hidden; ++k) sum += model->U(l)(r, k) * xc[in + k];
            ASSERT_NEAR(z8[static_cast<size_t>(col) * rows + r], sum, 1e-4 * (1 + std::abs(sum)))
                << "hidden " << hidden << " layer " << l << " cols " << cols << " row " << r;
          }
        }
        if (!wide) continue;
        LstmGateProduct(LstmGateKernel::kAvx512, w, l, x.data(), cols, z16.data());
        for (int col = 0; col < cols; ++col) {
          // The padding rows beyond 4H are scratch; the 4H gate rows must match bit for bit.
          EXPECT_EQ(0, std::memcmp(z8.data() + static_cast<size_t>(col) * rows,
                                   z16.data() + static_cast<size_t>(col) * rows,
                                   sizeof(float) * 4 * hidden))
              << "hidden " << hidden << " layer " << l << " cols " << cols << " col " << col;
        }
        // The whole cell step, gates included (16, 8 and 1 lanes in the AVX-512 kernel).
        std::vector<float> c8(static_cast<size_t>(hidden) * cols), h8(c8.size());
        for (size_t i = 0; i < c8.size(); ++i) c8[i] = static_cast<float>(std::cos(0.9 * i + l));
        std::vector<float> c16 = c8, h16(c8.size());
        LstmCellStepBatch(LstmGateKernel::kVector8, w, hidden, l, x.data(), cols, z8.data(),
                          c8.data(), h8.data());
        LstmCellStepBatch(LstmGateKernel::kAvx512, w, hidden, l, x.data(), cols, z16.data(),
                          c16.data(), h16.data());
        EXPECT_EQ(0, std::memcmp(c8.data(), c16.data(), sizeof(float) * c8.size()))
            << "hidden " << hidden << " layer " << l << " cols " << cols;
        EXPECT_EQ(0, std::memcmp(h8.data(), h16.data(), sizeof(float) * h8.size()))
            << "hidden " << hidden << " layer " << l << " cols " << cols;
      }
    }
  }
  if (!wide) GTEST_SKIP() << "no AVX-512F here: only the 8-lane kernel was checked";
}

// The gates saturate without overflow for huge pre-activations and keep a NaN a NaN (the
// predictor reports a non-finite prediction as a failure), in every lane of either kernel.
TEST(LstmInference, GatesSaturateAndPropagateNaN) {
  const int hidden = 37;  // 16 + 16 + 5 lanes in the AVX-512 kernel, 4 × 8 + 5 in the other
  auto m = RandomModel(1, hidden, 1, 5, 0.0);  // zero weights: z = b, set below
  const double big = 1e30;
  const int64_t b = m->b_offset(0);
  for (int r = 0; r < 4 * hidden; ++r) m->params()[b + r] = (r % hidden) % 2 == 0 ? big : -big;
  m->params()[b + 2 * hidden + 3] = std::numeric_limits<double>::quiet_NaN();  // g of unit 3
  const LstmInferenceWeights w(*m);
  for (LstmGateKernel kernel : {LstmGateKernel::kVector8, LstmGateKernel::kAvx512}) {
    std::vector<float> x(static_cast<size_t>(w.depth(0)), 0.0f), z(w.rows());
    std::vector<float> c(hidden, 0.5f), h(hidden);
    LstmCellStepBatch(kernel, w, hidden, 0, x.data(), 1, z.data(), c.data(), h.data());
    for (int j = 0; j < hidden; ++j) {
      if (j == 3) {
        EXPECT_TRUE(std::isnan(c[j]) && std::isnan(h[j])) << "unit 3";
        continue;
      }
      // Even units: i = f = o = 1, g = 1, so c = 0.5 + 1; odd: all gates 0, so c = 0.
      const float want_c = j % 2 == 0 ? 1.5f : 0.0f;
      EXPECT_NEAR(c[j], want_c, 1e-6f) << "unit " << j;
      EXPECT_NEAR(h[j], j % 2 == 0 ? std::tanh(1.5f) : 0.0f, 1e-6f) << "unit " << j;
    }
  }
}

TEST(LstmInference, ZeroNetworkIsKinematicConstantVelocity) {
  LstmConfig c;
  c.hidden = 8;
  auto model = std::make_shared<const LstmModel>(c);  // all weights 0, output mean 0
  const Trajectory tr = MakeEpisode(2, 30, 4);
  LstmPredictor lstm(model);
  KinematicVelocityPredictor cv(kDt);
  lstm.Reset(2, 10);
  cv.Reset(2, 10);
  JointState joint(2, 4);
  PredictedTrack a, b;
  for (int t = 0; t < 20; ++t) {
    for (int i = 0; i < 2; ++i)
      for (int k = 0; k < 4; ++k) joint(i, k) = tr.state[(t * 2 + i) * 4 + k];
    lstm.Observe(joint);
    cv.Observe(joint);
    for (int i = 0; i < 2; ++i) {
      ASSERT_TRUE(lstm.Predict(i, a));
      ASSERT_TRUE(cv.Predict(i, b));
      EXPECT_LT((a.leftCols(10) - b.leftCols(10)).cwiseAbs().maxCoeff(), 1e-12);
    }
  }
}

TEST(LstmInference, ConstantOutputIsConstantAccelerationInTheAgentFrame) {
  // W_out = 0, b_out = 0, output mean (α, β): d̂_{k+1} = d̂_k + (α, β) in the frame of the
  // initial heading θ0, so Ŷ_k = p + k d + (k − 1) k / 2 · R(θ0)(α, β).
  LstmConfig c;
  c.hidden = 4;
  auto model = std::make_shared<LstmModel>(c);
  const double alpha = 0.02, beta = -0.01;
  model->normalization.output_mean << alpha, beta;
  LstmPredictor p(model);
  p.Reset(2, 8);
  JointState joint(2, 4);
  const double th0 = 0.7;
  joint << 1.0, 2.0, th0, 0.0, -3.0, 1.0, -2.0, 1.0;
  p.Observe(joint);
  joint << 1.5, 2.2, 0.9, 1.5, -3.1, 0.9, -2.0, 1.0;  // moved, turned, faster
  p.Observe(joint);
  PredictedTrack out;
  ASSERT_TRUE(p.Predict(0, out));
  const double dx = kDt * 1.5 * std::cos(0.9), dy = kDt * 1.5 * std::sin(0.9);
  const double ax = std::cos(th0) * alpha - std::sin(th0) * beta;
  const double ay = std::sin(th0) * alpha + std::cos(th0) * beta;
  for (int k = 1; k <= 8; ++k) {
    const double tri = 0.5 * (k - 1) * k;
    EXPECT_NEAR(out(0, k - 1), 1.5 + k * dx + tri * ax, 1e-12) << k;
    EXPECT_NEAR(out(1, k - 1), 2.2 + k * dy + tri * ay, 1e-12) << k;
  }
}

TEST(LstmInference, ResetForgetsAndNonFiniteInputIsReported) {
  auto model = RandomModel(1, 4, 1, 3, 0.3);
  LstmPredictor p(model);
  const Trajectory tr = MakeEpisode(2, 20, 8);
  JointState joint(2, 4);
  auto observe = [&](int t) {
    for (int i = 0; i < 2; ++i)
      for (int k = 0; k < 4; ++k) joint(i, k) = tr.state[(t * 2 + i) * 4 + k];
    p.Observe(joint);
  };
  PredictedTrack first, again;
  p.Reset(2, 10);
  observe(0);
  ASSERT_TRUE(p.Predict(1, first));
  for (int t = 1; t < 10; ++t) observe(t);
  p.Reset(2, 10);
  observe(0);
  ASSERT_TRUE(p.Predict(1, again));
  EXPECT_EQ(first.leftCols(10), again.leftCols(10));
  joint(0, 0) = std::nan("");
  p.Observe(joint);
  EXPECT_FALSE(p.Predict(0, first));
  EXPECT_THROW(p.Reset(0, 10), std::invalid_argument);
  EXPECT_THROW(p.Reset(2, kMaxPredictionHorizon + 1), std::invalid_argument);
}

}  // namespace
}  // namespace endocp
