// The seed study (`reproduce --seeds LIST`): the protocol once per run seed, each exactly
// what one run with that seed gives, its tables aggregated as mean ± 95 % Student-t
// intervals over the seeds, and the multi-seed run file (docs/file_format.md, "Multi-seed
// run files"). The command and the Python module run it through RunSeedStudy.
#pragma once

#include <array>
#include <atomic>
#include <cstdint>
#include <string>
#include <vector>

#include "common/collective.h"
#include "engine/h5_output.h"
#include "engine/protocol.h"

namespace endocp {

class RunJournal;

// The seeds of a list such as "1-10", "1,3,7" or "2-4,9" (every element of `items` is such a
// list), in the order given. Throws std::invalid_argument saying what is wrong: an empty
// list or item, a non-number, a range whose end is below its start, a seed given twice, or
// more than kMaxSeeds seeds.
inline constexpr int64_t kMaxSeeds = 1000;
std::vector<uint64_t> ParseSeedList(const std::vector<std::string>& items);

// The journal's unit namespace and the run-file group of seed `seed`.
std::string SeedUnitPrefix(uint64_t seed);  // "s<seed>."
std::string SeedGroup(uint64_t seed);       // "/seeds/<seed>"

// Mean and 95 % Student-t interval mean ± half_width of the finite values of a cell, with
// half_width = t_{0.975, n-1} s / sqrt(n) (s the sample standard deviation); n = how many
// values were finite. mean is NaN for n = 0 and half_width for n < 2.
struct Interval {
  double mean = 0;
  double half_width = 0;
  int64_t n = 0;
};
Interval MeanInterval(const std::vector<double>& values);

// The six metrics of the paper's tables, in their column order.
inline constexpr int kNumTableMetrics = 6;
extern const std::array<const char*, kNumTableMetrics> kTableMetricNames;  // run-file names
double TableMetric(const EvaluationMetrics& m, int i);

using MetricIntervals = std::array<Interval, kNumTableMetrics>;

// Every table of `reproduce` aggregated over seeds. Row r of a method aggregates the seeds
// that ran row r (seeds stop at different iterations); the comparison row aggregates each
// seed's final_iteration row.
struct SeedSummary {
  std::vector<uint64_t> seeds;
  int num_agents = 0, horizon = 0;
  struct Method {
    std::string name;
    MetricIntervals comparison;
    std::vector<MetricIntervals> rows;           // r = 0..R-1, R = most rows of any seed
    std::vector<std::vector<Interval>> steps;    // (R, H) misdetection per step k
    std::vector<int64_t> stop_iteration;         // per seed (−1: never)
    std::vector<int64_t> final_iteration;        // per seed
  };
  std::vector<Method> methods;
};
SeedSummary Summarize(const std::vector<uint64_t>& seeds, const std::vector<ProtocolResult>& runs);

// The root summary of a multi-seed run file (after every seed's group is written).
void WriteSeedSummary(const SeedSummary& s, H5Content& out);

struct SeedStudyResult {
  std::vector<ProtocolResult> runs;  // one per seed, in order (up to the interrupted one)
  SeedSummary summary;               // of every seed; empty when cancelled
  bool cancelled = false;
};

// Before each seed's protocol: (seed, its position 0, 1, …).
using SeedObserver = std::function<void(uint64_t seed, size_t index)>;

// Runs `settings` once per seed of `seeds` (settings.episode.seed replaced), each in its own
// journal namespace (SeedUnitPrefix) and run-file group (SeedGroup) of `output` (rank 0's;
// null on the other processes), then writes the summary. One seed: the single-seed run at
// the root, without a summary. The caller writes the provenance and commits. Stops at the
// first cancelled seed. Throws what RunProtocol throws.
SeedStudyResult RunSeedStudy(const ProtocolSettings& settings, const std::vector<uint64_t>& seeds,
                             bool multi_seed_layout, RunJournal& journal, H5Content* output,
                             const ProtocolObserver& observer, const SeedObserver& on_seed,
                             const std::atomic<bool>* cancel, Collective* processes);

}  // namespace endocp
