#include "engine/seed_study.h"

#include <algorithm>
#include <cmath>
#include <limits>
#include <memory>
#include <set>
#include <stdexcept>

#include <boost/math/distributions/students_t.hpp>
#include <fmt/format.h>

#include "engine/journal.h"

namespace endocp {
namespace {

constexpr double kNaN = std::numeric_limits<double>::quiet_NaN();

uint64_t ParseSeed(const std::string& text, const std::string& item) {
  if (text.empty() || text.size() > 19 ||
      !std::all_of(text.begin(), text.end(), [](char c) { return c >= '0' && c <= '9'; }))
    throw std::invalid_argument(fmt::format("'{}' is not a seed or a range a-b of seeds "
                                            "(non-negative integers)", item));
  return std::stoull(text);
}

MetricIntervals Aggregate(const std::vector<const EvaluationMetrics*>& per_seed) {
  MetricIntervals out;
  for (int i = 0; i < kNumTableMetrics; ++i) {
    std::vector<double> v;
    for (const EvaluationMetrics* m : per_seed) v.push_back(TableMetric(*m, i));
    out[i] = MeanInterval(v);
  }
  return out;
}

// Writes the three datasets mean, half_width, n of `cells` (shape `dims`) under `group`.
void WriteIntervals(H5Content& out, const std::string& group, const std::vector<int64_t>& dims,
                    const std::vector<Interval>& cells, const std::string& units,
                    const std::string& what) {
  std::vector<double> mean, hw;
  std::vector<int64_t> n;
  for (const Interval& c : cells) {
    mean.push_back(c.mean);
    hw.push_back(c.half_width);
    n.push_back(c.n);
  }
  out.WriteDoubles(group + "/mean", dims, mean);
  out.DescribeArray(group + "/mean", units, "mean over seeds of " + what, {});
  out.WriteDoubles(group + "/half_width", dims, hw);
  out.DescribeArray(group + "/half_width", units,
                    "half-width of the 95 % Student-t interval over seeds of " + what, {});
  out.WriteInts(group + "/n", dims, n);
  out.DescribeArray(group + "/n", "1", "seeds with a finite value of " + what, {});
}

const char* MetricUnits(int i) { return (i == 1 || i == 2) ? "m" : i == 4 ? "s" : "%"; }

}  // namespace

const std::array<const char*, kNumTableMetrics> kTableMetricNames = {
    "collision", "ego_deviation", "other_deviation", "misdetection", "nav_time", "success"};

double TableMetric(const EvaluationMetrics& m, int i) {
  switch (i) {
    case 0: return m.collision;
    case 1: return m.ego_deviation;
    case 2: return m.other_deviation;
    case 3: return m.misdetection;
    case 4: return m.nav_time;
    default: return m.success;
  }
}

std::vector<uint64_t> ParseSeedList(const std::vector<std::string>& items) {
  std::vector<uint64_t> seeds;
  std::set<uint64_t> seen;
  if (items.empty()) throw std::invalid_argument("the seed list is empty");
  for (const std::string& list : items) {
    size_t start = 0;
    while (true) {
      const size_t comma = list.find(',', start);
      const std::string item = list.substr(start, comma == std::string::npos ? comma : comma - start);
      if (item.empty())
        throw std::invalid_argument(fmt::format("'{}' has an empty item (write e.g. 1-10, "
                                                "1,3,7 or 2-4,9)", list));
      const size_t dash = item.find('-');
      const uint64_t first = ParseSeed(item.substr(0, dash), item);
      const uint64_t last =
          dash == std::string::npos ? first : ParseSeed(item.substr(dash + 1), item);
      if (last < first)
        throw std::invalid_argument(fmt::format("the range '{}' ends below its start", item));
      if (last - first >= static_cast<uint64_t>(kMaxSeeds) ||
          seeds.size() + (last - first + 1) > static_cast<size_t>(kMaxSeeds))
        throw std::invalid_argument(fmt::format("more than {} seeds", kMaxSeeds));
      for (uint64_t s = first;; ++s) {
        if (!seen.insert(s).second)
          throw std::invalid_argument(fmt::format("seed {} is given twice", s));
        seeds.push_back(s);
        if (s == last) break;
      }
      if (comma == std::string::npos) break;
      start = comma + 1;
    }
  }
  return seeds;
}

std::string SeedUnitPrefix(uint64_t seed) { return fmt::format("s{}.", seed); }
std::string SeedGroup(uint64_t seed) { return fmt::format("/seeds/{}", seed); }

Interval MeanInterval(const std::vector<double>& values) {
  Interval c;
  double sum = 0;
  for (double v : values) {
    if (!std::isfinite(v)) continue;
    sum += v;
    ++c.n;
  }
  if (c.n == 0) return {kNaN, kNaN, 0};
  c.mean = sum / static_cast<double>(c.n);
  if (c.n < 2) {
    c.half_width = kNaN;
    return c;
  }
  double ss = 0;
  for (double v : values)
    if (std::isfinite(v)) ss += (v - c.mean) * (v - c.mean);
  const double sd = std::sqrt(ss / static_cast<double>(c.n - 1));
  const boost::math::students_t t(static_cast<double>(c.n - 1));
  c.half_width = boost::math::quantile(t, 0.975) * sd / std::sqrt(static_cast<double>(c.n));
  return c;
}

SeedSummary Summarize(const std::vector<uint64_t>& seeds, const std::vector<ProtocolResult>& runs) {
  SeedSummary s;
  s.seeds = seeds;
  if (runs.empty()) return s;
  s.num_agents = runs[0].num_agents;
  s.horizon = runs[0].horizon;
  for (size_t mi = 0; mi < runs[0].methods.size(); ++mi) {
    SeedSummary::Method m;
    m.name = runs[0].methods[mi].name;
    std::vector<const EvaluationMetrics*> finals;
    size_t rows = 0;
    for (const ProtocolResult& r : runs) {
      const MethodResult& mr = r.methods.at(mi);
      finals.push_back(&mr.rows.at(mr.final_iteration).metrics);
      rows = std::max(rows, mr.rows.size());
      m.stop_iteration.push_back(mr.stop_iteration);
      m.final_iteration.push_back(mr.final_iteration);
    }
    m.comparison = Aggregate(finals);
    for (size_t row = 0; row < rows; ++row) {
      std::vector<const EvaluationMetrics*> have;
      for (const ProtocolResult& r : runs)
        if (row < r.methods[mi].rows.size()) have.push_back(&r.methods[mi].rows[row].metrics);
      m.rows.push_back(Aggregate(have));
      std::vector<Interval> steps;
      for (int k = 0; k < s.horizon; ++k) {
        std::vector<double> v;
        for (const EvaluationMetrics* e : have)
          v.push_back(e->misdetection_step.empty() ? kNaN : e->misdetection_step[k]);
        steps.push_back(MeanInterval(v));
      }
      m.steps.push_back(steps);
    }
    s.methods.push_back(std::move(m));
  }
  return s;
}

void WriteSeedSummary(const SeedSummary& s, H5Content& out) {
  std::vector<int64_t> seeds(s.seeds.begin(), s.seeds.end());
  const auto num_seeds = static_cast<int64_t>(seeds.size());
  out.WriteInts("/seed_list", {num_seeds}, seeds);
  out.DescribeArray("/seed_list", "1", "run seeds, one group /seeds/<seed> each", {});
  out.SetStringAttr("/", "format", kRunFileFormat);
  out.SetStringAttr("/", "layout", "seeds");
  out.SetDoubleAttr("/", "confidence", 0.95);
  out.SetIntAttr("/", "num_agents", s.num_agents);
  out.SetIntAttr("/", "horizon", s.horizon);
  std::vector<std::string> names;
  for (const SeedSummary::Method& m : s.methods) names.push_back(m.name);
  out.WriteStrings("/summary/comparison/method", names);
  out.DescribeArray("/summary/comparison/method", "1", "method of each comparison row", {});
  const auto num_methods = static_cast<int64_t>(s.methods.size());
  for (int i = 0; i < kNumTableMetrics; ++i) {
    std::vector<Interval> cells;
    for (const SeedSummary::Method& m : s.methods) cells.push_back(m.comparison[i]);
    WriteIntervals(out, fmt::format("/summary/comparison/{}", kTableMetricNames[i]),
                   {num_methods}, cells, MetricUnits(i),
                   fmt::format("{} at each seed's final iteration", kTableMetricNames[i]));
  }
  for (const SeedSummary::Method& m : s.methods) {
    const std::string g = "/summary/methods/" + m.name;
    const auto rows = static_cast<int64_t>(m.rows.size());
    for (int i = 0; i < kNumTableMetrics; ++i) {
      std::vector<Interval> cells;
      for (const MetricIntervals& row : m.rows) cells.push_back(row[i]);
      WriteIntervals(out, fmt::format("{}/{}", g, kTableMetricNames[i]), {rows}, cells,
                     MetricUnits(i), fmt::format("{} of iteration r", kTableMetricNames[i]));
    }
    std::vector<Interval> steps;
    for (const std::vector<Interval>& row : m.steps) steps.insert(steps.end(), row.begin(), row.end());
    WriteIntervals(out, g + "/misdetection_step", {rows, s.horizon}, steps, "%",
                   "misdetection of iteration r at step k");
    out.WriteInts(g + "/stop_iteration", {num_seeds}, m.stop_iteration);
    out.DescribeArray(g + "/stop_iteration", "1", "stopping iteration of each seed (-1: never)", {});
    out.WriteInts(g + "/final_iteration", {num_seeds}, m.final_iteration);
    out.DescribeArray(g + "/final_iteration", "1", "reported iteration of each seed", {});
  }
}

SeedStudyResult RunSeedStudy(const ProtocolSettings& settings, const std::vector<uint64_t>& seeds,
                             bool multi_seed_layout, RunJournal& journal, H5Content* output,
                             const ProtocolObserver& observer, const SeedObserver& on_seed,
                             const std::atomic<bool>* cancel, Collective* processes) {
  SeedStudyResult study;
  for (const uint64_t seed : seeds) {
    ProtocolSettings run = settings;
    std::unique_ptr<H5Content> view;
    H5Content* into = output;
    if (multi_seed_layout) {
      run.episode.seed = seed;
      journal.set_unit_prefix(SeedUnitPrefix(seed));
      if (output != nullptr) view = GroupView(*output, SeedGroup(seed));
      into = view.get();
    }
    if (on_seed) on_seed(seed, study.runs.size());
    study.runs.push_back(RunProtocol(run, journal, into, observer, cancel, processes));
    if (study.runs.back().cancelled) {
      study.cancelled = true;
      return study;
    }
  }
  if (multi_seed_layout) {
    study.summary = Summarize(seeds, study.runs);
    if (output != nullptr) WriteSeedSummary(study.summary, *output);
  }
  return study;
}

}  // namespace endocp
