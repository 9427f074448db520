#include "tools/endocp/seed_tables.h"

#include <cmath>
#include <limits>
#include <string>

#include <fmt/format.h>
#include <fmt/ranges.h>

#include "tools/endocp/paper_tables.h"
#include "tools/endocp/summary_json.h"

namespace endocp::cli {
namespace {

constexpr double kNaN = std::numeric_limits<double>::quiet_NaN();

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

}  // namespace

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
