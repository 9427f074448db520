// Pieces several engine test programs share. Each test program is its own executable, so
// the replacement operator new below is defined once per program that includes this.
#pragma once

#include <atomic>
#include <cstdint>
#include <cstdlib>
#include <new>
#include <vector>

#include <gtest/gtest.h>

#include "engine/episode.h"
#include "engine/h5_output.h"

namespace endocp::test {

// Allocations counted while g_counting is set (the no-allocation tests).
inline std::atomic<bool> g_counting{false};
inline std::atomic<long> g_allocations{0};

// Keeps a copy of every record it is given, and checks the order (the engine's
// CollectingWriter, engine/episode_sets.h, keeps only what the protocol evaluates).
class CollectingWriter : public EpisodeSetWriter {
 public:
  void Append(const EpisodeRecord& r) override {
    EXPECT_EQ(r.episode_index, static_cast<int64_t>(records.size()));
    records.push_back(r);
  }
  void Finish() override {}
  int64_t num_episodes() const override { return static_cast<int64_t>(records.size()); }
  std::vector<EpisodeRecord> records;
};

#ifdef ENDOCP_TEST_COUNT_ALLOCATIONS
// Operator-new calls of episodes 1 and 2 run by `worker` after a warm-up episode 0 (the
// steady state); expects that they really ran.
inline long SteadyStateAllocations(EpisodeWorker& worker, EpisodeRecord& rec) {
  worker.Run(0, rec);  // warm-up
  g_allocations = 0;
  g_counting = true;
  worker.Run(1, rec);
  worker.Run(2, rec);
  g_counting = false;
  EXPECT_GT(rec.num_rows, 10);  // the episodes really ran
  return g_allocations.load();
}
#endif

}  // namespace endocp::test

#ifdef ENDOCP_TEST_COUNT_ALLOCATIONS
__attribute__((noinline)) void* operator new(std::size_t n) {
  if (endocp::test::g_counting.load(std::memory_order_relaxed))
    endocp::test::g_allocations.fetch_add(1);
  if (void* p = std::malloc(n == 0 ? 1 : n)) return p;
  throw std::bad_alloc();
}
// Not inlined: GCC would otherwise pair the inlined free with its builtin operator new and
// warn (-Wmismatched-new-delete) about the pair this replacement makes consistent.
__attribute__((noinline)) void operator delete(void* p) noexcept { std::free(p); }
__attribute__((noinline)) void operator delete(void* p, std::size_t) noexcept { std::free(p); }
#endif
