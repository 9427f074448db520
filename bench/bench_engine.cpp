// Engine throughput: episodes per second through the full pipeline (no file), at 1 and 2
// threads. Run: ./build/bench/bench_engine --benchmark_min_time=1
#include <benchmark/benchmark.h>

#include "engine/batch.h"

namespace endocp {
namespace {

void BM_EngineEpisodes(benchmark::State& state) {
  EpisodeSettings s;
  s.scenario.num_agents = static_cast<int>(state.range(1));
  s.q.assign(s.scenario.num_agents * s.mpc.horizon, 0.0);
  BatchSettings b;
  b.threads = static_cast<int>(state.range(0));
  b.end_episode = 4;
  int64_t episodes = 0, solves = 0;
  uint64_t seed = 1;
  for (auto _ : state) {
    s.seed = seed++;  // fresh episodes every iteration
    const BatchResult r = RunBatch({s, SolverSettings{}, PredictorSettings{}, b}, nullptr);
    episodes += r.episodes_done;
    solves += r.metrics.solves;
  }
  state.SetItemsProcessed(episodes);
  state.counters["solves/s"] = benchmark::Counter(static_cast<double>(solves), benchmark::Counter::kIsRate);
  state.counters["episodes/s"] = benchmark::Counter(static_cast<double>(episodes), benchmark::Counter::kIsRate);
}
// Args: {threads, agents}.
BENCHMARK(BM_EngineEpisodes)->Args({1, 2})->Args({2, 2})->Unit(benchmark::kMillisecond)->UseRealTime();

}  // namespace
}  // namespace endocp
