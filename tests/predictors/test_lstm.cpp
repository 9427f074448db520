// LSTM predictor: backprop against finite differences, training against the inference
// path, analytic roll-outs, overfitting, thread-count determinism, model files.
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

namespace endocp {
namespace {

using ::testing::HasSubstr;

constexpr double kDt = 0.1;

// Deterministic toy generator: agents start on a circle, head for the opposite side with
// a speed profile and steer away from each other — smooth, interactive, bicycle kinematics.
Trajectory MakeEpisode(int agents, int rows, uint64_t seed) {
  uint64_t s = seed * 0x9E3779B97F4A7C15ULL + 1;
  auto uniform = [&] {
    s = s * 6364136223846793005ULL + 1442695040888963407ULL;
    return static_cast<double>(s >> 11) * 0x1.0p-53;
  };
  Trajectory tr;
  tr.num_agents = agents;
  tr.num_rows = rows;
  tr.state.resize(static_cast<size_t>(rows) * agents * 4);
  std::vector<double> x(agents), y(agents), th(agents), v(agents), gx(agents), gy(agents);
  const double a0 = 2 * M_PI * uniform();
  for (int i = 0; i < agents; ++i) {
    const double a = a0 + 2 * M_PI * i / agents + 0.3 * (uniform() - 0.5);
    x[i] = 5 * std::cos(a);
    y[i] = 5 * std::sin(a);
    const double b = a + M_PI + 0.4 * (uniform() - 0.5);
    gx[i] = 5 * std::cos(b);
    gy[i] = 5 * std::sin(b);
    th[i] = std::atan2(gy[i] - y[i], gx[i] - x[i]);
    v[i] = 0.0;
  }
  const double gain = 1.0 + uniform();
  for (int r = 0; r < rows; ++r) {
    for (int i = 0; i < agents; ++i) {
      double* q = tr.state.data() + (static_cast<size_t>(r) * agents + i) * 4;
      q[0] = x[i];
      q[1] = y[i];
      q[2] = th[i];
      q[3] = v[i];
    }
    for (int i = 0; i < agents; ++i) {
      double want = std::atan2(gy[i] - y[i], gx[i] - x[i]);
      for (int j = 0; j < agents; ++j) {
        if (j == i) continue;
        const double dx = x[j] - x[i], dy = y[j] - y[i], d = std::hypot(dx, dy);
        const double side = std::cos(th[i]) * dy - std::sin(th[i]) * dx;
        if (d < 4.0) want -= 0.5 * (4.0 - d) / 4.0 * (side >= 0 ? 1 : -1);
      }
      const double err = std::remainder(want - th[i], 2 * M_PI);
      const double steer = std::clamp(gain * err, -0.6, 0.6);
      const double dist = std::hypot(gx[i] - x[i], gy[i] - y[i]);
      const double accel = std::clamp(2.0 * (std::min(2.0, 0.8 * dist) - v[i]), -3.0, 2.0);
      const double nx = x[i] + kDt * v[i] * std::cos(th[i]);
      const double ny = y[i] + kDt * v[i] * std::sin(th[i]);
      th[i] += kDt * v[i] * std::tan(steer);
      v[i] += kDt * accel;
      x[i] = nx;
      y[i] = ny;
    }
  }
  return tr;
}

// A model with random weights and non-trivial normalisation.
std::shared_ptr<LstmModel> RandomModel(int layers, int hidden, int neighbours, uint64_t seed,
                                       double scale = 0.5) {
  LstmConfig c;
  c.num_layers = layers;
  c.hidden = hidden;
  c.neighbours = neighbours;
  c.dt = kDt;
  auto m = std::make_shared<LstmModel>(c);
  uint64_t s = seed;
  auto uniform = [&] {
    s = s * 6364136223846793005ULL + 1442695040888963407ULL;
    return static_cast<double>(s >> 11) * 0x1.0p-53 * 2 - 1;
  };
  for (Eigen::Index i = 0; i < m->params().size(); ++i) m->params()[i] = scale * uniform();
  for (int i = 0; i < c.num_features(); ++i) {
    m->normalization.input_mean[i] = 0.2 * uniform();
    m->normalization.input_std[i] = 1.0 + 0.5 * uniform();
  }
  m->normalization.output_mean << 0.01, -0.005;
  m->normalization.output_std << 0.03, 0.02;
  return m;
}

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

// ---------------------------------------------------------------------------------------
// Training graph vs the inference path, and analytic roll-outs

// Σ over windows of (1/H) Σ_k ‖Ŷ − p‖², computed by driving a predictor like the engine.
double PredictorLoss(TrajectoryPredictor& p, const Trajectory& tr, int agent, int horizon) {
  const int n = tr.num_agents;
  JointState joint(n, 4);
  PredictedTrack out;
  p.Reset(n, horizon);
  double loss = 0.0;
  for (int t = 0; t + horizon <= tr.num_rows - 1; ++t) {
    for (int a = 0; a < n; ++a)
      for (int c = 0; c < 4; ++c) joint(a, c) = tr.state[(static_cast<size_t>(t) * n + a) * 4 + c];
    p.Observe(joint);
    EXPECT_TRUE(p.Predict(agent, out));
    double w = 0.0;
    for (int k = 1; k <= horizon; ++k) {
      const double* q = tr.state.data() + (static_cast<size_t>(t + k) * n + agent) * 4;
      w += std::pow(out(0, k - 1) - q[0], 2) + std::pow(out(1, k - 1) - q[1], 2);
    }
    loss += w / horizon;
  }
  return loss;
}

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
      TrainLstm(source, s, {}, {}, nullptr, nullptr,
                [&](const LstmTrainCheckpoint& c) { saved.push_back(c); });
  ASSERT_EQ(saved.size(), 5u);
  for (int stop : {1, 3}) {
    // As if killed after epoch `stop`: a fresh process resumes from that checkpoint.
    const LstmTrainResult rest = TrainLstm(source, s, {}, {}, nullptr, &saved[stop - 1]);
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
  EXPECT_THROW(TrainLstm(source, other, {}, {}, nullptr, &saved[0]), std::invalid_argument);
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

// ---------------------------------------------------------------------------------------
// Model files

std::string TempPath(const std::string& name) {
  return ::testing::TempDir() + "endocp_lstm_" + std::to_string(getpid()) + "_" + name;
}

// Drives both models like the engine over one episode; every prediction must be equal.
void ExpectSamePredictions(const std::shared_ptr<const LstmModel>& model,
                           const std::shared_ptr<const LstmModel>& loaded) {
  LstmPredictor a(model), b(loaded);
  const Trajectory tr = MakeEpisode(3, 25, 2);
  JointState joint(3, 4);
  a.Reset(3, 12);
  b.Reset(3, 12);
  PredictedTrack pa, pb;
  for (int t = 0; t < 25; ++t) {
    for (int i = 0; i < 3; ++i)
      for (int k = 0; k < 4; ++k) joint(i, k) = tr.state[(t * 3 + i) * 4 + k];
    a.Observe(joint);
    b.Observe(joint);
    for (int i = 0; i < 3; ++i) {
      ASSERT_TRUE(a.Predict(i, pa));
      ASSERT_TRUE(b.Predict(i, pb));
      EXPECT_EQ(pa.leftCols(12), pb.leftCols(12));
    }
  }
}

void ExpectBitIdentical(const Eigen::VectorXd& a, const Eigen::VectorXd& b, const char* what) {
  ASSERT_EQ(a.size(), b.size()) << what;
  EXPECT_EQ(0, std::memcmp(a.data(), b.data(), sizeof(double) * a.size())) << what;
}

// Parameters, normalisation, configuration and training text are bit for bit the same.
void ExpectSameModel(const LstmModel& a, const LstmModel& b) {
  ExpectBitIdentical(a.params(), b.params(), "params");
  ExpectBitIdentical(a.normalization.input_mean, b.normalization.input_mean, "input_mean");
  ExpectBitIdentical(a.normalization.input_std, b.normalization.input_std, "input_std");
  ExpectBitIdentical(a.normalization.output_mean, b.normalization.output_mean, "output_mean");
  ExpectBitIdentical(a.normalization.output_std, b.normalization.output_std, "output_std");
  EXPECT_EQ(a.config().num_layers, b.config().num_layers);
  EXPECT_EQ(a.config().hidden, b.config().hidden);
  EXPECT_EQ(a.config().neighbours, b.config().neighbours);
  EXPECT_EQ(0, std::memcmp(&a.config().dt, &b.config().dt, sizeof(double)));
  EXPECT_EQ(a.training_info, b.training_info);
}

TEST(LstmModelFile, RoundTripGivesIdenticalPredictions) {
  auto model = RandomModel(3, 7, 2, 5, 0.4);
  model->training_info = "[train]\nseed = 5\n";
  const std::string path = TempPath("roundtrip.h5");
  SaveLstmModel(*model, path);
  const auto loaded = LoadLstmModel(path);
  EXPECT_EQ(loaded->params(), model->params());
  EXPECT_EQ(loaded->normalization.input_mean, model->normalization.input_mean);
  EXPECT_EQ(loaded->normalization.input_std, model->normalization.input_std);
  EXPECT_EQ(loaded->normalization.output_mean, model->normalization.output_mean);
  EXPECT_EQ(loaded->normalization.output_std, model->normalization.output_std);
  EXPECT_EQ(loaded->config().dt, kDt);
  EXPECT_EQ(loaded->training_info, model->training_info);
  ExpectSamePredictions(model, loaded);
  // Group "/" is the model file itself.
  ExpectSameModel(*model, *LoadLstmModel(path, "/"));
  // No temporary file is left beside the model.
  const std::string temp = path + ".tmp-" + std::to_string(getpid());
  struct stat st {};
  EXPECT_NE(stat(temp.c_str(), &st), 0);
  std::remove(path.c_str());
}

// ---------------------------------------------------------------------------------------
// Models as groups of a larger file (as the run file of `endocp reproduce` holds them)

// Creates `path` with /predictors/a and /predictors/b and no timestamps anywhere, as
// lstm_model.h asks of a caller that wants reproducible bytes.
hid_t CreateRunFile(const std::string& path) {
  H5Eset_auto2(H5E_DEFAULT, nullptr, nullptr);
  const hid_t fcpl = H5Pcreate(H5P_FILE_CREATE);
  H5Pset_obj_track_times(fcpl, 0);
  const hid_t fapl = H5Pcreate(H5P_FILE_ACCESS);
  H5Pset_libver_bounds(fapl, H5F_LIBVER_V18, H5F_LIBVER_LATEST);
  const hid_t file = H5Fcreate(path.c_str(), H5F_ACC_TRUNC, fcpl, fapl);
  H5Pclose(fapl);
  H5Pclose(fcpl);
  EXPECT_GE(file, 0);
  const hid_t gcpl = H5Pcreate(H5P_GROUP_CREATE);
  H5Pset_obj_track_times(gcpl, 0);
  for (const char* g : {"/predictors", "/predictors/a", "/predictors/b"}) {
    const hid_t id = H5Gcreate2(file, g, H5P_DEFAULT, gcpl, H5P_DEFAULT);
    EXPECT_GE(id, 0) << g;
    H5Gclose(id);
  }
  H5Pclose(gcpl);
  return file;
}

void WriteToGroup(const LstmModel& model, hid_t file, const char* group, const std::string& label) {
  const hid_t g = H5Gopen2(file, group, H5P_DEFAULT);
  ASSERT_GE(g, 0) << group;
  WriteLstmModel(model, g, label);
  H5Gclose(g);
}

// Counts the objects below `location` that carry a timestamp.
int TimestampedObjects(hid_t location) {
  int count = 0;
  H5Ovisit2(
      location, H5_INDEX_NAME, H5_ITER_NATIVE,
      [](hid_t, const char*, const H5O_info_t* info, void* data) -> herr_t {
        if (info->ctime != 0 || info->mtime != 0 || info->atime != 0 || info->btime != 0)
          ++*static_cast<int*>(data);
        return 0;
      },
      &count, H5O_INFO_TIME);
  return count;
}

TEST(LstmModelGroup, TwoGroupsOfOneFileReadBackIdentically) {
  auto model = RandomModel(3, 7, 2, 5, 0.4);
  model->training_info = "[train]\nseed = 5\n";
  const std::string path = TempPath("two_groups.h5");
  {
    const hid_t file = CreateRunFile(path);
    WriteToGroup(*model, file, "/predictors/a", path + ":/predictors/a");
    WriteToGroup(*model, file, "/predictors/b", path + ":/predictors/b");
    // The file root holds no model and nothing the writer added has a timestamp.
    EXPECT_LE(H5Aexists(file, "format"), 0);
    EXPECT_EQ(TimestampedObjects(file), 0);
    ASSERT_GE(H5Fclose(file), 0);
  }
  for (const char* group : {"/predictors/a", "/predictors/b"}) {
    SCOPED_TRACE(group);
    const auto loaded = LoadLstmModel(path, group);
    ExpectSameModel(*model, *loaded);
    ExpectSamePredictions(model, loaded);
  }
  // ReadLstmModel on a group the caller opened, and a relative group name.
  {
    const hid_t file = H5Fopen(path.c_str(), H5F_ACC_RDONLY, H5P_DEFAULT);
    ASSERT_GE(file, 0);
    const hid_t g = H5Gopen2(file, "/predictors/b", H5P_DEFAULT);
    ASSERT_GE(g, 0);
    ExpectSameModel(*model, *ReadLstmModel(g, "run.h5:/predictors/b"));
    H5Gclose(g);
    H5Fclose(file);
  }
  ExpectSameModel(*model, *LoadLstmModel(path, "predictors/a"));
  // The group and the model file hold the same model, and a second run file is byte-identical.
  const std::string model_path = TempPath("two_groups_model.h5");
  SaveLstmModel(*model, model_path);
  ExpectSameModel(*LoadLstmModel(model_path), *LoadLstmModel(path, "/predictors/a"));
  const std::string again = TempPath("two_groups_again.h5");
  {
    const hid_t file = CreateRunFile(again);
    WriteToGroup(*model, file, "/predictors/a", again + ":/predictors/a");
    WriteToGroup(*model, file, "/predictors/b", again + ":/predictors/b");
    ASSERT_GE(H5Fclose(file), 0);
  }
  std::ifstream fa(path, std::ios::binary), fb(again, std::ios::binary);
  const std::string bytes_a((std::istreambuf_iterator<char>(fa)), std::istreambuf_iterator<char>());
  const std::string bytes_b((std::istreambuf_iterator<char>(fb)), std::istreambuf_iterator<char>());
  EXPECT_FALSE(bytes_a.empty());
  EXPECT_TRUE(bytes_a == bytes_b);
  std::remove(path.c_str());
  std::remove(model_path.c_str());
  std::remove(again.c_str());
}

class LstmBadModelGroup : public ::testing::Test {
 protected:
  void SetUp() override {
    path_ = TempPath(std::string(::testing::UnitTest::GetInstance()->current_test_info()->name()) + ".h5");
    file_ = CreateRunFile(path_);
    WriteToGroup(*RandomModel(2, 6, 1, 17, 0.3), file_, "/predictors/a", path_ + ":/predictors/a");
    WriteToGroup(*RandomModel(2, 6, 1, 17, 0.3), file_, "/predictors/b", path_ + ":/predictors/b");
  }
  void TearDown() override {
    if (file_ >= 0) H5Fclose(file_);
    std::remove(path_.c_str());
  }
  // Closes the file after the test's edits; the untouched group /predictors/a still loads.
  void Commit() {
    ASSERT_GE(H5Fclose(file_), 0);
    file_ = -1;
    EXPECT_NO_THROW(LoadLstmModel(path_, "/predictors/a"));
  }
  // Loading `group` must fail with std::runtime_error naming the label and `object`.
  void ExpectLoadError(const std::string& group, const std::string& object, const std::string& reason) {
    const std::string label = path_ + ":" + group;
    try {
      LoadLstmModel(path_, group);
      ADD_FAILURE() << "loading " << group << " succeeded";
    } catch (const std::runtime_error& e) {
      EXPECT_THAT(e.what(), HasSubstr(label + ": "));
      EXPECT_THAT(e.what(), HasSubstr(object));
      EXPECT_THAT(e.what(), HasSubstr(reason));
    }
  }
  std::string path_;
  hid_t file_ = -1;
};

TEST_F(LstmBadModelGroup, MissingGroup) {
  Commit();
  ExpectLoadError("/predictors/nope", "group '/predictors/nope'", "missing");
  ExpectLoadError("/elsewhere/a", "group '/elsewhere/a'", "missing");
  EXPECT_THROW(LoadLstmModel(path_, ""), std::invalid_argument);
}

TEST_F(LstmBadModelGroup, GroupWithoutAModel) {
  Commit();
  ExpectLoadError("/predictors", "attribute 'format'", "not an endocp LSTM model");
  // The file root of a run file is not a model file either.
  try {
    LoadLstmModel(path_, "/");
    ADD_FAILURE() << "loading / succeeded";
  } catch (const std::runtime_error& e) {
    EXPECT_THAT(e.what(), HasSubstr(path_ + ": attribute 'format'"));
  }
}

TEST_F(LstmBadModelGroup, MissingDataset) {
  ASSERT_GE(H5Ldelete(file_, "/predictors/b/lstm/layer_1/w_recurrent", H5P_DEFAULT), 0);
  Commit();
  ExpectLoadError("/predictors/b", "dataset '/lstm/layer_1/w_recurrent'", "missing");
}

TEST_F(LstmBadModelGroup, MissingDatasetGroup) {
  ASSERT_GE(H5Ldelete(file_, "/predictors/b/normalization", H5P_DEFAULT), 0);
  Commit();
  ExpectLoadError("/predictors/b", "dataset '/normalization/input_mean'", "missing");
}

TEST_F(LstmBadModelGroup, MissingAttribute) {
  ASSERT_GE(H5Adelete_by_name(file_, "/predictors/b", "hidden_size", H5P_DEFAULT), 0);
  Commit();
  ExpectLoadError("/predictors/b", "attribute 'hidden_size'", "missing");
}

TEST_F(LstmBadModelGroup, ReadWithACallerLabel) {
  ASSERT_GE(H5Ldelete(file_, "/predictors/b/output/bias", H5P_DEFAULT), 0);
  const hid_t g = H5Gopen2(file_, "/predictors/b", H5P_DEFAULT);
  ASSERT_GE(g, 0);
  try {
    ReadLstmModel(g, "run.h5:/predictors/b");
    ADD_FAILURE() << "reading succeeded";
  } catch (const std::runtime_error& e) {
    EXPECT_THAT(e.what(), HasSubstr("run.h5:/predictors/b: dataset '/output/bias': missing"));
  }
  H5Gclose(g);
  // Not a file or group.
  EXPECT_THROW(ReadLstmModel(-1, "run.h5:nothing"), std::runtime_error);
  Commit();
}

TEST_F(LstmBadModelGroup, WritingTwiceIntoOneGroupFails) {
  const hid_t g = H5Gopen2(file_, "/predictors/a", H5P_DEFAULT);
  ASSERT_GE(g, 0);
  try {
    WriteLstmModel(*RandomModel(1, 2, 1, 1), g, "run.h5:/predictors/a");
    ADD_FAILURE() << "writing over a model succeeded";
  } catch (const std::runtime_error& e) {
    EXPECT_THAT(e.what(), HasSubstr("run.h5:/predictors/a: attribute 'format'"));
  }
  auto bad = RandomModel(1, 2, 1, 1);
  bad->params()[3] = std::nan("");
  EXPECT_THROW(WriteLstmModel(*bad, g, "run.h5:/predictors/a"), std::invalid_argument);
  H5Gclose(g);
  Commit();
}

// Opens a saved model read-write for the corruption tests.
class ModelFileEditor {
 public:
  explicit ModelFileEditor(const std::string& path) {
    H5Eset_auto2(H5E_DEFAULT, nullptr, nullptr);
    file_ = H5Fopen(path.c_str(), H5F_ACC_RDWR, H5P_DEFAULT);
    EXPECT_GE(file_, 0);
  }
  ~ModelFileEditor() { H5Fclose(file_); }
  void SetIntAttribute(const char* name, int value) {
    const hid_t a = H5Aopen(file_, name, H5P_DEFAULT);
    ASSERT_GE(a, 0);
    ASSERT_GE(H5Awrite(a, H5T_NATIVE_INT, &value), 0);
    H5Aclose(a);
  }
  void Delete(const char* name) { ASSERT_GE(H5Ldelete(file_, name, H5P_DEFAULT), 0); }
  void Replace(const char* name, std::vector<hsize_t> dims) {
    Delete(name);
    const hid_t space = H5Screate_simple(static_cast<int>(dims.size()), dims.data(), nullptr);
    hsize_t n = 1;
    for (hsize_t d : dims) n *= d;
    std::vector<double> zeros(n, 0.5);
    const hid_t ds = H5Dcreate2(file_, name, H5T_IEEE_F64LE, space, H5P_DEFAULT, H5P_DEFAULT, H5P_DEFAULT);
    ASSERT_GE(ds, 0);
    H5Dwrite(ds, H5T_NATIVE_DOUBLE, H5S_ALL, H5S_ALL, H5P_DEFAULT, zeros.data());
    H5Dclose(ds);
    H5Sclose(space);
  }
  void PoisonFirst(const char* name) {
    const hid_t ds = H5Dopen2(file_, name, H5P_DEFAULT);
    ASSERT_GE(ds, 0);
    const hid_t space = H5Dget_space(ds);
    const hssize_t n = H5Sget_simple_extent_npoints(space);
    std::vector<double> v(n);
    H5Dread(ds, H5T_NATIVE_DOUBLE, H5S_ALL, H5S_ALL, H5P_DEFAULT, v.data());
    v[n / 2] = std::nan("");
    H5Dwrite(ds, H5T_NATIVE_DOUBLE, H5S_ALL, H5S_ALL, H5P_DEFAULT, v.data());
    H5Sclose(space);
    H5Dclose(ds);
  }

 private:
  hid_t file_ = -1;
};

class LstmBadModelFile : public ::testing::Test {
 protected:
  void SetUp() override {
    path_ = TempPath(std::string(::testing::UnitTest::GetInstance()->current_test_info()->name()) + ".h5");
    SaveLstmModel(*RandomModel(2, 6, 1, 17, 0.3), path_);
  }
  void TearDown() override { std::remove(path_.c_str()); }
  // Loading must fail with std::runtime_error naming the file and `object`.
  void ExpectLoadError(const std::string& object, const std::string& reason) {
    try {
      LoadLstmModel(path_);
      ADD_FAILURE() << "loading succeeded";
    } catch (const std::runtime_error& e) {
      EXPECT_THAT(e.what(), HasSubstr(path_));
      EXPECT_THAT(e.what(), HasSubstr(object));
      EXPECT_THAT(e.what(), HasSubstr(reason));
    }
    // The predictor factory passes the same error on.
    PredictorSettings s;
    s.kind = PredictorKind::kLstm;
    s.model_path = path_;
    EXPECT_THROW(MakePredictor(s), std::runtime_error);
  }
  std::string path_;
};

TEST_F(LstmBadModelFile, Truncated) {
  struct stat st {};
  ASSERT_EQ(stat(path_.c_str(), &st), 0);
  ASSERT_EQ(truncate(path_.c_str(), st.st_size / 2), 0);
  ExpectLoadError("file", "truncated");
}

TEST_F(LstmBadModelFile, NotHdf5) {
  std::ofstream(path_, std::ios::trunc) << "not a model\n";
  ExpectLoadError("file", "not an HDF5 file");
}

TEST_F(LstmBadModelFile, WrongVersion) {
  ModelFileEditor(path_).SetIntAttribute("format_version", kLstmModelFormatVersion + 1);
  ExpectLoadError("attribute 'format_version'", "found 2");
}

TEST_F(LstmBadModelFile, WrongFeatureCount) {
  ModelFileEditor(path_).SetIntAttribute("num_features", 13);
  ExpectLoadError("attribute 'num_features'", "expected 9");
}

TEST_F(LstmBadModelFile, NeighboursDisagreeWithTheWeights) {
  // Claims 2 neighbours (F = 14, and a matching layout string is absent).
  ModelFileEditor(path_).SetIntAttribute("neighbours", 2);
  ExpectLoadError("attribute 'num_features'", "expected 14");
}

TEST_F(LstmBadModelFile, MissingDataset) {
  ModelFileEditor(path_).Delete("/lstm/layer_1/w_recurrent");
  ExpectLoadError("dataset '/lstm/layer_1/w_recurrent'", "missing");
}

TEST_F(LstmBadModelFile, WrongShape) {
  ModelFileEditor(path_).Replace("/lstm/layer_0/w_input", {24, 10});
  ExpectLoadError("dataset '/lstm/layer_0/w_input'", "expected shape (24, 9), found (24, 10)");
}

TEST_F(LstmBadModelFile, NanWeight) {
  ModelFileEditor(path_).PoisonFirst("/output/weight");
  ExpectLoadError("dataset '/output/weight'", "non-finite");
}

TEST_F(LstmBadModelFile, NonPositiveStd) {
  {
    const hid_t f = H5Fopen(path_.c_str(), H5F_ACC_RDWR, H5P_DEFAULT);
    const hid_t ds = H5Dopen2(f, "/normalization/output_std", H5P_DEFAULT);
    const double v[2] = {0.0, 1.0};
    ASSERT_GE(H5Dwrite(ds, H5T_NATIVE_DOUBLE, H5S_ALL, H5S_ALL, H5P_DEFAULT, v), 0);
    H5Dclose(ds);
    H5Fclose(f);
  }
  ExpectLoadError("dataset '/normalization/output_std'", "not > 0");
}

TEST(LstmModelFile, MissingFileAndMissingPathAreClear) {
  // A missing file is a bad argument, named as every command names it.
  try {
    LoadLstmModel(TempPath("does_not_exist.h5"));
    ADD_FAILURE() << "expected an error";
  } catch (const InputFileError& e) {
    EXPECT_EQ(e.error, ENOENT);
    EXPECT_EQ(std::string(e.what()), "'" + TempPath("does_not_exist.h5") + "' does not exist");
  }
  PredictorSettings s;
  s.kind = PredictorKind::kLstm;
  EXPECT_THROW(MakePredictor(s), std::invalid_argument);  // no model_path
  EXPECT_THROW(SaveLstmModel(*RandomModel(1, 2, 1, 1), "/nonexistent-dir/x.h5"), std::runtime_error);
  auto bad = RandomModel(1, 2, 1, 1);
  bad->params()[3] = std::nan("");
  EXPECT_THROW(SaveLstmModel(*bad, TempPath("nan.h5")), std::invalid_argument);
}

TEST(PredictorFactory, LstmSharesOneLoadedModel) {
  const std::string path = TempPath("shared.h5");
  SaveLstmModel(*RandomModel(1, 4, 1, 2), path);
  PredictorSettings s;
  s.kind = ParsePredictorKind("lstm");
  EXPECT_STREQ(ToString(s.kind), "lstm");
  s.model_path = path;
  LoadPredictorModel(s);
  ASSERT_TRUE(s.lstm_model);
  auto a = MakePredictor(s), b = MakePredictor(s);
  EXPECT_EQ(a->Name(), "lstm");
  EXPECT_EQ(&static_cast<LstmPredictor&>(*a).model(), &static_cast<LstmPredictor&>(*b).model());
  std::remove(path.c_str());
}

}  // namespace
}  // namespace endocp
