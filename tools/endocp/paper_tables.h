// The paper's published results ("Who Moved My Distribution?", Tables 1-2 and the appendix
// tables), printed by `endocp reproduce` beside ours. NaN where the paper prints "-".
#pragma once

#include <string>
#include <vector>

namespace endocp::cli {

struct PaperMetrics {
  double collision = 0;        // %
  double ego_deviation = 0;    // m
  double other_deviation = 0;  // m
  double misdetection = 0;     // %
  double nav_time = 0;         // s
  double success = 0;          // %
};

struct PaperMethodRow {
  std::string method;  // "NCP", "BCP", "ICP", "ISCP"
  PaperMetrics metrics;
};

struct PaperIterationRow {
  int iteration = 0;  // r
  PaperMetrics metrics;
};

struct PaperStepRow {
  int iteration = 0;         // r
  double all_steps = 0;      // %
  std::vector<double> step;  // % for k = 1..H (10 values)
};

struct PaperTables {
  int num_agents = 0;
  // Table "Performance metrics comparison", NCP, BCP, ICP, ISCP in that order.
  std::vector<PaperMethodRow> comparison;
  // Per-iteration tables, rows r = 0..4.
  std::vector<PaperIterationRow> icp, iscp;
  // Per-step misdetection tables, rows r = 1..4.
  std::vector<PaperStepRow> icp_steps, iscp_steps;
};

// The tables for 2 or 3 agents; nullptr for any other N.
const PaperTables* PaperTablesFor(int num_agents);

// A table cell: "-" for NaN, "inf", else fixed with `precision` decimals.
std::string TableCell(double v, int precision);
// "icp" -> "ICP", as the paper names the methods.
std::string UpperName(std::string s);

// Whether the paper has method `name`; only the online baseline "aci" is beyond it.
bool InPaper(const std::string& name);
// A comparison row's label: UpperName, with "†" after a method beyond the paper ("ACI†").
std::string MethodLabel(const std::string& name);
// The paper's comparison row of method `name`: its published row, a row of NaN (printed
// "-") for a method beyond the paper, nullptr without tables (`paper` null).
const PaperMetrics* PaperComparisonRow(const PaperTables* paper, const std::string& name);
// The line under a comparison table that holds a method beyond the paper.
extern const char kBeyondPaperNote[];

}  // namespace endocp::cli
