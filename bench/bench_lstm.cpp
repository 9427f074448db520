// LSTM predictor kernels: one cell step, one full H-step prediction, the per-time-step
// cost in the episode loop, and training throughput in windows/s.
// Run: ./build/bench/bench_lstm --benchmark_min_time=0.5
#include <benchmark/benchmark.h>

#include <cmath>
#include <memory>
#include <vector>

#include "predictors/lstm_model.h"
#include "predictors/lstm_predictor.h"
#include "predictors/lstm_trainer.h"
#include "predictors/trajectory_source.h"

namespace endocp {
namespace {

std::shared_ptr<LstmModel> Model(int layers, int hidden) {
  LstmConfig c;
  c.num_layers = layers;
  c.hidden = hidden;
  c.neighbours = 1;
  auto m = std::make_shared<LstmModel>(c);
  for (Eigen::Index i = 0; i < m->params().size(); ++i) m->params()[i] = 0.2 * std::sin(0.37 * i);
  m->normalization.output_std.setConstant(0.02);
  return m;
}

// Two agents crossing a circle of radius 5 while speeding up and turning.
Trajectory Episode(int rows, int salt) {
  Trajectory t;
  t.num_agents = 2;
  t.num_rows = rows;
  t.state.resize(static_cast<size_t>(rows) * 8);
  for (int r = 0; r < rows; ++r) {
    for (int i = 0; i < 2; ++i) {
      const double a = 0.7 * salt + M_PI * i, th = a + M_PI + 0.3 * std::sin(0.05 * r);
      double* q = t.state.data() + (r * 2 + i) * 4;
      q[0] = 5 * std::cos(a) + 0.02 * r * r * std::cos(th) / (1 + 0.01 * r);
      q[1] = 5 * std::sin(a) + 0.02 * r * r * std::sin(th) / (1 + 0.01 * r);
      q[2] = th;
      q[3] = std::min(2.5, 0.2 * r);
    }
  }
  return t;
}

// One batched cell step (layer 0) of `cols` columns, as the predictor runs it per agent set.
void BM_LstmCellStep(benchmark::State& state) {
  const int hidden = static_cast<int>(state.range(0)), cols = static_cast<int>(state.range(1));
  const auto model = Model(1, hidden);
  const LstmInferenceWeights w(*model);
  std::vector<float> in(static_cast<size_t>(w.depth(0)) * cols, 0.3f);
  std::vector<float> z(static_cast<size_t>(w.rows()) * cols), c(hidden * cols, 0.0f), h(hidden * cols);
  for (auto _ : state) {
    LstmCellStepBatch(w, hidden, 0, in.data(), cols, z.data(), c.data(), h.data());
    benchmark::DoNotOptimize(h.data());
    benchmark::ClobberMemory();
  }
  state.SetItemsProcessed(state.iterations() * cols);
}
BENCHMARK(BM_LstmCellStep)->Args({32, 1})->Args({64, 1})->Args({64, 2})->Args({128, 1});

// One Observe and the first Predict after it, which rolls out every agent (2 agents, H = 10:
// H − 2 roll-out steps through every layer), after a 30-step history.
void BM_LstmPredict(benchmark::State& state) {
  const auto model = Model(static_cast<int>(state.range(1)), static_cast<int>(state.range(0)));
  LstmPredictor p(model);
  const Trajectory tr = Episode(40, 1);
  JointState joint(2, 4);
  p.Reset(2, 10);
  for (int t = 0; t < 30; ++t) {
    for (int i = 0; i < 2; ++i)
      for (int k = 0; k < 4; ++k) joint(i, k) = tr.state[(t * 2 + i) * 4 + k];
    p.Observe(joint);
  }
  PredictedTrack out;
  for (auto _ : state) {
    p.Observe(joint);
    benchmark::DoNotOptimize(p.Predict(0, out));
    benchmark::ClobberMemory();
  }
  state.SetItemsProcessed(state.iterations());
}
BENCHMARK(BM_LstmPredict)->Args({32, 1})->Args({64, 2})->Args({128, 3});

// What the episode loop pays per time step with 2 agents: Observe + Predict of each agent.
void BM_LstmEpisodeStep(benchmark::State& state) {
  const auto model = Model(2, static_cast<int>(state.range(0)));
  LstmPredictor p(model);
  const Trajectory tr = Episode(60, 2);
  JointState joint(2, 4);
  PredictedTrack out;
  int t = 0;
  p.Reset(2, 10);
  for (auto _ : state) {
    if (t == 60) {
      p.Reset(2, 10);
      t = 0;
    }
    for (int i = 0; i < 2; ++i)
      for (int k = 0; k < 4; ++k) joint(i, k) = tr.state[(t * 2 + i) * 4 + k];
    p.Observe(joint);
    for (int i = 0; i < 2; ++i) benchmark::DoNotOptimize(p.Predict(i, out));
    ++t;
  }
  state.SetItemsProcessed(state.iterations());
}
BENCHMARK(BM_LstmEpisodeStep)->Arg(32)->Arg(64);

// Training: one epoch (forward + BPTT + Adam) over 48 agent-episodes of 41 rows, H = 10.
void BM_LstmTrainEpoch(benchmark::State& state) {
  std::vector<Trajectory> eps;
  for (int e = 0; e < 24; ++e) eps.push_back(Episode(41, e));
  InMemoryTrajectorySource source(eps, 0.1);
  LstmTrainSettings s;
  s.model.num_layers = 2;
  s.model.hidden = static_cast<int>(state.range(0));
  s.horizon = 10;
  s.validation_fraction = 0.0;
  s.threads = static_cast<int>(state.range(1));
  LstmTrainer trainer(source, s);
  int64_t windows = 0;
  for (auto _ : state) {
    benchmark::DoNotOptimize(trainer.TrainEpoch());
    windows += trainer.train_windows();
  }
  state.SetItemsProcessed(windows);
  state.counters["windows/s"] = benchmark::Counter(static_cast<double>(windows), benchmark::Counter::kIsRate);
}
BENCHMARK(BM_LstmTrainEpoch)
    ->Args({32, 1})
    ->Args({64, 1})
    ->Args({64, 2})
    ->Unit(benchmark::kMillisecond)
    ->UseRealTime();

}  // namespace
}  // namespace endocp
