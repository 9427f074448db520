// The published numbers of "Who Moved My Distribution?", copied digit for digit from the
// LaTeX source. "-" cells are NaN. Where each block comes from (LaTeX \label):
//
//   2 agents
//     comparison  tab:combined_results_2_agents   (Table 1, "Performance metrics
//                                                  comparison for 2 Agents")
//     iscp        tab:Results_2_agents_ISCP       ("... iterations of the ISCP framework")
//     iscp_steps  tab:misdetections_2_agent_iscp  ("Misdetection Rate for 2 Agents of ISCP")
//     icp         tab:Results_2_agents_ICP        ("... iterations of the ICP framework")
//     icp_steps   tab:misdetections_2_agent_icp   ("Misdetection Rate for 2 Agents of ICP"),
//                                                  the first table with this label
//   3 agents
//     comparison  tab:combined_results_3_agent    (Table 2, "Performance metrics
//                                                  comparison for 3 Agents")
//     iscp        tab:Results_3_agents_ISCP       ("... iterations of the ISCP framework")
//     iscp_steps  tab:misdetections_3_agent_iscp  ("Misdetection Rate for 3 Agents of ISCP")
//     icp         tab:Results_3_agents_ICP        ("... ICP framework for 3 agents")
//     icp_steps   tab:misdetections_2_agent_icp   ("Misdetection Rate for 3 Agents of ICP"),
//                                                  the second table with this label: the
//                                                  source mislabels it as the 2-agent one
//
// In the source, \basefirst = NCP, \basesec = BCP, \cp = ICP, \scp = ISCP.
#include "tools/endocp/paper_tables.h"

#include <cctype>
#include <cmath>
#include <limits>

#include <fmt/format.h>

