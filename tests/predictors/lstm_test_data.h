// What the LSTM tests share (tests/predictors/test_lstm_*.cpp): a deterministic toy
// episode generator, random models with non-trivial normalisation, and the windowed loss of
// a predictor driven as the engine drives it.
#pragma once

#include <algorithm>
#include <cmath>
#include <cstdint>
#include <memory>

#include <gtest/gtest.h>

#include "predictors/lstm_model.h"
#include "predictors/predictor.h"
#include "predictors/trajectory_source.h"

namespace endocp::lstm_test {

inline constexpr double kDt = 0.1;

// Deterministic toy generator: agents start on a circle, head for the opposite side with
// a speed profile and steer away from each other — smooth, interactive, bicycle kinematics.
inline Trajectory MakeEpisode(int agents, int rows, uint64_t seed) {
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
inline std::shared_ptr<LstmModel> RandomModel(int layers, int hidden, int neighbours, uint64_t seed,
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

// Σ over windows of (1/H) Σ_k ‖Ŷ − p‖², computed by driving a predictor like the engine.
inline double PredictorLoss(TrajectoryPredictor& p, const Trajectory& tr, int agent, int horizon) {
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


}  // namespace endocp::lstm_test
