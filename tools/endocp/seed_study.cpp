#include "tools/endocp/seed_study.h"

#include <algorithm>
#include <cmath>
#include <limits>
#include <set>
#include <stdexcept>

#include <boost/math/distributions/students_t.hpp>
#include <fmt/format.h>

#include "tools/endocp/paper_tables.h"
#include "tools/endocp/summary_json.h"

namespace endocp::cli {
namespace {

constexpr double kNaN = std::numeric_limits<double>::quiet_NaN();

uint64_t ParseSeed(const std::string& text, const std::string& item) {
  if (text.empty() || text.size() > 19 ||
      !std::all_of(text.begin(), text.end(), [](char c) { return c >= '0' && c <= '9'; }))
    throw std::invalid_argument(fmt::format("'{}' is not a seed or a range a-b of seeds "
                                            "(non-negative integers)", item));
  return std::stoull(text);
}

class GroupOutput final : public H5Output {
 public:
  GroupOutput(H5Output& base, std::string group) : base_(base), group_(std::move(group)) {}
  void WriteProvenance(const RunProvenance&) override {
    throw std::logic_error("GroupView: provenance belongs to the whole file");
  }
  std::unique_ptr<EpisodeSetWriter> BeginSet(const std::string& group,
                                             const EpisodeSetInfo& info) override {
    return base_.BeginSet(In(group), info);
  }
  void WriteDoubles(const std::string& path, const std::vector<int64_t>& dims,
                    const std::vector<double>& values) override {
    base_.WriteDoubles(In(path), dims, values);
  }
  void WriteInts(const std::string& path, const std::vector<int64_t>& dims,
                 const std::vector<int64_t>& values) override {
    base_.WriteInts(In(path), dims, values);
  }
  void WriteStrings(const std::string& path, const std::vector<std::string>& values) override {
    base_.WriteStrings(In(path), values);
  }
  void MarkScale(const std::string& path) override { base_.MarkScale(In(path)); }
  void DescribeArray(const std::string& path, const std::string& units,
                     const std::string& long_name,
                     const std::vector<std::string>& scale_paths) override {
    std::vector<std::string> scales;
    for (const std::string& p : scale_paths) scales.push_back(In(p));
    base_.DescribeArray(In(path), units, long_name, scales);
  }
  void SetStringAttr(const std::string& group, const std::string& name,
                     const std::string& value) override {
    base_.SetStringAttr(In(group), name, value);
  }
  void SetDoubleAttr(const std::string& group, const std::string& name, double value) override {
    base_.SetDoubleAttr(In(group), name, value);
  }
  void SetIntAttr(const std::string& group, const std::string& name, int64_t value) override {
    base_.SetIntAttr(In(group), name, value);
  }
  void SetIntArrayAttr(const std::string& group, const std::string& name,
                       const std::vector<int64_t>& values) override {
    base_.SetIntArrayAttr(In(group), name, values);
  }
  void WithGroup(const std::string& path, const std::function<void(int64_t)>& write) override {
    base_.WithGroup(In(path), write);
  }
  void CopyGroup(const std::string& src_file, const std::string& src_group,
                 const std::string& dst_group) override {
    base_.CopyGroup(src_file, src_group, In(dst_group));
  }
  void Commit() override { throw std::logic_error("GroupView: the base output commits"); }
  const std::string& temp_path() const override { return base_.temp_path(); }

