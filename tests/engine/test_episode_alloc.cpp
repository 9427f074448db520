// An episode in steady state allocates nothing: every buffer is sized when the worker and
// the record are built. Counted with a replaced global operator new, so it covers all
// allocations (std containers, Eigen, ours), not only Eigen's.
#include <atomic>
#include <cstdlib>
#include <new>
#include <vector>

#include <gtest/gtest.h>

#include "engine/episode.h"

#define ENDOCP_TEST_COUNT_ALLOCATIONS
#include "tests/engine/test_support.h"

namespace endocp {
namespace {

using test::g_allocations;
using test::g_counting;

// A backend that accepts the warm start as its answer: deterministic and allocation-free,
// so the test measures the engine's own loop, not Ipopt's internals.
class WarmStartSolver : public MpcSolver {
 public:
  SolveInfo Solve(const MpcProblem& problem, const MpcParameters& params, MpcPlan& plan) override {
    SolveInfo info;
    info.status = SolveStatus::kConverged;
    info.objective = problem.Objective(params, plan);
    return info;
  }
  std::string Name() const override { return "warm-start"; }
};

TEST(EpisodeAllocation, CounterSeesAllocations) {
  g_allocations = 0;
  g_counting = true;
  auto* v = new std::vector<double>(100);
  g_counting = false;
  delete v;
  EXPECT_EQ(g_allocations.load(), 2);  // the vector object and its buffer
}

TEST(EpisodeAllocation, SteadyStateEpisodeAllocatesNothing) {
  for (int n : {2, 3, -2, -3}) {  // negative: the same with ACI's online radii
    const bool aci = n < 0;
    n = std::abs(n);
    EpisodeSettings s;
    s.aci.enabled = aci;
    s.scenario.num_agents = n;
    s.scenario.circle_diameter = 15;
    s.q.assign(n * s.mpc.horizon, 0.1);
    s.others_use_q = true;
    EpisodeWorker w(s, std::make_unique<WarmStartSolver>(),
                    std::make_unique<ConstantVelocityPredictor>());
    EpisodeRecord rec;
    EpisodeWorker::AllocateRecord(s, rec);
    EXPECT_EQ(test::SteadyStateAllocations(w, rec), 0) << n << " agents, aci " << aci;
  }
}

}  // namespace
}  // namespace endocp
