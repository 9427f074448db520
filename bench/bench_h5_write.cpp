// The single writer's cost per episode, with and without the Fletcher-32 checksum: the
// same 200 simulated two-agent episodes (made once, outside the timed loop) appended to a
// new file and committed, at the default chunking and deflate level.
#include <time.h>
#include <unistd.h>

#include <cstdio>
#include <memory>
#include <string>
#include <vector>

#include <benchmark/benchmark.h>

#include "engine/batch.h"
#include "engine/episode_sets.h"
#include "engine/h5_output.h"

namespace {

using namespace endocp;

// Keeps a copy of every episode it is given.
class Collector : public EpisodeSetWriter {
 public:
  void Append(const EpisodeRecord& r) override { records.push_back(r); }
  void Finish() override {}
  int64_t num_episodes() const override { return static_cast<int64_t>(records.size()); }
  std::vector<EpisodeRecord> records;
};

struct Episodes {
  EpisodeSettings episode;
  Collector collected;
  Episodes() {
    episode.q.assign(static_cast<size_t>(episode.num_agents()) * episode.horizon(), 0.0);
    BatchSettings b;
    b.threads = 1;
    b.end_episode = 200;
    RunBatch({episode, SolverSettings{}, PredictorSettings{}, b}, &collected);
  }
};

const Episodes& Shared() {
  static const Episodes e;
  return e;
}

std::string ScratchPath() {
  return "/tmp/endocp-bench-write-" + std::to_string(getpid()) + ".h5";
}

void WriteFile(const Episodes& e, const H5Settings& h5, const std::string& path) {
  auto out = H5Output::Create(path, h5);
  auto set = out->BeginSet("/", MakeSetInfo(e.episode, "bench"));
  for (const EpisodeRecord& r : e.collected.records) set->Append(r);
  out->Commit();
}

double ThreadCpuSeconds() {
  timespec t{};
  clock_gettime(CLOCK_THREAD_CPUTIME_ID, &t);
  return static_cast<double>(t.tv_sec) + 1e-9 * static_cast<double>(t.tv_nsec);
}

// Arg: 1 = with checksums, 0 = without.
void BM_WriteEpisodes(benchmark::State& state) {
  const Episodes& e = Shared();
  H5Settings h5;
  h5.checksum = state.range(0) != 0;
  const std::string path = ScratchPath();
  for (auto _ : state) WriteFile(e, h5, path);
  std::remove(path.c_str());
  state.SetItemsProcessed(state.iterations() * static_cast<int64_t>(e.collected.records.size()));
  state.SetLabel(h5.checksum ? "fletcher32" : "no checksum");
}
BENCHMARK(BM_WriteEpisodes)->Arg(0)->Arg(1)->Unit(benchmark::kMillisecond);

// The two settings alternate inside each iteration, and the writer's own CPU time (this
// thread's; the fsync wait is not CPU) is summed for each, so load on a shared machine
// falls on both alike. cpu_ratio = CPU with checksums / CPU without.
void BM_ChecksumCpuRatio(benchmark::State& state) {
  const Episodes& e = Shared();
  H5Settings on, off;
  off.checksum = false;
  const std::string path = ScratchPath();
  double cpu_on = 0, cpu_off = 0;
  bool on_first = true;
  for (auto _ : state) {
    for (int k = 0; k < 2; ++k) {
      const bool with = (k == 0) == on_first;
      const double t0 = ThreadCpuSeconds();
      WriteFile(e, with ? on : off, path);
      (with ? cpu_on : cpu_off) += ThreadCpuSeconds() - t0;
    }
    on_first = !on_first;
  }
  std::remove(path.c_str());
  state.counters["cpu_ratio"] = cpu_on / cpu_off;
  state.counters["cpu_per_episode_us"] =
      1e6 * cpu_on / (static_cast<double>(state.iterations()) * e.collected.records.size());
}
BENCHMARK(BM_ChecksumCpuRatio)->Unit(benchmark::kMillisecond);

// Where the write's CPU goes since the workers compress (RunBatch's stage and encode
// stages): per episode, the staging and compression (done on the worker threads) and what
// is left to the single writer thread (AppendStaged, then Finish and Commit). The writer's
// share bounds the episodes/s that any number of workers can reach.
void BM_WriterThreadShare(benchmark::State& state) {
  const Episodes& e = Shared();
  const std::string path = ScratchPath();
  const size_t n = e.collected.records.size();
  double cpu_encode = 0, cpu_writer = 0;
  for (auto _ : state) {
    auto out = H5Output::Create(path, H5Settings{});
    auto set = out->BeginSet("/", MakeSetInfo(e.episode, "bench"));
    std::vector<std::unique_ptr<EpisodeChunks>> chunks(n);
    const double t0 = ThreadCpuSeconds();
    for (size_t i = 0; i < n; ++i) {
      chunks[i] = set->NewChunks();
      set->Stage(e.collected.records[i], *chunks[i]);
      chunks[i]->Encode();
    }
    const double t1 = ThreadCpuSeconds();
    for (size_t i = 0; i < n; ++i) set->AppendStaged(e.collected.records[i], *chunks[i]);
    out->Commit();
    cpu_writer += ThreadCpuSeconds() - t1;
    cpu_encode += t1 - t0;
  }
  std::remove(path.c_str());
  const double episodes = static_cast<double>(state.iterations()) * static_cast<double>(n);
  state.counters["workers_us_per_episode"] = 1e6 * cpu_encode / episodes;
  state.counters["writer_us_per_episode"] = 1e6 * cpu_writer / episodes;
}
BENCHMARK(BM_WriterThreadShare)->Unit(benchmark::kMillisecond);

}  // namespace