namespace endocp::cli {
namespace {

constexpr double kNaN = std::numeric_limits<double>::quiet_NaN();

// Metric columns everywhere: collision %, ego deviation m, other deviation m,
// misdetection %, avg nav time s, success %.
// Step columns: r, all steps %, then steps 1..10 %.

PaperTables MakeTwoAgentTables() {
  PaperTables t;
  t.num_agents = 2;
  // tab:combined_results_2_agents
  t.comparison = {
      {"NCP", {43.00, 0.12, 0.12, kNaN, 6.10, 57.00}},
      {"BCP", {0.00, 0.63, 0.08, 0.30, 7.64, 90.50}},
      {"ICP", {0.50, 0.32, 0.08, 12.35, 6.67, 96.50}},
      {"ISCP", {1.50, 0.29, 0.08, 4.10, 6.83, 97.00}},
  };
  // tab:Results_2_agents_ICP
  t.icp = {
      {0, {42.50, 0.13, 0.12, kNaN, 6.04, 57.50}},
      {1, {0.00, 0.59, 0.09, 0.20, 7.56, 92.00}},
      {2, {6.50, 0.30, 0.08, 16.60, 6.68, 90.50}},
      {3, {2.50, 0.36, 0.08, 12.25, 6.78, 93.50}},
      {4, {0.50, 0.32, 0.08, 12.35, 6.67, 96.50}},
  };
  // tab:Results_2_agents_ISCP
  t.iscp = {
      {0, {0.00, 0.00, kNaN, kNaN, 5.80, 20.00}},
      {1, {3.00, 0.56, 0.11, 16.00, 7.10, 88.00}},
      {2, {1.00, 0.45, 0.09, 5.90, 7.20, 93.50}},
      {3, {0.50, 0.40, 0.07, 3.00, 6.89, 94.50}},
      {4, {1.50, 0.29, 0.08, 4.10, 6.83, 97.00}},
  };
  // tab:misdetections_2_agent_icp (first occurrence)
  t.icp_steps = {
      {1, 0.20, {0.00, 0.0, 0.0, 0.0, 0.50, 1.00, 0.50, 0.0, 0.0, 0.0}},
      {2, 16.60, {14.50, 17.50, 17.50, 17.50, 18.00, 16.50, 16.00, 16.00, 16.00, 16.50}},
      {3, 12.25, {9.00, 11.00, 12.00, 12.50, 12.50, 13.00, 12.50, 13.00, 13.50, 13.50}},
      {4, 12.35, {9.50, 12.00, 13.00, 13.00, 12.00, 12.50, 12.50, 13.00, 13.00, 13.00}},
  };
  // tab:misdetections_2_agent_iscp
  t.iscp_steps = {
      {1, 16.00, {14.50, 15.50, 14.50, 13.50, 15.50, 17.50, 16.50, 17.50, 17.50, 17.50}},
      {2, 5.90, {6.00, 5.50, 5.00, 5.00, 5.00, 6.00, 6.00, 6.50, 7.00, 7.00}},
      {3, 3.00, {4.00, 1.50, 2.00, 2.50, 3.00, 3.50, 3.00, 3.50, 3.50, 3.50}},
      {4, 4.10, {3.50, 4.00, 5.00, 4.50, 4.00, 4.00, 4.00, 4.00, 4.00, 4.00}},
  };
  return t;
}

PaperTables MakeThreeAgentTables() {
  PaperTables t;
  t.num_agents = 3;
  // tab:combined_results_3_agent
  t.comparison = {
      {"NCP", {35.17, 0.17, 0.23, kNaN, 8.72, 24.50}},
      {"BCP", {2.33, 0.65, 0.72, 40.40, 11.04, 88.50}},
      {"ICP", {1.00, 1.04, 1.25, 11.03, 13.29, 87.50}},
      {"ISCP", {0.00, 0.49, 0.50, 7.10, 11.90, 97.00}},
  };
  // tab:Results_3_agents_ICP
  t.icp = {
      {0, {32.83, 0.16, 0.21, kNaN, 8.65, 27.50}},
      {1, {2.00, 0.81, 0.76, 40.90, 13.37, 87.50}},
      {2, {1.50, 0.86, 0.99, 9.78, 12.94, 89.50}},
      {3, {2.33, 1.10, 0.96, 11.90, 15.00, 81.00}},
      {4, {1.00, 1.04, 1.25, 11.03, 13.29, 87.50}},
  };
  // tab:Results_3_agents_ISCP
  t.iscp = {
      {0, {58.17, 0.00, 0.00, kNaN, 7.31, 19.50}},
      {1, {5.83, 0.31, 0.28, 71.25, 9.72, 88.00}},
      {2, {0.33, 0.64, 0.52, 26.80, 13.06, 91.00}},
      {3, {0.00, 0.72, 0.57, 12.25, 12.30, 96.50}},
      {4, {0.00, 0.49, 0.50, 7.10, 11.90, 97.00}},
  };
  // tab:misdetections_2_agent_icp (second occurrence; really the 3-agent ICP table)
  t.icp_steps = {
      {1, 40.90, {34.67, 34.50, 36.00, 37.17, 40.33, 43.67, 44.17, 45.83, 46.17, 46.50}},
      {2, 9.78, {9.17, 9.67, 9.00, 8.83, 9.00, 10.00, 10.83, 10.50, 10.83, 10.00}},
      {3, 11.90, {11.50, 12.00, 12.00, 12.00, 11.67, 12.00, 12.00, 13.33, 11.67, 10.83}},
      {4, 11.03, {12.50, 12.67, 12.00, 11.50, 11.17, 11.00, 10.83, 9.83, 9.50, 9.33}},
  };
  // tab:misdetections_3_agent_iscp
  t.iscp_steps = {
      {1, 71.25, {32.83, 40.17, 50.67, 62.17, 75.50, 82.00, 88.00, 92.83, 94.00, 94.33}},
      {2, 26.80, {19.50, 25.50, 28.67, 31.50, 31.50, 27.00, 25.33, 25.83, 26.50, 26.67}},
      {3, 12.25, {8.50, 13.67, 13.67, 14.50, 15, 12.83, 11.67, 10.83, 10.67, 11.17}},
      {4, 7.10, {1.83, 5.00, 5.50, 6.50, 7.33, 8.67, 8.67, 8.50, 9.50, 9.50}},
  };
  return t;
}

}  // namespace

const PaperTables* PaperTablesFor(int num_agents) {
  if (num_agents == 2) {
    static const PaperTables kTwo = MakeTwoAgentTables();
    return &kTwo;
  }
  if (num_agents == 3) {
    static const PaperTables kThree = MakeThreeAgentTables();
    return &kThree;
  }
  return nullptr;
}

std::string TableCell(double v, int precision) {
  if (std::isnan(v)) return "-";
  if (std::isinf(v)) return "inf";
  return fmt::format("{:.{}f}", v, precision);
}

std::string UpperName(std::string s) {
  for (char& c : s) c = static_cast<char>(std::toupper(static_cast<unsigned char>(c)));
  return s;
}

bool InPaper(const std::string& name) { return name != "aci"; }

std::string MethodLabel(const std::string& name) {
  return InPaper(name) ? UpperName(name) : UpperName(name) + "†";
}

const PaperMetrics* PaperComparisonRow(const PaperTables* paper, const std::string& name) {
  constexpr double kNaN = std::numeric_limits<double>::quiet_NaN();
  static const PaperMetrics kNone{kNaN, kNaN, kNaN, kNaN, kNaN, kNaN};
  if (paper == nullptr) return nullptr;
  if (!InPaper(name)) return &kNone;
  for (const PaperMethodRow& row : paper->comparison)
    if (row.method == UpperName(name)) return &row.metrics;
  return nullptr;
}

const char kBeyondPaperNote[] =
    "  \u2020 not in the paper: ACI (Gibbs & Candes 2021), radii adapted online in each episode "
    "per (agent j, step k), with ICP's predictor; paper cells '-'";

}  // namespace endocp::cli
