// `endocp reproduce --seeds LIST`: the protocol once per run seed, its tables as mean ± 95 %
// Student-t intervals over the seeds, and the multi-seed run file (docs/file_format.md,
// "Multi-seed run files").
#pragma once

#include <array>
#include <cstdint>
#include <memory>
#include <string>
#include <vector>

#include <nlohmann/json.hpp>

#include "engine/h5_output.h"
#include "engine/protocol.h"

namespace endocp::cli {

// The seeds of a list such as "1-10", "1,3,7" or "2-4,9" (every element of `items` is such a
// list), in the order given. Throws std::invalid_argument saying what is wrong: an empty
// list or item, a non-number, a range whose end is below its start, a seed given twice, or
// more than kMaxSeeds seeds.
inline constexpr int64_t kMaxSeeds = 1000;
std::vector<uint64_t> ParseSeedList(const std::vector<std::string>& items);

// The journal's unit namespace and the run-file group of seed `seed`.
std::string SeedUnitPrefix(uint64_t seed);  // "s<seed>."
std::string SeedGroup(uint64_t seed);       // "/seeds/<seed>"

// A view of `base` in which every absolute path is inside `group` ("/x" -> "<group>/x",
// "/" -> "<group>"), so that RunProtocol writes the single-seed layout inside the group.
// Commit and WriteProvenance belong to the base: the view refuses them (std::logic_error).
std::unique_ptr<H5Output> GroupView(H5Output& base, const std::string& group);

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
void WriteSeedSummary(const SeedSummary& s, H5Output& out);

// Every table as "mean ± half-width | paper", a '*' after the paper's value where it lies
// outside the interval.
void PrintSeedTables(const SeedSummary& s, int64_t test_episodes);

// --json of a multi-seed run (docs/json.md): "seeds", "aggregate" (every table's intervals)
// and "per_seed" (each seed's ReproduceJson).
nlohmann::ordered_json SeedStudyJson(const SeedSummary& s, const std::vector<ProtocolResult>& runs,
                                     const std::string& run_file);

}  // namespace endocp::cli