 private:
  std::string In(const std::string& path) const {
    if (path.empty() || path[0] != '/')
      throw std::invalid_argument("GroupView: path '" + path + "' is not absolute");
    return path == "/" ? group_ : group_ + path;
  }
  H5Output& base_;
  std::string group_;
};

// "mean ± hw | paper", with '*' where the paper's value is outside the interval; the
// paper's part is left out when `paper` is null, blank when its value is NaN.
std::string IntervalCell(const Interval& c, const double* paper) {
  std::string s = std::isnan(c.mean) ? fmt::format("{:>13}", "-")
                                     : fmt::format("{:>6} ±{:>6}", TableCell(c.mean, 2),
                                                   TableCell(c.half_width, 2));
  if (paper == nullptr) return s;
  std::string mark = " ";
  if (!std::isnan(*paper) && !std::isnan(c.half_width) &&
      std::abs(*paper - c.mean) > c.half_width)
    mark = "*";
  return s + fmt::format(" | {:<6}{}", std::isnan(*paper) ? "" : TableCell(*paper, 2), mark);
}

std::array<double, kNumTableMetrics> PaperValues(const PaperMetrics& p) {
  return {p.collision, p.ego_deviation, p.other_deviation, p.misdetection, p.nav_time, p.success};
}

void PrintHeader(const std::string& first, bool paper) {
  const int w = paper ? 25 : 15;
  fmt::print("  {:<8}{:>{w}}{:>{w}}{:>{w}}{:>{w}}{:>{w}}{:>{w}}\n", first, "Collision %",
             "Dev. ego m", "Dev. other m", "Misdet. %", "Nav time s", "Success %",
             fmt::arg("w", w));
}

void PrintRow(const std::string& first, const MetricIntervals& row, const PaperMetrics* p,
              bool paper_columns) {
  std::string line = fmt::format("  {:<8}", first);
  const int w = paper_columns ? 25 : 15;
  for (int i = 0; i < kNumTableMetrics; ++i) {
    const double pv = p ? PaperValues(*p)[i] : kNaN;
    line += fmt::format("{:>{}}", IntervalCell(row[i], paper_columns ? &pv : nullptr), w);
  }
  fmt::print("{}\n", line);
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
void WriteIntervals(H5Output& out, const std::string& group, const std::vector<int64_t>& dims,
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

using json = nlohmann::ordered_json;

constexpr std::array<const char*, kNumTableMetrics> kJsonMetricNames = {
    "collision_pct", "ego_deviation_m", "other_deviation_m", "misdetection_pct", "nav_time_s",
    "success_pct"};

json IntervalJson(const Interval& c) {
  return {{"mean", JsonNumber(c.mean)}, {"half_width", JsonNumber(c.half_width)}, {"n", c.n}};
}

json MetricsJson(const MetricIntervals& m) {
  json out = json::object();
  for (int i = 0; i < kNumTableMetrics; ++i) out[kJsonMetricNames[i]] = IntervalJson(m[i]);
  return out;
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

std::unique_ptr<H5Output> GroupView(H5Output& base, const std::string& group) {
  return std::make_unique<GroupOutput>(base, group);
}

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

void WriteSeedSummary(const SeedSummary& s, H5Output& out) {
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

json SeedStudyJson(const SeedSummary& s, const std::vector<ProtocolResult>& runs,
                   const std::string& run_file) {
  json methods = json::array();
  for (const SeedSummary::Method& m : s.methods) {
    json rows = json::array();
    for (size_t r = 0; r < m.rows.size(); ++r) {
      json steps = json::array();
      for (const Interval& c : m.steps[r]) steps.push_back(IntervalJson(c));
      rows.push_back({{"iteration", r}, {"metrics", MetricsJson(m.rows[r])},
                      {"misdetection_step_pct", std::move(steps)}});
    }
    methods.push_back({{"name", m.name},
                       {"in_paper", InPaper(m.name)},
                       {"comparison", MetricsJson(m.comparison)},
                       {"stop_iteration", m.stop_iteration},
                       {"final_iteration", m.final_iteration},
                       {"rows", std::move(rows)}});
  }
  json per_seed = json::array();
  int64_t simulated = 0, resumed = 0;
  for (size_t i = 0; i < runs.size(); ++i) {
    json one = ReproduceJson(runs[i], run_file);
    one.erase("run_file");
    per_seed.push_back({{"seed", s.seeds[i]}, {"group", SeedGroup(s.seeds[i])}, {"result", one}});
    simulated += runs[i].episodes_simulated;
    resumed += runs[i].units_resumed;
  }
  return {{"run_file", run_file},
          {"seeds", s.seeds},
          {"agents", s.num_agents},
          {"horizon", s.horizon},
          {"confidence", 0.95},
          {"aggregate", {{"methods", std::move(methods)}}},
          {"per_seed", std::move(per_seed)},
          {"episodes_simulated", simulated},
          {"units_resumed", resumed}};
}

void PrintSeedTables(const SeedSummary& s, int64_t test_episodes) {
  const PaperTables* paper = PaperTablesFor(s.num_agents);
  const bool have = paper != nullptr;
  const auto n = s.seeds.size();
  fmt::print("\nOver {} seeds: mean ± half-width of the 95 % Student-t interval (t with n-1 "
             "dof){}\n",
             n, have ? "; ours | paper, '*' where the paper's value is outside the interval" : "");
  fmt::print("\nPerformance metrics comparison for {} agents ({} test episodes per seed)\n",
             s.num_agents, test_episodes);
  PrintHeader("Method", have);
  bool beyond = false;
  for (const SeedSummary::Method& m : s.methods) {
    PrintRow(MethodLabel(m.name), m.comparison, PaperComparisonRow(paper, m.name), have);
    beyond |= !InPaper(m.name);
  }
  if (beyond) fmt::print("{}\n", kBeyondPaperNote);
  for (const SeedSummary::Method& m : s.methods) {
    if (m.name != "icp" && m.name != "iscp") continue;
    const bool icp = m.name == "icp";
    std::vector<std::string> stops;
    for (int64_t r : m.stop_iteration) stops.push_back(r >= 0 ? std::to_string(r) : "never");
    fmt::print("\n{}: stopping iteration per seed: {}; final iteration: {}\n", UpperName(m.name),
               fmt::join(stops, " "), fmt::join(m.final_iteration, " "));
    fmt::print("Performance metrics over iterations of the {} framework (row r over the seeds "
               "that ran it)\n", UpperName(m.name));
    PrintHeader("r", have);
    for (size_t r = 0; r < m.rows.size(); ++r) {
      const PaperMetrics* p = nullptr;
      if (have) {
        for (const PaperIterationRow& pr : icp ? paper->icp : paper->iscp)
          if (pr.iteration == static_cast<int>(r)) p = &pr.metrics;
      }
      PrintRow(std::to_string(r), m.rows[r], p, have);
    }
    fmt::print("\nMisdetection rate (%) of {} over the H = {} prediction steps, mean ± "
               "half-width{}\n", UpperName(m.name), s.horizon, have ? " (paper row below)" : "");
    std::string head = fmt::format("  {:<9}{:>16}", "r", "All");
    for (int k = 1; k <= s.horizon; ++k) head += fmt::format("{:>16}", fmt::format("k={}", k));
    fmt::print("{}\n", head);
    for (size_t r = 1; r < m.rows.size(); ++r) {
      std::string line = fmt::format("  {:<9}{:>16}", r, IntervalCell(m.rows[r][3], nullptr));
      for (const Interval& c : m.steps[r]) line += fmt::format("{:>16}", IntervalCell(c, nullptr));
      fmt::print("{}\n", line);
      if (!have) continue;
      for (const PaperStepRow& ps : icp ? paper->icp_steps : paper->iscp_steps) {
        if (ps.iteration != static_cast<int>(r)) continue;
        auto mark = [](double v, const Interval& c) {
          const bool out = !std::isnan(c.half_width) && std::abs(v - c.mean) > c.half_width;
          return TableCell(v, 2) + (out ? "*" : " ");
        };
        std::string pl = fmt::format("  {:<9}{:>16}", "  paper", mark(ps.all_steps, m.rows[r][3]));
        for (size_t k = 0; k < ps.step.size() && k < m.steps[r].size(); ++k)
          pl += fmt::format("{:>16}", mark(ps.step[k], m.steps[r][k]));
        fmt::print("{}\n", pl);
      }
    }
  }
}

}  // namespace endocp::cli
