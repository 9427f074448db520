// endocp calibrate: conformal radii q (N, H) from an HDF5 episode set.
#include <cmath>
#include <memory>

#include <fmt/format.h>

#include "engine/calibration_reduce.h"
#include "engine/episode_set_reader.h"
#include "tools/endocp/commands.h"
#include "tools/endocp/config_registry.h"
#include "tools/endocp/output_mode.h"
#include "tools/endocp/shared_options.h"
#include "tools/endocp/validators.h"

namespace endocp::cli {
namespace {

struct CalibrateOptions {
  std::vector<std::string> in;
  std::string group = "/";
  ConformalSettings conformal;
  ScoreMode score = ScoreMode::kPerAgent;
  OutputSettings output;
  bool print_config = false;
};

// The --json document (docs/json.md): the rank, the radii (infinite as null) and the inputs.
nlohmann::ordered_json CalibrationJson(const CalibrateOptions& o, const CalibrationResult& r,
                                       int64_t smallest_k) {
  nlohmann::ordered_json q = nlohmann::ordered_json::array();
  for (int j = 0; j < r.num_agents; ++j) {
    nlohmann::ordered_json row = nlohmann::ordered_json::array();
    for (int k = 0; k < r.horizon; ++k) {
      const double v = r.q[static_cast<size_t>(j) * r.horizon + k];
      row.push_back(std::isfinite(v) ? nlohmann::ordered_json(v) : nlohmann::ordered_json(nullptr));
    }
    q.push_back(std::move(row));
  }
  return {{"K", r.rank.k}, {"v", r.rank.v}, {"p", r.rank.p},
          {"eps_effective", r.rank.epsilon_effective}, {"too_small", r.rank.too_small()},
          {"smallest_k", smallest_k},
          {"q", std::move(q)}, {"in", o.in}, {"group", o.group}, {"agents", r.num_agents},
          {"horizon", r.horizon}, {"eps", o.conformal.epsilon}, {"delta", o.conformal.delta},
          {"rank", ToString(o.conformal.rank)}, {"score", ToString(o.score)}};
}

}  // namespace

std::function<int()> RegisterCalibrate(CLI::App& app) {
  auto [opts, sub, reg] = AddSubcommand<CalibrateOptions>(
      app, "calibrate",
      "Compute conformal radii q[j,k] from an episode set: for every episode, predicted agent\n"
      "j and step k the score U = max_t |Y_{t+k,j} - Yhat_{t+k|t,j}|, then the order statistic\n"
      "p = K + 1 - v with v the largest integer such that Beta^-1_{K+1-v,v}(delta) >= 1 - eps\n"
      "(the dataset-conditional guarantee; --rank marginal: p = ceil((K+1)(1-eps)), the paper's\n"
      "formula). q is infinite when K is too small (p > K).\n"
      "Example: endocp calibrate --in run.h5 --eps 0.15 --delta 0.01 --json");
  CalibrateOptions& o = *opts;
  reg->Add("in", o.in, "HDF5 file written by endocp simulate; repeat it (or give several files "
           "after one --in) to calibrate on their episodes as one set, in order, e.g. the "
           "shards of a sharded run: the same q as from their merged file")
      ->required()
      ->check(InputFile());
  reg->Add("group", o.group, "Episode-set group in the file ('/' for simulate output)");
  reg->Add("eps", o.conformal.epsilon, ConformalSettings::kProbabilityBounds,
           "Target misdetection probability epsilon");
  reg->Add("delta", o.conformal.delta, ConformalSettings::kProbabilityBounds,
           "Probability delta that the calibration set is unlucky");
  RegisterRankOption(*reg, o.conformal.rank);
  reg->AddChoice("score", o.score, {ScoreMode::kPerAgent, ScoreMode::kJoint},
                 "per-agent (q per predicted agent) or joint (max over agents)");
  RegisterOutputOptions(*reg, o.output,
                        "Print {K, v, p, eps_effective, too_small, q, ...} as JSON (infinite q "
                        "as null)");
  AddPrintConfigFlag(sub, o.print_config);

  return [opts = opts, reg = reg]() -> int {
    CalibrateOptions& o = *opts;
    reg->Validate(o.conformal);
    if (o.print_config) {
      fmt::print("{}", reg->ToToml("calibrate", false));
      return 0;
    }
    const CommandOutput console(o.output);
    CalibrationResult r;
    try {
      r = CalibrateFromFiles(o.in, o.group, o.conformal, o.score);
    } catch (const SetInputError& e) {
      throw UsageError(std::string("--in: ") + e.what());
    }
    const int64_t smallest_k = SmallestCalibrationSet(o.conformal);
    console.Emit(CalibrationJson(o, r, smallest_k));
    if (!console.tables()) return 0;
    const int n = r.num_agents, h = r.horizon;
    fmt::print("endocp calibrate: {} ({} episodes, {} agents, H = {}), eps = {}, delta = {}, "
               "rank {}, {}\n",
               o.in.size() == 1 ? o.in[0] : fmt::format("{} files", o.in.size()), r.rank.k, n, h,
               o.conformal.epsilon, o.conformal.delta, ToString(o.conformal.rank),
               ToString(o.score));
    fmt::print("  K = {}, v = {}, p = {}, effective eps' = {:.4f}\n", r.rank.k, r.rank.v,
               r.rank.p, r.rank.epsilon_effective);
    if (r.rank.too_small())
      fmt::print("  the calibration set is too small for (eps, delta): every q is infinite; "
                 "the smallest K with finite radii is {}\n",
                 smallest_k);
    std::string paste;  // every agent's row as simulate's --q-agent, exact (shortest repr)
    bool finite = true;
    for (int j = 0; j < n; ++j) {
      std::string row, values;
      for (int k = 0; k < h; ++k) {
        const double v = r.q[j * h + k];
        row += fmt::format(" {:7.4f}", v);
        values += fmt::format("{}{}", k ? "," : "", v);
        finite = finite && std::isfinite(v);
      }
      fmt::print("  q[agent {}] [m] ={}\n", j, row);
      paste += fmt::format(" --q-agent {}={}", j, values);
    }
    if (finite) fmt::print("  as simulate options:{}\n", paste);
    return 0;
  };
}

}  // namespace endocp::cli
