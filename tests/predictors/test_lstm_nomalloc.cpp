// Observe / Predict / Reset of the LSTM predictor allocate nothing.
//
// How this is sound: Eigen checks set_is_malloc_allowed(false) only in code compiled with
// EIGEN_RUNTIME_NO_MALLOC, and only through eigen_assert, which NDEBUG (Release) removes.
// So this translation unit defines the one, undefines the other, and compiles the
// inference code itself by including predictors/lstm_kernels.cpp (the cell kernels) and
// predictors/lstm_predictor.cpp (the LstmPredictor), which hold nothing else. Their
// definitions satisfy every reference into those files, so the linker never extracts the
// library's lstm_kernels.o or lstm_predictor.o (a second copy would be a duplicate-symbol
// error, not a silent bypass). Two controls
// show the checks are live: an Eigen heap allocation under the flag must abort, and the
// global operator new is replaced here to count every other heap allocation.
#define EIGEN_RUNTIME_NO_MALLOC
#undef NDEBUG

#include <atomic>
#include <cstdlib>
#include <memory>
#include <new>
#include <vector>

#include "predictors/lstm_kernels.cpp"    // NOLINT(bugprone-suspicious-include): see above
#include "predictors/lstm_predictor.cpp"  // NOLINT(bugprone-suspicious-include): see above

#include <gtest/gtest.h>

#include "predictors/lstm_model.h"
#include "predictors/predictor.h"

namespace {
std::atomic<long> g_allocations{0};
}  // namespace

// Not inlined, as in tests/engine/test_support.h: GCC would otherwise pair an inlined free
// with its builtin operator new and warn (-Wmismatched-new-delete).
__attribute__((noinline)) void* operator new(std::size_t n) {
  g_allocations.fetch_add(1, std::memory_order_relaxed);
  if (void* p = std::malloc(n == 0 ? 1 : n)) return p;
  throw std::bad_alloc();
}
__attribute__((noinline)) void* operator new[](std::size_t n) { return operator new(n); }
__attribute__((noinline)) void operator delete(void* p) noexcept { std::free(p); }
__attribute__((noinline)) void operator delete[](void* p) noexcept { std::free(p); }
__attribute__((noinline)) void operator delete(void* p, std::size_t) noexcept { std::free(p); }
__attribute__((noinline)) void operator delete[](void* p, std::size_t) noexcept { std::free(p); }

namespace endocp {
namespace {

std::shared_ptr<const LstmModel> MakeModel(int layers, int hidden, int neighbours) {
  LstmConfig c;
  c.num_layers = layers;
  c.hidden = hidden;
  c.neighbours = neighbours;
  auto m = std::make_shared<LstmModel>(c);
  for (Eigen::Index i = 0; i < m->params().size(); ++i) m->params()[i] = 0.3 * std::sin(1.7 * i);
  m->normalization.output_std.setConstant(0.02);
  return m;
}

// Runs two episodes through the predictor with allocation forbidden; returns the number
// of operator-new calls in between (Eigen allocations abort instead).
long AllocationsDuringEpisodes(TrajectoryPredictor& p, int agents, int horizon, int steps) {
  JointState joint(agents, 4);
  PredictedTrack out;
  bool finite = true;
  const long before = g_allocations.load();
  Eigen::internal::set_is_malloc_allowed(false);
  for (int episode = 0; episode < 2; ++episode) {
    p.Reset(agents, horizon);
    for (int t = 0; t < steps; ++t) {
      for (int i = 0; i < agents; ++i) {
        const double a = 2 * M_PI * i / agents + 0.01 * t * (episode + 1);
        joint(i, 0) = (5.0 - 0.12 * t) * std::cos(a);
        joint(i, 1) = (5.0 - 0.12 * t) * std::sin(a);
        joint(i, 2) = a + M_PI;
        joint(i, 3) = std::min(2.0, 0.2 * t);
      }
      p.Observe(joint);
      for (int i = 0; i < agents; ++i) finite = p.Predict(i, out) && finite;
    }
  }
  Eigen::internal::set_is_malloc_allowed(true);
  EXPECT_TRUE(finite);
  return g_allocations.load() - before;
}

TEST(LstmNoMalloc, ControlsAreLive) {
  // An Eigen heap allocation under the flag aborts in this (Release) build…
  EXPECT_DEATH(
      {
        Eigen::internal::set_is_malloc_allowed(false);
        Eigen::VectorXd v(1000);
        v.setZero();
      },
      "heap allocation is forbidden");
  // …and operator new is counted.
  const long before = g_allocations.load();
  auto v = std::make_unique<std::vector<int>>(10);
  EXPECT_GE(g_allocations.load() - before, 2);
}

TEST(LstmNoMalloc, ObservePredictResetAllocateNothing) {
  for (int hidden : {32, 64}) {
    LstmPredictor p(MakeModel(2, hidden, 1));
    EXPECT_EQ(AllocationsDuringEpisodes(p, 2, 10, 60), 0) << "hidden " << hidden;
  }
}

TEST(LstmNoMalloc, LargestModelThroughTheFactoryAllocatesNothing) {
  PredictorSettings s;
  s.kind = PredictorKind::kLstm;
  s.lstm_model = MakeModel(kLstmMaxLayers, kLstmMaxHidden, kLstmMaxNeighbours);
  std::unique_ptr<TrajectoryPredictor> p = MakePredictor(s);
  EXPECT_EQ(AllocationsDuringEpisodes(*p, kMaxPredictedAgents, kMaxPredictionHorizon, 8), 0);
}

}  // namespace
}  // namespace endocp
